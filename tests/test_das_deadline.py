"""The DAS step under any input: a finite, in-range command with its reason, inside the budget.

NaN / inf / out-of-range measurements are rejected before the solver; extreme in-range states
and jumps between them are solved or fall back to the certified saturated feedback; a step
whose budget is spent gets the fallback with reason "deadline" (checked with a fake clock: no
timing assertion here; the timings are in ``python -m testbench.perf controller``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu import das
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.steering_limits import ANGLE_MAX

GRID = dict(vx_grid=(10.0, 25.0), alpha_grid_deg=(-2.0, 0.0, 2.0))
SEED = 20261215


@pytest.fixture(scope="module")
def ctl(tmp_path_factory):
    c = make_controller("gcmpc", cache_dir=tmp_path_factory.mktemp("cache"), **GRID)
    c.prepare()
    return c


def meas(vx: float, vy: float = 0.0, r: float = 0.0) -> VehicleMeasurement:
    return VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r)


def check(cmd, prev: float | None, h: float) -> None:
    assert math.isfinite(cmd.delta) and abs(cmd.delta) <= ANGLE_MAX + 1e-12
    assert cmd.status in das.STATUSES
    assert cmd.reason in ("", *das.REASONS)
    if cmd.status in ("optimal", "soft", "passthrough-low-speed"):
        assert cmd.reason == ""
    else:
        assert cmd.reason != ""  # every non-solution says why
    if prev is not None and cmd.status != "passthrough-low-speed":
        assert abs(cmd.delta - prev) <= h + 1e-9  # the rate guard holds whatever happened


BAD = [math.nan, math.inf, -math.inf, 1e6]


@pytest.mark.parametrize("field", ["vx", "vy", "r", "delta"])
def test_bad_measurements_are_rejected_before_the_solver(ctl, field, monkeypatch) -> None:
    def no_solve(*a, **k):
        raise AssertionError("the solver must not see a rejected measurement")

    ctl.reset()
    good = ctl.step(meas(20.0, 0.1, 0.05), 0.02)
    assert good.status == "optimal" and good.reason == ""
    for mpc in ctl._mpcs.values():
        monkeypatch.setattr(mpc, "solve", no_solve)
    prev = good.delta
    for bad in BAD:
        vals = dict(vx=20.0, vy=0.1, r=0.05, delta=0.02)
        vals[field] = bad
        cmd = ctl.step(meas(vals["vx"], vals["vy"], vals["r"]), vals["delta"])
        assert cmd.status == "fallback" and cmd.reason == "invalid-measurement", (field, bad)
        check(cmd, prev, ctl.rate_step(20.0 if field != "vx" else math.inf))
        if field != "delta":  # a usable driver request is followed through the rate guard
            assert abs(cmd.delta - 0.02) <= abs(prev - 0.02) + 1e-12
        prev = cmd.delta
    assert ctl.reasons["invalid-measurement"] == len(BAD)
    cmd = ctl.step(None, 0.0)  # not even a measurement: rejected, no exception
    assert cmd.reason == "invalid-measurement" and math.isfinite(cmd.delta)


def test_extreme_in_range_states_and_jumps_give_safe_commands(ctl) -> None:
    """Random states over the whole accepted range, jumping every step (seeded)."""
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    st = ctl.settings
    ctl.reset()
    prev, reasons = None, set()
    for k in range(300):
        if k % 3 == 0:  # extremes: the corners of the accepted box
            x = [rng.choice([-1.0, 1.0]) * m for m in (st.max_abs_vx, st.max_abs_vy,
                                                        st.max_abs_r, st.max_abs_delta)]
        else:
            x = [rng.uniform(-m, m) for m in (st.max_abs_vx, st.max_abs_vy, st.max_abs_r,
                                              st.max_abs_delta)]
        x[0] = abs(x[0]) if k % 2 else x[0]  # mostly forward, sometimes reverse (pass-through)
        cmd = ctl.step(meas(x[0], x[1], x[2]), x[3])
        h = ctl.rate_step(x[0])
        check(cmd, prev, h)
        reasons.add(cmd.reason)
        prev = cmd.delta
    assert reasons <= {"", *das.REASONS}


def test_spent_budget_gives_the_certified_fallback(ctl) -> None:
    """A clock that jumps 1 ms per reading with a 1.5 ms deadline: the first solve starts in
    time but its answer comes late, so the step uses the saturated feedback (reason
    "deadline"); the command is finite, in range and continuous with the previous one."""
    fake = make_controller("gcmpc", schedule=ctl.schedule, deadline=0.0015, **GRID)
    now = [0.0]

    def clock() -> float:
        now[0] += 1e-3
        return now[0]

    fake._clock = clock
    fake.prepare()
    prev = None
    for k in range(20):
        cmd = fake.step(meas(20.0, 0.2 * math.sin(k), 0.1 * math.cos(k)), 0.05 * math.sin(k))
        assert cmd.status == "fallback" and cmd.reason == "deadline", cmd
        check(cmd, prev, fake.rate_step(20.0))
        assert cmd.solve_time > 0.0015  # the budget was indeed spent
        prev = cmd.delta
    assert fake.reasons == {"deadline": 20}
    # a budget spent before the solve: no solver is called at all
    early = make_controller("gcmpc", schedule=ctl.schedule, deadline=0.0005, **GRID)
    early._clock = clock
    early.prepare()
    for mpc in early._mpcs.values():
        mpc.solve = None  # calling it would raise
    cmd = early.step(meas(20.0, 0.1, 0.05), 0.02)
    assert cmd.status == "fallback" and cmd.reason == "deadline"
    check(cmd, None, 0.0)
    # the same steps with time to spare are solved
    ctl.reset()
    assert ctl.step(meas(20.0, 0.0, 0.1), 0.0).reason == ""


def test_iteration_limits_give_the_fallback_with_the_reason(ctl) -> None:
    tight = make_controller("gcmpc", schedule=ctl.schedule, backup=None,
                            solver_options={"daqp": {"iter_limit": 1}}, **GRID)
    tight.prepare()
    prev = None
    seen = set()
    for k in range(40):
        cmd = tight.step(meas(18.0, 0.5 * math.sin(0.3 * k), 0.3 * math.sin(0.3 * k + 1)),
                         0.1 * math.sin(0.3 * k))
        check(cmd, prev, tight.rate_step(18.0))
        seen.add(cmd.reason)
        prev = cmd.delta
    assert "iteration-limit" in seen


def test_solver_time_limits_share_the_budget() -> None:
    # on either clock (the wall time limit bounds the CPU time too)
    for clock in ("wall", "cpu"):
        st = das.DasSettings(deadline_clock=clock)
        lib = st.library_settings(0.1)
        assert lib.solver_options["daqp"]["time_limit"] == pytest.approx(0.4 * 0.005)
        assert lib.solver_options["clarabel"]["time_limit"] == pytest.approx(0.4 * 0.005)
        assert lib.solver_options["daqp"]["iter_limit"] > 0  # the iteration limits stay
        # the backup starts only with its share and half the reserve left: it ends in time
        assert st.backup_room == pytest.approx(0.5 * 0.005)
        assert st.primary_share * 0.005 + st.backup_room < 0.005
    off = das.DasSettings(deadline=None).library_settings(0.1)  # reproducible runs
    assert "time_limit" not in off.solver_options["daqp"]
    assert "time_limit" not in off.solver_options["clarabel"]
    with pytest.raises(ValueError, match="share"):
        das.DasSettings(primary_share=0.7, backup_share=0.4)
    with pytest.raises(ValueError, match="deadline_clock"):
        das.DasSettings(deadline_clock="tsc")


class _FakeTime:
    """A clock that moves only when a fake solver says so (no timing in the test)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _failing(ft: _FakeTime, took, seen: list, limit_of, flag: int = 0):  # type: ignore[no-untyped-def]
    """A backend ``solve`` that records its time limit, advances the clock by ``took(limit)``
    and fails on its time limit (DAQP's exit flag ``flag`` for the cold-restart rule)."""
    from gcmpc_fmu.gcmpc.formulation import PathResult

    def solve(self):  # type: ignore[no-untyped-def]
        lim = limit_of(self)
        seen.append(lim)
        ft.now += took(lim)
        if hasattr(self, "_flag"):
            self._flag, self._warm = flag, flag != 0
        res = PathResult(status="failed", raw_status="fake", iterations=1)
        res.limit = "time limit"
        return res
    return solve


def _daqp_limit(b) -> float:  # type: ignore[no-untyped-def]
    """The time limit DAQP's model holds (not the backend's mirror of it)."""
    assert b.model is not None
    return float(b.model.settings["time_limit"])


@pytest.mark.parametrize("setup_ms", [0.7, 1.5])
def test_a_late_backup_is_cut_to_the_solvers_end(ctl, monkeypatch, setup_ms) -> None:
    """The case behind the random states' 5.61 ms step: the primary DAQP solve ends on its
    time limit at 2.4 ms of the 5 ms budget, just inside the backup's start rule (2.5 ms
    left), and the Clarabel backup then ran its whole 2 ms limit plus its set-up of the
    solve, which no limit bounds (0.7 ms CPU measured on the loaded machine). Now its limit
    is cut to the time left until (primary + backup share) x deadline = 4 ms, so the step
    ends inside the deadline with the reserve covering the set-up; with a set-up longer than
    the reserve (1.5 ms) the answer is late and the failed solve's saturated feedback is
    reused (no second fallback computed), reason "deadline". Both limits are restored."""
    from gcmpc_fmu.gcmpc import GCMPC
    from gcmpc_fmu.gcmpc.backend_clarabel import ClarabelBackend
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    ft = _FakeTime()
    c = make_controller("gcmpc", schedule=ctl.schedule, **GRID)
    c._clock = ft
    c.prepare()
    st = c.settings
    assert st.deadline == 0.005 and st.backup == "clarabel"
    seen_q: list[float] = []
    seen_b: list[float] = []
    monkeypatch.setattr(DaqpBackend, "solve", _failing(ft, lambda lim: 2.4e-3, seen_q,
                                                       _daqp_limit))
    monkeypatch.setattr(ClarabelBackend, "solve",
                        _failing(ft, lambda lim: lim + setup_ms * 1e-3, seen_b,
                                 lambda b: b.settings.time_limit))
    calls = []
    real_fallback = GCMPC.fallback
    monkeypatch.setattr(GCMPC, "fallback",
                        lambda self, *a, **k: calls.append(k) or real_fallback(self, *a, **k))
    cmd = c.step(meas(20.0, 0.1, 0.05), 0.02)
    check(cmd, None, 0.0)
    assert seen_q == [pytest.approx(st.primary_share * st.deadline)]  # the primary: its share
    left = st.solvers_room - 2.4e-3  # the backup: cut to the solvers' end
    assert seen_b == [pytest.approx(left)] and left < st.backup_share * st.deadline
    assert cmd.status == "fallback" and math.isfinite(cmd.cost_bound)
    if ft.now <= st.deadline:  # the set-up inside the reserve: in time
        assert setup_ms == 0.7 and cmd.reason == "time-limit"
        assert cmd.solve_time == pytest.approx(2.4e-3 + left + 0.7e-3)
        assert cmd.solve_time <= st.deadline
    else:  # late: the failed backup's saturated feedback, not a second one
        assert setup_ms == 1.5 and cmd.reason == "deadline"
    assert calls == []  # never computed again
    for mpc in c._mpcs.values():  # the configured limits back for the next steps
        assert mpc.backend_of("clarabel").settings.time_limit == pytest.approx(
            st.backup_share * st.deadline)
        assert _daqp_limit(mpc.backend_of("daqp")) == pytest.approx(
            st.primary_share * st.deadline)


def test_a_late_cold_restart_is_cut_to_the_solvers_end(ctl, monkeypatch) -> None:
    """The same rule for DAQP's cold restart (a warm solve that hit its iteration limit at
    2.4 ms): its limit is cut to the 1.6 ms left until the solvers' end (it would have had the
    primary's 2 ms) and restored after; no backup starts after it (past its start rule)."""
    from gcmpc_fmu.gcmpc.backend_clarabel import ClarabelBackend
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    ft = _FakeTime()
    c = make_controller("gcmpc", schedule=ctl.schedule, **GRID)
    c._clock = ft
    c.prepare()
    st = c.settings
    seen_q: list[float] = []
    first = _failing(ft, lambda lim: 2.4e-3, seen_q, _daqp_limit, flag=-4)
    again = _failing(ft, lambda lim: lim, seen_q, _daqp_limit)
    monkeypatch.setattr(DaqpBackend, "solve",
                        lambda self: (first if not seen_q else again)(self))
    monkeypatch.setattr(ClarabelBackend, "solve", None)  # calling it would raise
    cmd = c.step(meas(20.0, 0.1, 0.05), 0.02)
    check(cmd, None, 0.0)
    assert seen_q == [pytest.approx(st.primary_share * st.deadline),
                      pytest.approx(st.solvers_room - 2.4e-3)]
    assert c.cold_restarts == 1 and cmd.status == "fallback" and cmd.reason == "time-limit"
    assert cmd.solve_time == pytest.approx(st.solvers_room)
    assert cmd.solve_time < st.deadline
    for mpc in c._mpcs.values():
        assert _daqp_limit(mpc.backend_of("daqp")) == pytest.approx(
            st.primary_share * st.deadline)


def test_a_cut_limit_is_restored_when_the_solve_raises(ctl, monkeypatch) -> None:
    """The cold restart's cut limit is restored in DAQP's model even when the restarted solve
    raises between the cut and the restore (``GCMPC._solve_cut``'s finally)."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    ft = _FakeTime()
    c = make_controller("gcmpc", schedule=ctl.schedule, backup=None, **GRID)
    c._clock = ft
    c.prepare()
    st = c.settings
    seen_q: list[float] = []
    first = _failing(ft, lambda lim: 2.4e-3, seen_q, _daqp_limit, flag=-4)

    def again(self):  # type: ignore[no-untyped-def]
        seen_q.append(_daqp_limit(self))
        raise RuntimeError("solver broke after the cut")

    monkeypatch.setattr(DaqpBackend, "solve",
                        lambda self: (first if not seen_q else again)(self))
    try:
        c.step(meas(20.0, 0.1, 0.05), 0.02)
    except RuntimeError as e:
        print(f"the step raised: {e}")
    assert seen_q == [pytest.approx(st.primary_share * st.deadline),
                      pytest.approx(st.solvers_room - 2.4e-3)]  # the cut reached the model
    for mpc in c._mpcs.values():
        assert _daqp_limit(mpc.backend_of("daqp")) == pytest.approx(
            st.primary_share * st.deadline)
