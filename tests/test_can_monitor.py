"""Angle / rate safety monitor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu.can.monitor import AngleRateMonitor, MonitorConfig

DT = 0.02


def test_rate_table_interpolates_and_holds_ends() -> None:
    cfg = MonitorConfig()
    m = AngleRateMonitor(cfg)
    assert m.rate_limit(0.0) == pytest.approx(cfg.rate_max[0])
    assert m.rate_limit(-15.0) == pytest.approx(0.5 * (cfg.rate_max[1] + cfg.rate_max[2]))
    assert m.rate_limit(100.0) == pytest.approx(cfg.rate_max[-1])
    assert m.rate_limit(math.nan) == pytest.approx(min(cfg.rate_max))


def test_rate_and_angle_limits_hold_on_random_targets() -> None:
    m = AngleRateMonitor()
    rng = np.random.default_rng(1)
    prev = 0.0
    for _ in range(2000):
        vx = float(rng.uniform(0, 40))
        target = float(rng.uniform(-1.5, 1.5))
        res = m.apply(target, prev, vx, DT)
        assert abs(res.delta - prev) <= m.rate_limit(vx) * DT + 1e-12 or res.angle_limited
        assert abs(res.delta) <= m.config.angle_max + 1e-12
        if not (res.rate_limited or res.angle_limited):
            assert res.delta == target
        prev = res.delta


def test_ramp_reaches_target_in_the_expected_number_of_steps() -> None:
    m = AngleRateMonitor()
    vx = 30.0
    step = m.rate_limit(vx) * DT
    target, prev, n = math.radians(10.0), 0.0, 0
    while prev != target:
        prev = m.apply(target, prev, vx, DT).delta
        n += 1
    assert n == math.ceil(target / step)


def test_nan_target_keeps_previous() -> None:
    m = AngleRateMonitor()
    res = m.apply(math.nan, 0.1, 10.0, DT)
    assert res.target_invalid and res.delta == 0.1
    assert m.apply(math.inf, None, 10.0, DT).delta == 0.0


def test_bad_config_and_dt() -> None:
    with pytest.raises(ValueError, match="ascending"):
        MonitorConfig(rate_vx=(0.0, 0.0), rate_max=(1.0, 1.0))
    with pytest.raises(ValueError, match="same"):
        MonitorConfig(rate_vx=(0.0,), rate_max=(1.0, 1.0))
    with pytest.raises(ValueError, match="dt"):
        AngleRateMonitor().apply(0.0, 0.0, 0.0, 0.0)


def test_rate_limit_is_numpy_interp_exactly() -> None:
    cfg = MonitorConfig()
    m = AngleRateMonitor(cfg)
    rng = np.random.default_rng(5)
    for vx in [*rng.uniform(-50.0, 60.0, 2000), *cfg.rate_vx, 0.0]:
        assert m.rate_limit(float(vx)) == float(np.interp(abs(vx), cfg.rate_vx, cfg.rate_max))


def test_table_interpolation_equals_numpy_interp():
    """steering_limits.interp gives numpy.interp's value bit for bit on both tables: random
    speeds, the knots, their neighbouring floats, beyond both ends (seed printed)."""
    from gcmpc_fmu.steering_limits import ANGLE_LIMIT, ANGLE_VX, RATE_MAX, RATE_VX, interp

    print("seed=3")
    rng = np.random.default_rng(3)
    knots = np.array(RATE_VX + ANGLE_VX)
    xs = np.concatenate([rng.uniform(-5.0, 45.0, 20000), knots, np.nextafter(knots, 50.0),
                         np.nextafter(knots, -50.0), [1e9, -1e9, 0.0]])
    for x in xs.tolist():
        for xp, fp in ((RATE_VX, RATE_MAX), (ANGLE_VX, ANGLE_LIMIT)):
            assert interp(x, xp, fp) == float(np.interp(x, xp, fp)), x
