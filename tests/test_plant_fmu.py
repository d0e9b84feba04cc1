"""SingleTrack FMUs: validation, fmpy simulation, FMU state, errors, low speed, actuator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

FMI = ["fmi2", "fmi3"]
STATES = ("X", "Y", "psi", "vx", "vy", "r", "delta")
OUTPUTS = (*STATES, "ay", "beta", "alpha_f", "alpha_r", "Fyf", "Fyr", "Fzf", "Fzr")


@pytest.mark.parametrize("fmi", FMI)
def test_fmu_validates_and_describes_the_contract(plant_fmus, fmi):
    assert validate_fmu(str(plant_fmus[fmi])) == []
    md = read_model_description(str(plant_fmus[fmi]))
    assert md.generationTool == "gcmpc-fmu fmu_build"
    assert md.defaultExperiment.stepSize == "0.02" or float(md.defaultExperiment.stepSize) == 0.02
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by = {v.name: v for v in md.modelVariables}
    inputs = {"delta_cmd", "ax_cmd", "Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
              "Rmu_f_scale", "Rmu_r_scale"}
    assert {n for n, v in by.items() if v.causality == "input"} == inputs
    assert {n for n, v in by.items() if v.causality == "output"} == set(OUTPUTS)
    assert {o.variable.name for o in md.outputs} == set(OUTPUTS)
    assert by["m"].start == "1231" and by["Cr"].start == "130000" and by["Iz"].start == "2034.5"
    assert by["h_int"].unit == "s" and by["Fyf"].unit == "N" and by["r"].unit == "rad/s"
    assert by["vx0"].variability == "fixed" and by["m"].variability == "tunable"


@pytest.mark.parametrize("fmi", FMI)
def test_simulate_fmu_equals_hand_written_slave_loop(plant_fmus, make_plant, fmi):
    start = {"vx0": 20.0, "delta_cmd": 0.03, "ax_cmd": 0.5}
    res = simulate_fmu(str(plant_fmus[fmi]), stop_time=2.0, output_interval=0.02,
                       step_size=0.02, start_values=start, output=list(STATES))
    assert len(res) == 101
    plant = make_plant(plant_fmus[fmi], start=start)
    for k in range(1, 101):
        plant.step(0.02)
        np.testing.assert_allclose(plant.get(*STATES), [res[n][k] for n in STATES],
                                   rtol=1e-13, atol=1e-13)
    assert all(math.isfinite(v) for v in plant.get(*OUTPUTS))


def test_fmi2_and_fmi3_give_identical_results(plant_fmus, make_plant):
    runs = []
    for fmi in FMI:
        plant = make_plant(plant_fmus[fmi], start={"vx0": 15.0, "Cf_scale": 0.8})
        out = []
        for k in range(150):
            plant.set(delta_cmd=0.05 * math.sin(2 * math.pi * 0.5 * k * 0.02))
            plant.step(0.02)
            out.append(plant.get(*OUTPUTS))
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


def _save(plant):
    return plant.slave.getFMUstate() if plant.version.startswith("2") else plant.slave.getFMUState()


def _restore(plant, state):
    if plant.version.startswith("2"):
        plant.slave.setFMUstate(state)
    else:
        plant.slave.setFMUState(state)


def _serialize(plant, state):
    s = plant.slave
    if plant.version.startswith("2"):
        return s.serializeFMUstate(state)
    return s.serializeFMUState(state)


def _deserialize(plant, blob):
    s = plant.slave
    if plant.version.startswith("2"):
        return s.deSerializeFMUstate(blob)
    return s.deserializeFMUState(blob)


@pytest.mark.parametrize("fmi", FMI)
def test_fmu_state_round_trip_and_serialization(plant_fmus, make_plant, fmi):
    plant = make_plant(plant_fmus[fmi], start={"vx0": 20.0, "actuator_enabled": True})
    plant.set(delta_cmd=0.08)
    for _ in range(10):
        plant.step(0.02)
    state = _save(plant)
    blob = _serialize(plant, state)
    t_saved = plant.t
    plant.step(0.02)
    first = plant.get(*OUTPUTS)
    for _ in range(20):  # wander off, with other inputs
        plant.set(delta_cmd=-0.1, ax_cmd=2.0)
        plant.step(0.02)
    assert plant.get(*OUTPUTS) != first
    _restore(plant, state)
    plant.set(delta_cmd=0.08, ax_cmd=0.0)
    plant.t = t_saved
    plant.step(0.02)
    assert plant.get(*OUTPUTS) == first
    # the serialized copy restores the same state
    for _ in range(5):
        plant.step(0.02)
    restored = _deserialize(plant, blob)
    _restore(plant, restored)
    plant.set(delta_cmd=0.08, ax_cmd=0.0)
    plant.t = t_saved
    plant.step(0.02)
    assert plant.get(*OUTPUTS) == first
    with pytest.raises(FMICallException):
        _deserialize(plant, blob[:-3])


BAD_PARAMETERS = [
    ("m", 0.0), ("Iz", -1.0), ("a", 0.0), ("b", float("nan")), ("Cf", -5.0), ("Cr", 0.0),
    ("mu", 0.0), ("Rmu_f", 1.2), ("Rmu_r", 0.0), ("g", -9.81), ("h_int", 0.0), ("h_int", 0.5),
    ("vx_min", 0.0), ("actuator_tau", 0.0), ("actuator_rate_max", -1.0), ("Cf_scale", 0.0),
    ("Cr_scale", -1.0), ("mu_f_scale", 0.0), ("mu_r_scale", float("inf")), ("Rmu_f_scale", 0.0),
    ("Rmu_r_scale", -0.1), ("vx0", -1.0),
]


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize(("name", "value"), BAD_PARAMETERS)
def test_invalid_parameter_rejected_at_initialization(plant_fmus, make_plant, fmi, name, value):
    plant = make_plant(plant_fmus[fmi], start={name: value}, initialize=False)
    with pytest.raises(FMICallException):
        plant.initialize()
    assert any(status == 3 and f" {name} = " in msg for status, msg in plant.messages), \
        plant.messages


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize(("name", "value"), [b for b in BAD_PARAMETERS if b[0] != "vx0"])
def test_invalid_parameter_rejected_in_step_mode(plant_fmus, make_plant, fmi, name, value):
    plant = make_plant(plant_fmus[fmi], start={"vx0": 20.0})
    plant.step(0.02)
    old = plant.get(name)
    with pytest.raises(FMICallException):
        plant.set(**{name: value})
    assert any(status == 3 and f" {name} = " in msg for status, msg in plant.messages)
    assert plant.get(name) == old  # the rejected value never reached the model
    plant.step(0.02)  # and the instance keeps working


@pytest.mark.parametrize("fmi", FMI)
def test_fixed_parameter_cannot_change_after_initialization(plant_fmus, make_plant, fmi):
    plant = make_plant(plant_fmus[fmi])
    with pytest.raises(FMICallException):
        plant.set(vy0=1.0)
    assert any("vy0" in msg and "fixed" in msg for _, msg in plant.messages)
    plant.set(m=1500.0)  # tunable parameters can change
    assert plant.get("m") == [1500.0]
    assert plant.get("Fzf")[0] == pytest.approx(1500.0 * 9.81 * 1.4 / 2.47, rel=1e-14)


@pytest.mark.parametrize("fmi", FMI)
def test_no_nan_at_standstill_and_speed_never_negative(plant_fmus, make_plant, fmi):
    plant = make_plant(plant_fmus[fmi], start={"vx0": 0.0, "vy0": 0.5, "r0": 0.3})
    plant.set(delta_cmd=0.3)
    for _ in range(100):
        plant.step(0.02)
        vals = plant.get(*OUTPUTS)
        assert all(math.isfinite(v) for v in vals)
    vy, r = plant.get("vy", "r")
    assert abs(vy) < 0.5 and abs(r) < 0.3  # lateral motion is damped at vx = 0
    assert plant.get("vx")[0] >= 0.0
    braking = make_plant(plant_fmus[fmi], start={"vx0": 0.5})
    braking.set(ax_cmd=-3.0)
    speeds = []
    for _ in range(50):
        braking.step(0.02)
        speeds.append(braking.get("vx")[0])
        assert all(math.isfinite(v) for v in braking.get(*OUTPUTS))
    assert min(speeds) == 0.0 and speeds[-1] == 0.0
    assert speeds[4] == pytest.approx(0.5 - 3.0 * 0.1, abs=1e-9)  # before the stop: v0 + a t


@pytest.mark.parametrize("fmi", FMI)
def test_actuator_rate_limited_ramp_then_first_order_lag(plant_fmus, make_plant, fmi):
    tau, rate = 0.05, 1.0
    plant = make_plant(plant_fmus[fmi], start={"actuator_enabled": True, "actuator_tau": tau,
                                               "actuator_rate_max": rate, "vx0": 20.0})
    target = 0.3
    plant.set(delta_cmd=target)
    # rate limited while (target - delta)/tau > rate, i.e. until delta = target - rate tau
    t_switch = (target - rate * tau) / rate
    k = 0
    while (k + 1) * 0.02 <= t_switch + 1e-12:
        plant.step(0.02)
        k += 1
        assert plant.get("delta")[0] == pytest.approx(rate * k * 0.02, abs=1e-12)
    # then a pure first-order lag from the switch point
    for _ in range(20):
        plant.step(0.02)
    t = plant.t
    expected = target - rate * tau * math.exp(-(t - t_switch) / tau)
    assert plant.get("delta")[0] == pytest.approx(expected, abs=2e-6)


@pytest.mark.parametrize("fmi", FMI)
def test_actuator_small_step_is_first_order(plant_fmus, make_plant, fmi):
    tau = 0.08
    plant = make_plant(plant_fmus[fmi], start={"actuator_enabled": True, "actuator_tau": tau,
                                               "actuator_rate_max": 10.0, "h_int": 2e-4})
    step = 0.01  # initial rate step/tau = 0.125 rad/s, far below the limit
    plant.set(delta_cmd=step)
    for _ in range(15):
        plant.step(0.02)
        assert plant.get("delta")[0] == pytest.approx(step * (1 - math.exp(-plant.t / tau)),
                                                      rel=1e-10)


@pytest.mark.parametrize("fmi", FMI)
def test_actuator_off_delta_follows_command(plant_fmus, make_plant, fmi):
    plant = make_plant(plant_fmus[fmi])
    plant.set(delta_cmd=0.123)
    assert plant.get("delta") == [0.123]
    plant.step(0.02)
    assert plant.get("delta") == [0.123]


def test_the_outputs_dict_builder_equals_the_comprehension() -> None:
    """``FmuPlant.outputs`` builds its dict with a function written out for the interface's
    roles (:func:`testbench.plant_cs._dict_builder`): the same keys, order and floats as
    {role: raw * gain}, gains of 1 and others, odd role names (seeded)."""
    from testbench.plant_cs import _dict_builder

    seed = 20261223
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    roles = ["vx", "r", "alpha 'f'", 'q"uote', "delta\\n", "ay"]
    gains = [1.0, math.pi / 180.0, 1.0, 0.1, 1e-3, 1.0]
    build = _dict_builder(roles, gains)
    for _ in range(50):
        raw = rng.normal(size=len(roles)).tolist()
        want = {r: v * g for r, v, g in zip(roles, raw, gains, strict=True)}
        got = build(raw)
        assert list(got) == roles and got == want
        assert all(got[r] == want[r] for r in roles)  # bit for bit (== on floats)
    assert _dict_builder([], [])([]) == {}
