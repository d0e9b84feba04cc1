"""The C controller with ``qp_norm="polygon"`` against its Python twin (issue #11).

The polygon bound (:mod:`gcmpc_fmu.gcmpc.normbound`) replaces each epigraph block's 2^q sign
rows by 26 directions (q = 3: 364 rows instead of 112 over the 14 epigraph variables). The C
step reads these rows as data (``A``, ``neg_SX``, ``b0``, ``nsig``) and its warm start at a
design switch (``epigraph_rows`` in ``gcmpc_das.c``, ``DaqpBackend._epigraph_rows``) takes each
block as ``nsig / nt`` rows and keeps its largest one, whatever the rows are: nothing in the C
code knows the 1-norm. A library is built for the polygon twin (``make_controller("gcmpc",
**C_SETTINGS, qp_norm="polygon")``, no deadline) and replayed on the slalom's recorded bench
run and on seeded random in-range states (every step a jump: a design switch on most steps,
the handed-over epigraph rows exercised).

Against the Python twin on the C controller's DAQP build (the backend option ``library``, as
``test_python_on_the_c_daqp_build_equals_c_to_rounding``): every step's angle within 1e-11 rad,
the same status and reason, except where the DAQP of one side fails on a nearly degenerate step
(cycling, the iteration limit; at most 1 % of the steps; the steps after it compared again once
the two commands agree); the iteration counts are printed. Against the Python twin on
the PyPI wheel (the bench's controller): the polygon's QPs are more degenerate (up to 26 rows
per epigraph variable, many of them active together), and the two DAQP builds (the same release
and flags, another compiler) part on a few slalom steps: measured, step 477 cycles warm and cold
on the sdist build (saturated fallback, reason solver-failed; the wheel solves it in 38
iterations), the 7 steps after it differ while the plans re-converge (down to 6e-9 rad), and
step 327 ends 3.7e-6 rad apart (both solved, 36 / 45 iterations); the 1-norm's slalom has none.
On the random states both norms part alike (a DAQP failure on one build only: 8 of 300 envelope
steps for either norm). So the wheel comparison is printed, and asserted only on the steps where
both sides solved from the same previous command: within ``TOL_RAD`` except for at most 1 % of
them.
"""

from __future__ import annotations

import itertools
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
SAME_BUILD_TOL = 1e-11  # rad: the same DAQP code on both sides (numpy's and C's rounding)
RANDOM_SEED, RANDOM_STEPS = 11, 300


def _python_twin(c_daqp: bool = False):
    """The FMU's Python twin; ``c_daqp``: on the C controller's DAQP build."""
    extra = {}
    if c_daqp:
        from fmu_build.controller.daqp_c import daqp_model_library

        so = das._default_solver_options()
        so["daqp"]["library"] = str(daqp_model_library())
        extra["solver_options"] = so
    return make_controller("gcmpc", deadline=None, **C_SETTINGS, qp_norm="polygon", **extra)


@pytest.fixture(scope="module")
def pbuild(tmp_path_factory):
    root = tmp_path_factory.mktemp("cpoly")
    with single_blas_thread():
        return build_controller(root / "fmus", root / "lib", controller=_python_twin())


class _Out:
    """A copy of one C step's outputs."""

    def __init__(self, o) -> None:
        self.delta, self.status, self.reason = o.delta, o.status, o.reason
        self.iterations, self.design = o.iterations, o.design


def _reason(o) -> str:
    return das.REASONS[o.reason - 1] if o.reason else ""


def _iterations(py, steps) -> tuple[list, list[int]]:
    """The Python commands on ``steps`` from a reset and each step's DAQP iterations."""
    from gcmpc_fmu.gcmpc import backend_daqp

    its: list[int] = []
    orig = backend_daqp.DaqpBackend.solve

    def counted(self):
        res = orig(self)
        its[-1] += res.iterations
        return res

    py.reset()
    cmds = []
    backend_daqp.DaqpBackend.solve = counted
    try:
        for vx, vy, r, dd in steps:
            its.append(0)
            cmds.append(py.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd))
    finally:
        backend_daqp.DaqpBackend.solve = orig
    return cmds, its


def _check(pbuild, name: str, steps, wheel_cmds) -> None:
    """The C step on ``steps`` against the twin on the C DAQP build (required: every step)
    and against ``wheel_cmds`` (the twin on the PyPI wheel: see the module docstring)."""
    c = CController(pbuild.shared_lib)
    c.set_deadline(None)
    c.reset()
    outs = [_Out(c.step(*x)) for x in steps]  # (the step reuses its output struct)
    same_cmds, same_its = _iterations(_python_twin(c_daqp=True), steps)
    # the command, status and reason are the controller's output (iteration counts printed);
    # on nearly degenerate steps even the same DAQP code, on vectors rounded apart, may fail
    # (cycle, iteration limit) on one side only (seen at seed 2011: 2 of 300 random steps):
    # printed, and the next steps, which start from two different commands, are compared
    # again once the commands agree; every other step must agree
    worst, bad, parted, prev_same = 0.0, [], [], True
    for k, (o, cmd) in enumerate(zip(outs, same_cmds, strict=True)):
        err = abs(o.delta - cmd.delta)
        same = (err <= SAME_BUILD_TOL and vocabulary.name_of(o.status) == cmd.status
                and _reason(o) == cmd.reason)
        if (o.reason or cmd.reason) and not same:
            parted.append(k)
        elif prev_same:
            worst = max(worst, err)
            if not same:
                bad.append(k)
        prev_same = err <= SAME_BUILD_TOL
    designs = [o.design for o in outs if o.design >= 0]
    switches = sum(a != b for a, b in itertools.pairwise(designs))
    kinds: dict[str, int] = {}
    for o in outs:
        key = vocabulary.name_of(o.status) + (f"/{_reason(o)}" if o.reason else "")
        kinds[key] = kinds.get(key, 0) + 1
    # against the wheel: the steps where both solved from the same previous command
    w_worst, w_over, w_parted, n_both, prev_same = 0.0, [], [], 0, True
    for k, (o, cmd) in enumerate(zip(outs, wheel_cmds, strict=True)):
        err = abs(o.delta - cmd.delta)
        same = (err <= TOL_RAD and vocabulary.name_of(o.status) == cmd.status
                and _reason(o) == cmd.reason)
        if o.reason or cmd.reason:
            if not same:
                w_parted.append(k)
        elif prev_same:
            n_both += 1
            w_worst = max(w_worst, err)
            if not same:
                w_over.append(k)
        prev_same = err <= TOL_RAD
    print(f"{name}, polygon: {len(steps)} steps, {switches} design switches, statuses {kinds}; "
          f"C DAQP build: max |delta_C - delta_py| = {worst:.3g} rad, iterations equal on "
          f"{sum(a.iterations == b for a, b in zip(outs, same_its, strict=True))}, a DAQP "
          f"failure on one side only on {parted[:10]}; wheel: "
          f"{len(w_over)} of {n_both} steps solved on both sides over {TOL_RAD:g} rad "
          f"{w_over[:10]} (max {w_worst:.3g} rad), a DAQP failure on one side only on "
          f"{w_parted[:10]}")
    assert not bad, f"steps differing from the twin on the C DAQP build: {bad[:10]}"
    assert len(parted) <= 0.01 * len(steps), parted[:10]
    assert switches > 10
    assert len(w_over) <= 0.01 * n_both, w_over[:10]


def test_the_exported_rows_are_the_polygon(pbuild):
    data = export_controller(_python_twin())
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
    assert len(calls) > 200
    _check(pbuild, "slalom", [x for x, _ in calls], [cmd for _, cmd in calls])


@pytest.mark.parametrize("where", ["accepted", "envelope"])
def test_c_polygon_equals_python_on_random_in_range_states(pbuild, where):
    """Seeded random states, one sequence, every step a jump from the last: "accepted" over
    the controller's ranges of accepted measurements (``max_abs_vx`` etc.: vx in [0, 100] m/s,
    vy in [-30, 30] m/s, r in [-5, 5] rad/s, the driver's angle in [-pi/2, pi/2]: mostly
    saturated fallbacks at DAQP's iteration limit), "envelope" near the handling envelope (vx
    in [8, 35] m/s, |vy| <= 1.5 m/s, |r| <= 0.6 rad/s, |driver angle| <= 0.1 rad: mostly
    solved, optimal or soft)."""
    py = _python_twin()
    st = py.settings
    rng = np.random.default_rng(RANDOM_SEED)
    if where == "accepted":
        lo = (0.0, -st.max_abs_vy, -st.max_abs_r, -st.max_abs_delta)
        hi = (st.max_abs_vx, st.max_abs_vy, st.max_abs_r, st.max_abs_delta)
    else:
        lo, hi = (8.0, -1.5, -0.6, -0.1), (35.0, 1.5, 0.6, 0.1)
    steps = [tuple(float(v) for v in rng.uniform(lo, hi)) for _ in range(RANDOM_STEPS)]
    wheel, _ = _iterations(py, steps)
    assert all(math.isfinite(cmd.delta) for cmd in wheel)
    _check(pbuild, f"random {where} (seed {RANDOM_SEED})", steps, wheel)
