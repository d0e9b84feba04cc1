"""The C controller with ``qp_norm="polygon"`` against its Python twin (issue #11).

The polygon bound (:mod:`gcmpc_fmu.gcmpc.normbound`) replaces each epigraph block's 2^q sign
rows by 26 directions (q = 3: 364 rows instead of 112 over the 14 epigraph variables). The C
step reads these rows as data (``A``, ``neg_SX``, ``b0``, ``nsig``) and its warm start at a
design switch (``epigraph_rows`` in ``gcmpc_das.c``, ``DaqpBackend._epigraph_rows``) takes each
block as ``nsig / nt`` rows and keeps its largest one, whatever the rows are: so nothing in the
C code knows the 1-norm. Checked here as the equality tests do (``test_controller_fmu.py``):
a library built for the polygon twin (``make_controller("gcmpc", **C_SETTINGS,
qp_norm="polygon")``, no deadline), every step's command within ``TOL_RAD`` and the same status
and reason, on the slalom's recorded bench run and on seeded random in-range states (every
step a jump: a design switch almost every step, the warm start's epigraph rows exercised).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _bench_helpers import run_bench

from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu import das
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc.normbound import norm_bound_rows
from gcmpc_fmu.threads import single_blas_thread
from testbench.scenario import load_scenario

TOL_RAD = 5e-9  # rad: the equality tests' tolerance (test_controller_fmu.py's docstring)
RANDOM_SEED, RANDOM_STEPS = 11, 300


def _python_twin():
    return make_controller("gcmpc", deadline=None, **C_SETTINGS, qp_norm="polygon")


@pytest.fixture(scope="module")
def pbuild(tmp_path_factory):
    root = tmp_path_factory.mktemp("cpoly")
    with single_blas_thread():
        return build_controller(root / "fmus", root / "lib", controller=_python_twin())


def _reason(o) -> str:
    return das.REASONS[o.reason - 1] if o.reason else ""


def _compare(c: CController, steps, cmds) -> tuple[float, list[int], int]:
    """The C step on ``steps`` from a reset against the Python commands: the worst angle
    difference, the steps that differ (angle, status or reason) and how many switch design."""
    c.reset()
    worst, bad, switches, last = 0.0, [], 0, -1
    for k, ((vx, vy, r, dd), cmd) in enumerate(zip(steps, cmds, strict=True)):
        o = c.step(vx, vy, r, dd)
        err = abs(o.delta - cmd.delta)
        worst = max(worst, err)
        if not (err <= TOL_RAD and vocabulary.name_of(o.status) == cmd.status
                and _reason(o) == cmd.reason):
            bad.append(k)
        if o.design >= 0:
            switches += last >= 0 and o.design != last
            last = o.design
    return worst, bad, switches


def test_the_exported_rows_are_the_polygon(pbuild):
    py = _python_twin()
    data = export_controller(py)
    assert data.strings["data_sha256"] == pbuild.data_sha256
    one = export_controller(make_controller("gcmpc", deadline=None, **C_SETTINGS))
    assert data.strings["data_sha256"] != one.strings["data_sha256"]
    S = norm_bound_rows(3, "polygon")
    for g, g1 in zip(data.designs, one.designs, strict=True):
        assert g["q"] == 3 and g["nsig"] == g["nt"] * S.shape[0] == 26 * g["nt"]
        assert g1["nsig"] == 8 * g1["nt"] and g["mr"] - g1["mr"] == g["nsig"] - g1["nsig"]


def test_c_polygon_equals_python_on_the_slalom(pbuild, plant_fmus, tmp_path):
    ctrl = _python_twin()
    calls = []
    step = ctrl.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append(((meas.vx, meas.vy, meas.r, dd), cmd))
        return cmd

    ctrl.step = recorder
    assert run_bench(load_scenario("slalom"), tmp_path, plant_fmus["fmi2"], controller=ctrl).ok
    c = CController(pbuild.shared_lib)
    c.set_deadline(None)
    worst, bad, switches = _compare(c, [x for x, _ in calls], [cmd for _, cmd in calls])
    statuses = {s: sum(cmd.status == s for _, cmd in calls) for s in das.STATUSES}
    print(f"slalom, polygon: {len(calls)} steps, {switches} design switches, max |delta_C - "
          f"delta_py| = {worst:.3g} rad, statuses {statuses}")
    assert len(calls) > 200 and switches > 10 and not bad, f"steps differing: {bad[:10]}"


def test_c_polygon_equals_python_on_random_in_range_states(pbuild):
    """Seeded random states inside the controller's ranges of accepted measurements
    (``max_abs_vx`` etc.: vx in [0, 100] m/s, vy in [-30, 30] m/s, r in [-5, 5] rad/s, the
    driver's angle in [-pi/2, pi/2]), one sequence, every step a jump from the last."""
    py = _python_twin()
    st = py.settings
    rng = np.random.default_rng(RANDOM_SEED)
    steps = [(rng.uniform(0.0, st.max_abs_vx), rng.uniform(-st.max_abs_vy, st.max_abs_vy),
              rng.uniform(-st.max_abs_r, st.max_abs_r),
              rng.uniform(-st.max_abs_delta, st.max_abs_delta)) for _ in range(RANDOM_STEPS)]
    cmds = [py.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd) for vx, vy, r, dd in steps]
    c = CController(pbuild.shared_lib)
    c.set_deadline(None)
    worst, bad, switches = _compare(c, steps, cmds)
    kinds = {}
    for cmd in cmds:
        key = cmd.status + (f"/{cmd.reason}" if cmd.reason else "")
        kinds[key] = kinds.get(key, 0) + 1
    print(f"random (seed {RANDOM_SEED}), polygon: {len(steps)} steps, {switches} design "
          f"switches, max |delta_C - delta_py| = {worst:.3g} rad, statuses {kinds}")
    assert all(math.isfinite(cmd.delta) for cmd in cmds)
    assert switches > RANDOM_STEPS // 2 and not bad, f"steps differing: {bad[:10]}"
