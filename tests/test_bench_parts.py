"""Bench pieces that need no FMU: scenarios, plant interfaces, tire variation, limits, intent."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from gcmpc_fmu.tire import fiala_force, fiala_peak
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.driver import SineDriver
from testbench.drivers import make_driver
from testbench.limits import robust_limits, true_limits
from testbench.master import DriverIntent
from testbench.plant_interface import InterfaceError, PlantInterface, bundled_interface
from testbench.scenario import ScenarioError, load_scenario, scenario_from_dict
from testbench.tire_variation import SCALE_ROLES, TireVariation, half_widths


def test_slalom_scenario_is_the_papers() -> None:
    sc = load_scenario("slalom")
    assert (sc.duration, sc.step, sc.vx0, sc.ax) == (20.0, 0.02, 10.0, 1.0)
    assert sc.n_steps == 1000
    d = sc.driver(15.0)
    # 10 deg road-wheel amplitude at 0.5 Hz: peak at t = 0.5 s, zero at t = 1 s; the handwheel
    # of a 15:1 steering turns 150 deg
    assert d.handwheel(0.5, {})[0] == pytest.approx(math.radians(150.0))
    assert d.handwheel(1.0, {})[0] == pytest.approx(0.0, abs=1e-12)
    assert (sc.box.C, sc.box.mu, sc.box.R_mu) == (0.2, 0.1, 0.1)


def test_scenario_errors_name_the_field(tmp_path) -> None:
    with pytest.raises(ScenarioError, match="missing required field 'duration'"):
        scenario_from_dict({"scenario": {}, "initial": {"vx": 1.0}})
    with pytest.raises(ScenarioError, match="multiple of the step"):
        scenario_from_dict({"scenario": {"duration": 1.01, "step": 0.02}, "initial": {"vx": 1}})
    with pytest.raises(ScenarioError, match="unknown driver kind 'zigzag'"):
        scenario_from_dict({"scenario": {"duration": 1.0}, "initial": {"vx": 1.0},
                            "driver": {"kind": "zigzag"}})
    with pytest.raises(ScenarioError, match=r"initial\]\.vx: expected a number"):
        scenario_from_dict({"scenario": {"duration": 1.0}, "initial": {"vx": "fast"}})
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


def test_sine_driver_rate_is_the_derivative() -> None:
    d = make_driver({"kind": "sine", "amplitude_deg": 7.0, "frequency_hz": 0.8, "start": 0.3},
                    steering_ratio=12.0)
    assert isinstance(d, SineDriver)
    for t in (0.31, 0.7, 1.234, 3.0):
        h = 1e-6
        fd = (d.handwheel(t + h, {})[0] - d.handwheel(t - h, {})[0]) / (2 * h)
        assert d.handwheel(t, {})[1] == pytest.approx(fd, rel=1e-6)
    assert d.handwheel(0.1, {}) == (0.0, 0.0)


@pytest.mark.parametrize("variation", ["uniform", "constant", "vertex", "nominal"])
def test_tire_variation_stays_in_the_box_and_is_seeded(variation: str) -> None:
    box = UncertaintyBox(C=0.2, mu=0.1, R_mu=0.1)
    a = TireVariation(box, 20.0, variation, hold=0.5, seed=7)
    b = TireVariation(box, 20.0, variation, hold=0.5, seed=7)
    w = dict(zip(SCALE_ROLES, half_widths(box), strict=True))
    seen = []
    for t in np.arange(0.0, 20.0, 0.02):
        s = a.scales(float(t))
        assert s == b.scales(float(t))
        for k, v in s.items():
            assert 1 - w[k] - 1e-12 <= v <= 1 + w[k] + 1e-12
        seen.append([s[k] for k in SCALE_ROLES])
    seen_a = np.array(seen)
    if variation == "uniform":  # really time-varying and spread over the box
        assert np.all(seen_a.std(axis=0) > 0.2 * half_widths(box))
    elif variation == "vertex":
        assert np.allclose(np.abs(seen_a - 1.0), half_widths(box))
    elif variation == "nominal":
        assert np.all(seen_a == 1.0)
    c = TireVariation(box, 20.0, variation, hold=0.5, seed=8)
    if variation != "nominal":
        assert any(c.scales(t) != a.scales(t) for t in (0.0, 3.3, 10.0))


def test_bad_tire_variation_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown tire variation 'wobbly'"):
        TireVariation(UncertaintyBox(), 1.0, "wobbly")
    with pytest.raises(ValueError, match=r"UncertaintyBox\.C must be"):
        UncertaintyBox(C=1.5)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.floats(3.0, 40.0))
def test_robust_limits_never_exceed_the_true_ones(u: list[float], vx: float) -> None:
    p = VehicleParams()
    box = UncertaintyBox()
    scales = {k: 1.0 + w * ui for k, w, ui in zip(SCALE_ROLES, half_widths(box), u, strict=True)}
    lt, lr = true_limits(vx, p, scales), robust_limits(vx, p, box)
    assert lr.r_max <= lt.r_max + 1e-12
    assert lr.alpha_r_peak <= lt.alpha_r_peak + 1e-12
    assert lr.alpha_f_peak <= lt.alpha_f_peak + 1e-12
    # (the robust front *force* limit is a mid-envelope force, which a weak tire of the box may
    # not reach: the GCMPC carries that as the front uncertainty channel, so no order here)


def test_robust_limits_match_brute_force_over_the_box() -> None:
    p, box = VehicleParams(), UncertaintyBox()
    grid = np.linspace(-1, 1, 9)
    C, mu, R = np.meshgrid(p.Cr * (1 + box.C * grid), p.mu * (1 + box.mu * grid),
                           p.Rmu_r * (1 + box.R_mu * grid), indexing="ij")
    a_r, _ = fiala_peak(C, mu, R, p.Fz_r)
    lr = robust_limits(20.0, p, box)
    assert lr.alpha_r_peak == pytest.approx(a_r.min(), rel=1e-12)
    assert math.degrees(lr.alpha_r_peak) == pytest.approx(3.32, abs=0.01)  # notes' oracle
    assert math.degrees(lr.alpha_f_peak) == pytest.approx(5.64, abs=0.01)
    # front force limit: the mid-envelope force at the robust front peak slip, by brute force
    # over a grid of the box (C is unimodal, so it needs a grid, not the vertices)
    Cg, mug, Rg = np.meshgrid(p.Cf * (1 + box.C * np.linspace(-1, 1, 81)),
                              p.mu * (1 + box.mu * np.linspace(-1, 1, 9)),
                              p.Rmu_f * np.array([1 - box.R_mu, 1 + box.R_mu]), indexing="ij")
    F = fiala_force(lr.alpha_f_peak, Cg, mug, Rg, p.Fz_f)
    assert lr.Fyf_peak == pytest.approx(abs(F.max() + F.min()) / 2, rel=1e-3)
    # and every tire of the box can deliver it without passing its peak slip
    assert np.all(np.abs(fiala_peak(Cg, mug, Rg, p.Fz_f)[0]) >= lr.alpha_f_peak - 1e-12)


def test_driver_intent_matches_the_linear_bicycle_ode() -> None:
    p = VehicleParams()
    vx, h, delta = 15.0, 0.02, math.radians(2.0)
    intent = DriverIntent(p, h)
    for _ in range(50):
        intent.step(vx, delta)
    s1 = p.a * p.Cf - p.b * p.Cr
    A = np.array([[-(p.Cf + p.Cr) / (p.m * vx), -s1 / (p.m * vx) - vx],
                  [-s1 / (p.Iz * vx), -(p.a**2 * p.Cf + p.b**2 * p.Cr) / (p.Iz * vx)]])
    B = np.array([p.Cf / p.m, p.a * p.Cf / p.Iz])
    sol = solve_ivp(lambda t, x: A @ x + B * delta, (0, 50 * h), [0.0, 0.0], rtol=1e-11,
                    atol=1e-13)
    assert np.allclose(intent.x, sol.y[:, -1], rtol=1e-7, atol=1e-10)


def _fake_md(variables: list[tuple[str, str, str, str | None]]) -> SimpleNamespace:
    mv = [SimpleNamespace(name=n, causality=c, type=t, unit=u, declaredType=None,
                          valueReference=i, start=None) for i, (n, c, t, u) in enumerate(variables)]
    return SimpleNamespace(modelVariables=mv, modelName="Fake")


def test_interface_check_lists_every_problem_with_close_names() -> None:
    itf = bundled_interface("SingleTrack")
    md = _fake_md([
        ("delta_command", "input", "Real", "rad"),   # renamed: must be suggested
        ("ax_cmd", "input", "Real", "m/s2"),
        ("vx", "output", "Real", "m/s"),
        ("vy", "local", "Real", "m/s"),              # wrong causality
        ("r", "output", "Integer", "rad/s"),          # wrong type
    ])
    with pytest.raises(InterfaceError) as err:
        itf.check(md)
    msg = str(err.value)
    assert "steering: variable 'delta_cmd' missing" in msg and "delta_command" in msg
    assert "'vy' has causality 'local'" in msg
    assert "'r' is Integer" in msg
    assert "Cf_scale" in msg  # optional roles bound in the file are checked too
    assert "accel:" not in msg  # the one correct binding is not reported


def test_interface_units_and_signs_convert() -> None:
    itf = PlantInterface.from_dict({
        "inputs": {"steering": {"name": "sw", "unit": "deg"}, "accel": "a"},
        "outputs": {"vx": {"name": "v", "unit": "km/h"}, "vy": {"name": "vy", "sign": -1},
                    "r": {"name": "yaw", "unit": "deg/s", "sign": -1}},
    })
    assert itf.inputs["steering"].from_si(math.radians(3.0)) == pytest.approx(3.0)
    assert itf.outputs["vx"].to_si(72.0) == pytest.approx(20.0)
    assert itf.outputs["vy"].to_si(0.5) == -0.5
    assert itf.outputs["r"].to_si(10.0) == pytest.approx(-math.radians(10.0))


def test_interface_file_errors_are_listed() -> None:
    with pytest.raises(InterfaceError) as err:
        PlantInterface.from_dict({
            "inputs": {"steering": {"name": "d", "unit": "km/h"}, "wings": "w"},
            "outputs": {"vx": "vx", "vy": {"name": "vy", "sign": 2}},
        })
    msg = str(err.value)
    assert "unit 'km/h' cannot express 'rad'" in msg
    assert "unknown role 'wings'" in msg
    assert "required role 'accel'" in msg
    assert "sign must be 1 or -1" in msg
    assert "required role 'r'" in msg


def test_steering_ratio_is_the_vehicles() -> None:
    """The ratio is a validated vehicle parameter, declared by the interfaces' [vehicle]; a
    scenario's driver cannot set its own."""
    assert VehicleParams().steering_ratio == 15.0
    assert bundled_interface("SingleTrack").vehicle_params().steering_ratio == 15.0
    for bad in (0.0, -15.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="steering_ratio"):
            VehicleParams(steering_ratio=bad)
    with pytest.raises(InterfaceError, match=r"\[vehicle\] steering_ratio = 0"):
        PlantInterface.from_dict({"inputs": {"steering": "a", "accel": "b"},
                                  "outputs": {"vx": "vx", "vy": "vy", "r": "r"},
                                  "vehicle": {"steering_ratio": 0}})
    with pytest.raises(ScenarioError, match="ratio is the vehicle's"):
        scenario_from_dict({"scenario": {"duration": 1.0}, "initial": {"vx": 1.0},
                            "driver": {"kind": "sine", "steering_ratio": 1.0}})
    # the road-wheel request is the profile whatever the ratio: handwheel / ratio
    for ratio in (1.0, 15.0, 18.5):
        d = make_driver({"kind": "sine", "amplitude_deg": 10.0}, steering_ratio=ratio)
        assert d.handwheel(0.5, {})[0] / ratio == pytest.approx(math.radians(10.0), rel=1e-15)
