"""The steering-actuator compensation (issue #14): the closed form of a first-order lag with a
rate limit against the integrated ODE, its inverse, the DAS's actuator-aware command on the
Python reference plant with the actuator on, the actuator's identification by the calibration,
and the C exporter's refusal. Seeds printed; no draw decides a pass."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcmpc_fmu.actuator import SteeringActuator
from gcmpc_fmu.closed_loop import rk4_step
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import NOMINAL_SCALES, VehicleParams
from testbench.calibrate.actuator_fit import fit_actuator
from testbench.calibrate.record import Transitions
from testbench.model_validity import prediction_ratio

T = 0.02
# one speed (the loop holds 20 m/s within 2.5 %, where the additive bound is sized) and the
# slips of a 4 deg slalom: a few designs; the slalom's additive bounds (testbench.additive_bound)
GRID = dict(vx_grid=(20.0,), alpha_grid_deg=(-2.0, -1.0, 0.0, 1.0, 2.0), deadline=None)
BOX = UncertaintyBox(add_vy=0.004235, add_r=0.002742)


def _ode(act: SteeringActuator, d0: float, cmd: float, T: float, n: int = 4000
         ) -> tuple[float, float]:
    """(end angle, step average) of the actuator ODE by RK4 with n steps (trapezoid mean)."""
    h = T / n
    d, acc = d0, 0.0

    def f(x: float) -> float:
        return min(max((cmd - x) / act.tau, -act.rate_max), act.rate_max)

    for _ in range(n):
        k1 = f(d)
        k2 = f(d + 0.5 * h * k1)
        k3 = f(d + 0.5 * h * k2)
        k4 = f(d + h * k3)
        dn = d + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        acc += 0.5 * (d + dn) * h
        d = dn
    return d, acc / T


def test_closed_form_is_the_ode() -> None:
    """The closed form's end angle and step average equal the integrated ODE in the linear
    lag, the rate-limited start and the whole-step ramp."""
    seed = 11
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    cases = 0
    for _ in range(60):
        act = SteeringActuator(float(rng.uniform(0.01, 0.2)), float(rng.uniform(0.3, 3.0)))
        d0 = float(rng.uniform(-0.3, 0.3))
        cmd = d0 + float(rng.uniform(-3, 3)) * act.rate_max * (act.tau + T)
        end, avg = act.step(d0, cmd, T)
        end_o, avg_o = _ode(act, d0, cmd, T)
        assert abs(end - end_o) < 1e-8 and abs(avg - avg_o) < 1e-8, (act, d0, cmd)
        cases += abs(cmd - d0) > act.rate_max * act.tau
    assert cases > 10  # the rate limit took part


def test_compensated_command_gives_the_requested_average() -> None:
    """The property the DAS relies on: the command of :meth:`command_for_average` makes the
    step-average road-wheel angle of the lag (integrated, not the closed form) the requested
    one, for every requested angle within the actuator's reach; beyond it the command is the
    full-step ramp (the nearest reachable average)."""
    seed = 12
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    for k in range(80):
        rate = math.inf if k % 4 == 0 else float(rng.uniform(0.3, 3.0))
        act = SteeringActuator(float(rng.uniform(0.01, 0.2)), rate)
        d0 = float(rng.uniform(-0.3, 0.3))
        reach = min(act.reach(T), 0.2)
        target = d0 + float(rng.uniform(-0.999, 0.999)) * reach
        cmd = act.command_for_average(d0, target, T)
        assert abs(act.average(d0, cmd, T) - target) < 1e-12
        assert abs(_ode(act, d0, cmd, T)[1] - target) < 1e-8
    act = SteeringActuator(0.05, 1.0)
    far = act.command_for_average(0.0, 0.5, T)  # beyond the ramp's 0.01 rad
    assert act.average(0.0, far, T) == pytest.approx(0.5 * act.rate_max * T, abs=1e-15)


def test_settings_default_off_and_validated() -> None:
    assert DasSettings().actuator_tau is None
    with pytest.raises(ValueError, match="tau"):
        DasSettings(actuator_tau=0.0)
    with pytest.raises(ValueError, match="rate_max"):
        DasSettings(actuator_tau=0.05, actuator_rate_max=-1.0)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("gcmpc-cache")


def _loop(ctrl, p: VehicleParams, duration: float = 6.0, vx0: float = 20.0,
          amp_deg: float = 4.0, substeps: int = 8):
    """The Python reference plant (with p's actuator) under ``ctrl``; per step the bench's
    one-step ratio of the controller's model and the plant's actual angle."""
    x = np.array([0.0, 0.0, 0.0, vx0, 0.0, 0.0, 0.0])
    ctrl.prepare()
    ctrl.reset()
    ratios, angles = [], []
    for k in range(round(duration / T)):
        t = k * T
        dd = math.radians(amp_deg) * math.sin(2 * math.pi * 0.5 * t)
        cmd = ctrl.step(VehicleMeasurement(t=t, vx=x[3], vy=x[4], r=x[5]), dd)
        m = ctrl.one_step_model()
        for _ in range(substeps):
            x = rk4_step(x, cmd.delta, 0.0, p, NOMINAL_SCALES, T / substeps)
        angles.append((ctrl._delta_act, float(x[6])))
        if m is not None:
            ratios.append(prediction_ratio(m["F"], m["G"], m["H"], m["Ex"], m["Eu"], m["x"],
                                           m["u"], np.array([x[4], x[5]]), m["rows"],
                                           m["W_box"]))
    return np.array(ratios), np.array(angles)


def test_das_compensation_keeps_the_plant_in_the_prediction_set(cache) -> None:
    """The single-track plant of the controller's own model (nominal tires, inside the box; the
    slalom's additive channel) with a 50 ms actuator: without the compensation the lag puts
    steps outside the one-step prediction set, with it none (as on the plant without an
    actuator); and the controller's propagated angle is the plant's."""
    p = replace(VehicleParams(), actuator_enabled=True, actuator_tau=0.05,
                actuator_rate_max=1.0)
    plain = make_controller("gcmpc", cache_dir=cache, box=BOX, **GRID)
    comp = make_controller("gcmpc", cache_dir=cache, box=BOX, actuator_tau=p.actuator_tau,
                           actuator_rate_max=p.actuator_rate_max, **GRID)
    r_plain, _ = _loop(plain, p)
    r_comp, ang = _loop(comp, p)
    out_plain, out_comp = int(np.sum(r_plain > 1 + 1e-6)), int(np.sum(r_comp > 1 + 1e-6))
    print(f"steps outside: plain {out_plain} (max ratio {r_plain.max():.2f}), compensated "
          f"{out_comp} (max ratio {r_comp.max():.2f})")
    assert out_plain > 20 and out_comp == 0
    np.testing.assert_allclose(ang[:, 0], ang[:, 1], atol=1e-6)
    # no actuator in the plant (the default SingleTrack's case): the default controller's
    # model holds there without a compensation
    r0, _ = _loop(plain, VehicleParams())
    assert int(np.sum(r0 > 1 + 1e-6)) == 0


def _transitions(act: SteeringActuator, seed: int, n: int = 600) -> Transitions:
    """Commands of a random walk with jumps through the actuator ODE (RK4), as recorded."""
    rng = np.random.default_rng(seed)
    d, c = 0.0, 0.0
    d0s, cs, d1s = [], [], []
    for _ in range(n):
        c += float(rng.normal(0, 0.01)) + (float(rng.uniform(-0.1, 0.1)) if rng.random() < 0.1
                                          else 0.0)
        d1 = _ode(act, d, c, T, n=200)[0]
        d0s.append(d), cs.append(c), d1s.append(d1)
        d = d1
    z = np.zeros(n)
    return Transitions(vx=z + 20, vy=z, r=z, delta=np.array(cs), ax_cmd=z, vy_next=z,
                       r_next=z, segment=z.astype(int), delta_act=np.array(d0s),
                       delta_act_next=np.array(d1s))


def test_calibration_identifies_the_actuator() -> None:
    seed = 13
    print(f"seed {seed}")
    true = SteeringActuator(0.035, 0.8)
    act, info = fit_actuator(_transitions(true, seed), T)
    print(info)
    assert act is not None and info["rate_limited"] > 0
    assert act.tau == pytest.approx(true.tau, rel=1e-4)
    assert act.rate_max == pytest.approx(true.rate_max, rel=1e-4)
    # a plant whose angle is the held command has none; one without the angle output: unknown
    tr = _transitions(true, seed)
    direct = replace(tr, delta_act_next=tr.delta.copy())
    assert fit_actuator(direct, T)[0] is None
    assert fit_actuator(direct, T)[1]["reason"] == "direct"
    blind = replace(tr, delta_act=np.full(len(tr), np.nan))
    assert fit_actuator(blind, T)[1]["reason"] == "no angle output"


def test_c_export_refuses_the_actuator_by_name(cache) -> None:
    from fmu_build.controller.export import export_controller

    ctrl = make_controller("gcmpc", cache_dir=cache, box=BOX, actuator_tau=0.05, **GRID)
    with pytest.raises(ValueError, match="actuator_tau"):
        export_controller(ctrl)


def test_run_setup_turns_the_compensation_on_for_the_calibrated_actuator_only(
        plant_fmus, twotrack_fmus) -> None:
    """The default SingleTrack (actuator off, no calibration) runs without the compensation;
    the TwoTrack with its shipped calibration gets the identified actuator; a setting that
    names actuator_tau wins; a controller without a model gets none."""
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    sc = load_scenario("slalom")
    st = build_setup(sc, plant_fmus["fmi2"], "gcmpc")
    assert st.uncertainty is None and "actuator_tau" not in st.controller_settings
    tt = build_setup(sc, twotrack_fmus["fmi2"], "gcmpc")
    assert tt.uncertainty is not None and tt.uncertainty.actuator is not None
    assert tt.controller_settings["actuator_tau"] == pytest.approx(0.05, rel=1e-5)
    assert tt.controller_settings["actuator_rate_max"] == pytest.approx(1.0, rel=1e-5)
    off = build_setup(sc, twotrack_fmus["fmi2"], "gcmpc",
                      controller_settings={"actuator_tau": None})
    assert off.controller_settings["actuator_tau"] is None
    assert "actuator_tau" not in build_setup(sc, twotrack_fmus["fmi2"], "none").controller_settings
