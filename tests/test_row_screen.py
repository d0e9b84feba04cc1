"""The row screening of the DAQP solve (``backend_daqp.SCREEN_KEEP`` / ``SCREEN_SLACK``; C:
``screen_rows`` in ``gcmpc_das.c``) is exact: a screened solve ends at the full QP's optimum.

Before a warm solve the rows far from active at a reference point (the last solution, or the
handed-over x at a design switch) are flagged DAQP_IMMUTABLE (DAQP never adds them), and after
DAQP's optimum every flagged row is evaluated; a violated one is let in and DAQP solves again.
Compared here, on the same recorded inputs, with the unscreened solve (option
``screen_keep`` 0), both on the C controller's DAQP build (option ``library``: the wheel cannot
flag rows in place): every step's command within TOL_RAD (the solver's tolerance, as the
C / Python equality tests), the same status and reason; the C library (screening on, exported)
against the unscreened Python twin likewise. Without the a-posteriori check the screened
solutions violate rows that the unscreened optimum has active and the commands part (checked
by removing it: ``test_without_the_check_the_commands_part``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu import das
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc import backend_daqp
from gcmpc_fmu.gcmpc.backend_daqp import SCREEN_KEEP, SCREEN_SLACK, DaqpBackend, screen_settings
from gcmpc_fmu.threads import single_blas_thread

TOL_RAD = 5e-9  # rad: the equality tests' tolerance (test_controller_fmu.py)
SEED, STEPS = 23, 300
MIN_BOTH, MAX_STEPS = 75, 2400  # comparisons the random test needs; the steps it may draw


def _twin(screen_keep: int | None = None, time_limit: float | None = None, **extra):
    """The FMU's Python twin on the C DAQP build; ``screen_keep`` 0: no screening;
    ``time_limit`` [s]: DAQP's own."""
    from fmu_build.controller.daqp_c import daqp_model_library

    so = das._default_solver_options()
    so["daqp"]["library"] = str(daqp_model_library())
    if screen_keep is not None:
        so["daqp"]["screen_keep"] = screen_keep
    if time_limit is not None:
        so["daqp"]["time_limit"] = time_limit
    return make_controller("gcmpc", deadline=None, **C_SETTINGS, solver_options=so, **extra)


def _replay(ctrl, steps):
    """Commands of ``ctrl`` on ``steps`` (vx, vy, r, driver) from a reset, and the screening's
    counts: solves with rows left out, DAQP re-solves after the check, rows left out at the end."""
    counts = {"screened": 0, "resolves": 0, "left_out": 0}
    orig = DaqpBackend.solve

    def counted(self):
        res = orig(self)
        counts["resolves"] += self.screen_solves - 1
        counts["screened"] += self.screened > 0 or self.screen_solves > 1
        counts["left_out"] += self.screened
        return res

    ctrl.reset()
    cmds = []
    DaqpBackend.solve = counted
    try:
        for vx, vy, r, dd in steps:
            cmds.append(ctrl.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd))
    finally:
        DaqpBackend.solve = orig
    return cmds, counts


def _compare(a, b) -> tuple[float, list[int]]:
    """max |delta_a - delta_b| [rad] and the steps over TOL_RAD or of another status/reason."""
    worst, bad = 0.0, []
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        err = abs(x.delta - y.delta)
        worst = max(worst, err)
        if not (err <= TOL_RAD and x.status == y.status and x.reason == y.reason):
            bad.append(k)
    return worst, bad


@pytest.fixture(scope="module")
def cbuild_default():
    with single_blas_thread():
        return build_controller()


def _random_steps(seed: int, n: int = STEPS) -> list[tuple[float, float, float, float]]:
    """Near the handling envelope, every step a jump (a design switch on most steps); a
    longer sequence of one seed starts with the shorter one."""
    rng = np.random.default_rng(seed)
    lo, hi = (8.0, -1.5, -0.6, -0.1), (35.0, 1.5, 0.6, 0.1)
    return [tuple(float(v) for v in rng.uniform(lo, hi)) for _ in range(n)]


def test_screened_equals_unscreened_on_the_slalom(slalom_steps):
    with single_blas_thread():
        scr, n = _replay(_twin(), slalom_steps)
        full, n0 = _replay(_twin(screen_keep=0), slalom_steps)
    worst, bad = _compare(scr, full)
    print(f"slalom: screened vs unscreened max |delta difference| {worst:.3g} rad; solves with "
          f"rows left out {n['screened']} of {len(slalom_steps)}, re-solves after the check "
          f"{n['resolves']}, rows left out at the optima {n['left_out']} (unscreened: {n0})")
    assert not bad, bad[:10]
    assert n["screened"] > 0.8 * len(slalom_steps) and n["resolves"] > 0
    assert n0 == {"screened": 0, "resolves": 0, "left_out": 0}


def _part_counts(scr, full):
    """Screened vs unscreened commands of one replay: (max |delta difference| [rad] and the
    differing steps over the steps where both solved from the same previous command, their
    number, the fallbacks on one side only: screened, unscreened)."""
    worst, bad, both, prev_same = 0.0, [], 0, True
    fail_scr = fail_full = 0
    for k, (x, y) in enumerate(zip(scr, full, strict=True)):
        err = abs(x.delta - y.delta)
        if x.reason or y.reason:  # a DAQP failure (or another fallback) on a side
            fail_scr += bool(x.reason) and not y.reason
            fail_full += bool(y.reason) and not x.reason
        elif prev_same:
            both += 1
            worst = max(worst, err)
            if not (err <= TOL_RAD and x.status == y.status):
                bad.append(k)
        prev_same = err <= TOL_RAD
    return worst, bad, both, fail_scr, fail_full


@pytest.mark.parametrize("norm", ["1-norm", "polygon"])
def test_screened_equals_unscreened_on_random_states(norm):
    """Near the envelope the QPs are nearly degenerate and DAQP fails (cycling, the iteration
    limit: a saturated fallback) on some steps from one path and not from the other (the
    screening changes DAQP's path): such a parting is counted, and the commands of the next
    steps (which start from two different previous commands) are compared again once they
    agree. Every step where both solved from the same previous command must agree."""
    n_steps = STEPS
    while True:  # until MIN_BOTH comparisons: how many a seed gives is the draw's
        steps = _random_steps(SEED, n_steps)
        with single_blas_thread():
            scr, n = _replay(_twin(qp_norm=norm), steps)
            full, _ = _replay(_twin(screen_keep=0, qp_norm=norm), steps)
        worst, bad, both, fail_scr, fail_full = _part_counts(scr, full)
        if both >= MIN_BOTH or n_steps >= MAX_STEPS:
            break
        n_steps *= 2
    print(f"random near-envelope states (seed {SEED}, {n_steps} steps), {norm}: {both} steps "
          f"solved on both sides from the same previous command, max |delta difference| "
          f"{worst:.3g} rad, differing {bad[:10]}; a fallback on the screened side only "
          f"{fail_scr}, on the unscreened side only {fail_full}; screened solves "
          f"{n['screened']}, re-solves {n['resolves']}")
    assert all(math.isfinite(c.delta) for c in scr)
    assert not bad, bad[:10]
    assert both >= MIN_BOTH and n["screened"] > 0.5 * len(steps) and n["resolves"] > 0


def test_c_screened_equals_the_unscreened_python_twin(cbuild_default, slalom_steps):
    """The C library (screening exported, on) against the Python twin without it."""
    c = CController(cbuild_default.shared_lib)
    c.set_deadline(None)
    deltas = [c.step(*x).delta for x in slalom_steps]  # (the step reuses its output struct)
    with single_blas_thread():
        full, _ = _replay(_twin(screen_keep=0), slalom_steps)
    worst = max(abs(a - b.delta) for a, b in zip(deltas, full, strict=True))
    print(f"slalom: C (screened) vs Python unscreened max |delta difference| {worst:.3g} rad")
    assert worst <= TOL_RAD


def test_without_the_check_the_commands_part(slalom_steps, monkeypatch):
    """The check is what makes it exact: with it removed (the marks cleared, no re-solve) the
    relaxation's optimum is taken and the slalom's commands part from the full QP's."""

    def no_check(self, scr, x, flag, info):
        self.model.unscreen(scr)
        return x, flag, info

    monkeypatch.setattr(DaqpBackend, "_check_screened", no_check)
    with single_blas_thread():
        scr, _ = _replay(_twin(), slalom_steps)
        full, _ = _replay(_twin(screen_keep=0), slalom_steps)
    worst, bad = _compare(scr, full)
    print(f"slalom without the check: max |delta difference| {worst:.3g} rad on {len(bad)} steps")
    assert bad and worst > 1e3 * TOL_RAD


def test_the_settings_are_validated_and_exported():
    assert screen_settings({}) == (SCREEN_KEEP, SCREEN_SLACK)
    assert screen_settings({"screen_keep": 0, "screen_slack": 0}) == (0, 0.0)
    for bad in ({"screen_keep": -1}, {"screen_keep": 1.5}, {"screen_keep": True},
                {"screen_slack": -0.1}, {"screen_slack": math.inf}, {"screen_slack": "x"}):
        with pytest.raises(ValueError):
            screen_settings(bad)
    so = das._default_solver_options()
    so["daqp"]["screen_keep"] = -2
    with pytest.raises(ValueError, match="screen_keep"):
        make_controller("gcmpc", deadline=None, **C_SETTINGS, solver_options=so).prepare(
            solvers=True)
    data = export_controller(make_controller("gcmpc", deadline=None, **C_SETTINGS))
    assert (data.scalars["screen_keep"], data.scalars["screen_slack"]) == (SCREEN_KEEP,
                                                                           SCREEN_SLACK)
    so["daqp"]["screen_keep"] = 3
    data3 = export_controller(make_controller("gcmpc", deadline=None, **C_SETTINGS,
                                              solver_options=so))
    assert data3.scalars["screen_keep"] == 3
    assert data3.strings["data_sha256"] != data.strings["data_sha256"]
    assert backend_daqp.SCREEN_KEEP >= 1  # the default: on


def test_the_re_solves_share_one_iteration_and_one_time_limit(slalom_steps, monkeypatch):
    """A step's re-solves after the check get what is left of the ONE iteration limit and of
    the ONE time limit of DAQP (at least 1 iteration and TIME_LIMIT_FLOOR), and the limits
    are put back after: every DAQP call of one backend solve is recorded with the limits it
    ran under; the calls' iterations and solve times add up within the configured limits.
    The C step runs the same rule (`daqp_run`; the twin's iterations equal C's,
    tests/test_controller_fmu.py)."""
    from gcmpc_fmu.gcmpc.backend_daqp import CDaqpModel
    from gcmpc_fmu.gcmpc.time_limits import TIME_LIMIT_FLOOR

    calls: list[tuple[int, float, int, float]] = []
    checked = {"solves": 0, "with_resolves": 0}
    model_solve, backend_solve = CDaqpModel.solve, DaqpBackend.solve

    def recorded(self):
        lim, tl = int(self.get("iter_limit")), float(self.get("time_limit"))
        out = model_solve(self)
        calls.append((lim, tl, int(out[3]["iterations"]), float(out[3]["solve_time"])))
        return out

    def checked_solve(self):
        calls.clear()
        res = backend_solve(self)
        if not calls:
            return res
        lim0, tl0 = calls[0][0], calls[0][1]
        it = t = 0.0
        for k, (lim, tl, n, dt) in enumerate(calls):
            if k:  # a re-solve: the rest of the one limit
                assert lim == max(lim0 - it, 1), (k, calls)
                assert tl == pytest.approx(max(tl0 - t, TIME_LIMIT_FLOOR), rel=1e-12), (k, calls)
            it, t = it + n, t + dt
        assert it <= lim0 + len(calls) - 1, calls  # each call ends by iter < its limit
        assert self.model.get("iter_limit") == lim0  # put back
        assert self.model.get("time_limit") == tl0
        checked["solves"] += 1
        checked["with_resolves"] += len(calls) > 1
        return res

    monkeypatch.setattr(CDaqpModel, "solve", recorded)
    monkeypatch.setattr(DaqpBackend, "solve", checked_solve)
    with single_blas_thread():
        ctrl = _twin(time_limit=0.5)  # [s]: never reached here, so the steps are unchanged
        ctrl.reset()
        for vx, vy, r, dd in slalom_steps:
            ctrl.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
    print(f"slalom: {checked['solves']} solves checked, {checked['with_resolves']} with re-solves")
    assert checked["with_resolves"] > 10

