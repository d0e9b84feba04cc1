"""The DAS controller hands every solve the envelope bounds valid over the horizon's speed range
(``DasSettings.ax_max``): each row's smallest bound over [vx - dv, vx + dv], dv = ax_max N Ts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.gcmpc import GCMPC

GRID = dict(vx_grid=(10.0, 25.0), alpha_grid_deg=(-2.0, 0.0, 2.0))


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_ax_max_must_be_a_finite_nonnegative_acceleration(bad) -> None:
    with pytest.raises(ValueError, match="ax_max"):
        DasSettings(ax_max=bad)


@pytest.mark.parametrize("ax_max", [0.0, 2.0, 5.0])
def test_every_solve_gets_the_bounds_of_the_speed_interval(ax_max, tmp_path, monkeypatch):
    ctl = make_controller("gcmpc", cache_dir=tmp_path, ax_max=ax_max, deadline=None, **GRID)
    seen: list[np.ndarray] = []
    solve = GCMPC.solve

    def spy(self, x0, *args, **kwargs):
        seen.append(np.array(kwargs["o"]))
        return solve(self, x0, *args, **kwargs)

    monkeypatch.setattr(GCMPC, "solve", spy)
    ctl.reset()
    for vx in (12.0, 20.0, 24.0):
        seen.clear()
        ctl.step(VehicleMeasurement(t=0.0, vx=vx, vy=0.0, r=0.0), 0.01)
        assert seen, "no solve"
        cons = ctl.schedule.select(vx, 0.0).constraints
        dv = ax_max * ctl.spec.horizon * ctl.spec.Ts
        np.testing.assert_array_equal(seen[-1], cons.o_at(vx, dv))
        if ax_max > 0.0:  # tighter than the measured speed's bounds on the yaw and slip rows
            assert np.all(seen[-1][:4] < cons.o_at(vx)[:4])
