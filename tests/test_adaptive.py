"""The friction-adaptive GCMPC (gcmpc_fmu.adaptive): level selection from the friction bound,
switching with hysteresis, state handed over; tiny schedules (one grid cell) keep it fast."""

from __future__ import annotations

import math

import pytest

from gcmpc_fmu.adaptive import BELOW_DESIGNS, DEFAULT_LEVELS, REASONS, make_adaptive, select_level
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

LEVELS = (1.0, 0.75, 0.55)


def test_select_level_covers_the_lowest_admitted_friction() -> None:
    s = 0.1
    assert select_level(LEVELS, 1.0, s, 0.70) == 1  # 0.75 x 0.9 = 0.675 <= 0.70
    assert select_level(LEVELS, 1.0, s, 0.674) == 2
    assert select_level(LEVELS, 1.0, s, 0.95) == 0
    for lo in (0.5, 0.6, 0.8, 1.0, 1.2):  # the highest level whose box's lowest mu is <= lo
        i = select_level(LEVELS, 1.0, s, lo)
        assert i is not None and LEVELS[i] * (1 - s) <= lo
        assert all(lv <= LEVELS[i] or lv * (1 - s) > lo for lv in LEVELS)


def test_select_level_says_when_the_bound_is_below_every_design() -> None:
    """A lower end below the lowest box (0.55 x 0.9 = 0.495): no design covers the worst
    friction the bound admits; select_level says so (None) instead of naming the lowest."""
    s = 0.1
    for lo in (0.2, 0.3, 0.494):  # 0.2: nothing known yet (the estimator's prior)
        assert select_level(LEVELS, 1.0, s, lo) is None
    assert select_level(LEVELS, 1.0, s, 0.495) == 2


def test_default_levels_reach_the_estimators_prior() -> None:
    """With the default box, the lowest default level's box reaches the estimator's prior lower
    end, so every bound the estimator can give has a design that covers it."""
    s_mu, prior_lo = UncertaintyBox().mu, FrictionEstimator.prior[0]
    i = select_level(DEFAULT_LEVELS, 1.0, s_mu, prior_lo)
    assert i is not None and DEFAULT_LEVELS[i] * (1 - s_mu) <= prior_lo
    assert DEFAULT_LEVELS[i] == min(DEFAULT_LEVELS)


def test_below_every_design_is_flagged_on_the_command(tmp_path) -> None:
    """Levels whose lowest box (0.495) is above the prior's 0.2: from the start the bound admits
    a friction below every design; the controller runs the lowest design and each such step's
    command carries the reason "friction-below-designs", counted; once the lower end reaches the
    lowest box the flag stops (no deadline: a first solve's set-up is not a deadline miss)."""
    ctrl = make_adaptive(vehicle=VehicleParams(), box=UncertaintyBox(), Ts=0.02,
                         levels=LEVELS, up_hold=0.5, vx_grid=(10.0,), alpha_grid_deg=(0.0,),
                         horizon=4, cache_dir=tmp_path, deadline=None)
    ctrl.reset()
    assert BELOW_DESIGNS in REASONS and ctrl.estimator.bound[0] < 0.495
    t = 0.0
    for _ in range(3):
        cmd = ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.01)
        t += 0.02
        assert ctrl.active == 2 and cmd.reason == BELOW_DESIGNS and math.isfinite(cmd.delta)
    assert ctrl.below_designs == 3 and ctrl.reasons == {BELOW_DESIGNS: 3}
    ctrl.estimator.front.lo = ctrl.estimator.rear.lo = 0.5  # inside the lowest box now
    cmd = ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.01)
    assert ctrl.active == 2 and cmd.reason == ""
    assert ctrl.below_designs == 3 and ctrl.reasons == {BELOW_DESIGNS: 3}
    ctrl.reset()
    assert ctrl.below_designs == 0 and ctrl.reasons == {}


def test_one_step_model_is_the_active_designs(tmp_path) -> None:
    """The bench's model-validity check needs the model of the design that made the command:
    the active level's, before and after a switch."""
    ctrl = make_adaptive(vehicle=VehicleParams(), box=UncertaintyBox(), Ts=0.02,
                         levels=LEVELS, up_hold=0.0, vx_grid=(10.0,), alpha_grid_deg=(0.0,),
                         horizon=4, cache_dir=tmp_path)
    ctrl.reset()
    assert ctrl.one_step_model() is None  # no step yet
    ctrl.step(VehicleMeasurement(t=0.0, vx=10.0, vy=0.0, r=0.0), 0.01)
    m = ctrl.one_step_model()
    assert ctrl.active == 2 and m is not None
    assert m["F"] is ctrl.controllers[2].one_step_model()["F"]
    ctrl.estimator.front.lo = ctrl.estimator.rear.lo = 0.95  # a dry road: switch up now
    ctrl.step(VehicleMeasurement(t=0.02, vx=10.0, vy=0.0, r=0.0), 0.01)
    m = ctrl.one_step_model()
    assert ctrl.active == 0 and m["F"] is ctrl.controllers[0].one_step_model()["F"]
    assert m["F"] is not ctrl.controllers[2].one_step_model()["F"]


def test_adaptive_run_reports_model_validity(plant_fmus, tmp_path) -> None:
    """A bench run of the adaptive controller (2 s of the slalom, friction not told) measures
    the one-step condition of the active design: summary.json has model_validity."""
    from testbench.master import run_scenario
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    slalom = load_scenario("slalom").with_overrides(duration=2.0)
    setup = build_setup(slalom, plant_fmus["fmi2"], "gcmpc-adaptive", seed=0)
    ctrl = make_adaptive(vehicle=setup.design_vehicle, box=setup.box, Ts=setup.step,
                         levels=LEVELS, vx_grid=(10.0,), alpha_grid_deg=(0.0,), horizon=4,
                         cache_dir=tmp_path / "cache")
    res = run_scenario(setup, tmp_path / "r", controller=ctrl)
    assert res.ok and res.summary["controller"] == "gcmpc-adaptive"
    mv = res.summary["model_validity"]
    assert mv["steps"] == 99 and mv["rows"] == ["vy", "r"]


def test_adaptive_switches_up_after_the_hold_and_hands_over_state(tmp_path) -> None:
    ctrl = make_adaptive(vehicle=VehicleParams(), box=UncertaintyBox(), Ts=0.02,
                         levels=LEVELS, up_hold=0.5, vx_grid=(10.0,), alpha_grid_deg=(0.0,),
                         horizon=4, cache_dir=tmp_path)
    ctrl.reset()
    assert ctrl.active == 2 and ctrl.spec.Ts == 0.02
    cmd = ctrl.step(VehicleMeasurement(t=0.0, vx=10.0, vy=0.0, r=0.0), 0.01)
    assert math.isfinite(cmd.delta)
    # tell the estimator the road is dry (its bound's lower end at 0.95)
    ctrl.estimator.front.lo = ctrl.estimator.rear.lo = 0.95
    t, switched_at = 0.02, None
    for _ in range(40):
        ctrl.estimator.front.lo = max(ctrl.estimator.front.lo, 0.95)
        ctrl.estimator.rear.lo = max(ctrl.estimator.rear.lo, 0.95)
        cmd = ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.01)
        assert math.isfinite(cmd.delta)
        if ctrl.active == 0 and switched_at is None:
            switched_at = t
            assert ctrl.controllers[0]._delta_prev is not None  # state handed over
        t += 0.02
    assert switched_at is not None and switched_at >= 0.5 - 1e-9
    # a low bound switches down at once
    ctrl.estimator.front.lo = ctrl.estimator.rear.lo = 0.5
    ctrl.estimator.front.hi = ctrl.estimator.rear.hi = 0.6
    ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.01)
    assert ctrl.active == 2
    assert ctrl.level_log[-1][1] == 0.55


def test_switch_hands_over_the_actuator_angle(tmp_path) -> None:
    """With a compensated steering actuator the new design continues from the old design's
    propagated road-wheel angle (not from the driver's request, its own start guess)."""
    from gcmpc_fmu.actuator import SteeringActuator

    act = SteeringActuator(0.05, 1.0)
    ctrl = make_adaptive(vehicle=VehicleParams(), box=UncertaintyBox(), Ts=0.02,
                         levels=LEVELS, up_hold=0.0, vx_grid=(10.0,), alpha_grid_deg=(0.0,),
                         horizon=4, cache_dir=tmp_path, actuator_tau=act.tau,
                         actuator_rate_max=act.rate_max)
    ctrl.reset()
    t = 0.0
    for k in range(5):  # a moving request on the low level: the actuator's angle lags it
        ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.004 * k)
        t += 0.02
    old = ctrl.controllers[ctrl.active]
    before = old._delta_act
    assert before is not None and ctrl.controllers[0]._delta_act is None
    ctrl.estimator.front.lo = ctrl.estimator.rear.lo = 0.95  # a dry road: switch up now
    cmd = ctrl.step(VehicleMeasurement(t=t, vx=10.0, vy=0.0, r=0.0), 0.02)
    assert ctrl.active == 0
    assert ctrl.controllers[0]._delta_act == pytest.approx(act.step(before, cmd.delta, 0.02)[0],
                                                           abs=1e-15)
