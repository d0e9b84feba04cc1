"""The step into pass-through (vx below ``vx_min``) keeps the DAS's own rate guard.

Below ``vx_min`` the driver's request is passed through, inside the rack's range; from the last
command it moves by at most ``rate_step(vx)`` per step (``rate_fraction`` of the rack's rate
limit, :mod:`gcmpc_fmu.steering_limits`), as every assisted step does, so the ECU's and the
rack's monitors stay a safety net on the way from assistance to pass-through too. Without a
previous command (after new / reset) only the rack's range applies. The same in the Python
controller and in the C library (their commands equal).
"""

from __future__ import annotations

import pytest

from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS
from gcmpc_fmu import steering_limits
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.threads import single_blas_thread

ASSISTED = (3.2, 0.05, 0.1, 0.1)  # vx [m/s], vy [m/s], r [rad/s], driver [rad]: above vx_min


@pytest.fixture(scope="module")
def pair():
    with single_blas_thread():
        lib = build_controller().shared_lib
    return make_controller("gcmpc", deadline=None, **C_SETTINGS), CController(lib)


def _py(py, u):
    return py.step(VehicleMeasurement(t=0.0, vx=u[0], vy=u[1], r=u[2]), u[3]).delta


@pytest.mark.parametrize("dd", [-0.6, 0.6, -1.0])
def test_the_step_into_pass_through_is_rate_guarded(pair, dd):
    py, c = pair
    py.reset()
    c.reset()
    c.set_deadline(None)
    prev_py = prev_c = None
    for _ in range(3):
        prev_py, prev_c = _py(py, ASSISTED), c.step(*ASSISTED).delta
    assert abs(prev_py - prev_c) <= 5e-9
    amax = steering_limits.ANGLE_MAX
    target = min(max(dd, -amax), amax)
    for k in range(60):  # at 2.9 m/s the driver asks for dd: the command walks there
        u = (2.9, 0.0, 0.0, dd)
        d_py, d_c = _py(py, u), c.step(*u).delta
        h = py.rate_step(u[0])
        assert abs(d_py - prev_py) <= h * (1 + 1e-12), (k, d_py, prev_py, h)
        assert abs(d_c - prev_c) <= h * (1 + 1e-12), (k, d_c, prev_c, h)
        assert abs(d_py) <= amax and abs(d_c) <= amax
        assert abs(d_py - d_c) <= 5e-9, (k, d_py, d_c)
        prev_py, prev_c = d_py, d_c
    # it got there: the guard lags the driver, it does not hold the command
    assert prev_py == pytest.approx(target, abs=1e-12) and prev_c == pytest.approx(target, abs=1e-9)


def test_without_a_previous_command_only_the_rack_applies(pair):
    py, c = pair
    py.reset()
    c.reset()
    c.set_deadline(None)
    u = (2.0, 0.0, 0.0, 0.3)
    assert _py(py, u) == pytest.approx(0.3) and c.step(*u).delta == pytest.approx(0.3)
