"""The friction-adaptive GCMPC (gcmpc_fmu.adaptive): level selection from the friction bound,
switching with hysteresis, state handed over; tiny schedules (one grid cell) keep it fast."""

from __future__ import annotations

import math

import pytest

from gcmpc_fmu.adaptive import make_adaptive, select_level
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

LEVELS = (1.0, 0.75, 0.55)


def test_select_level_covers_the_lowest_admitted_friction() -> None:
    s = 0.1
    assert select_level(LEVELS, 1.0, s, 0.2) == 2  # nothing known: the lowest level
    assert select_level(LEVELS, 1.0, s, 0.70) == 1  # 0.75 x 0.9 = 0.675 <= 0.70
    assert select_level(LEVELS, 1.0, s, 0.674) == 2
    assert select_level(LEVELS, 1.0, s, 0.95) == 0
    for lo in (0.3, 0.5, 0.6, 0.8, 1.0, 1.2):  # the chosen box's lowest mu is below lo
        i = select_level(LEVELS, 1.0, s, lo)
        assert LEVELS[i] * (1 - s) <= lo or i == 2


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
