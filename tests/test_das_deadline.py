"""The DAS step under any input: a finite, in-range command with its reason, inside the budget.

NaN / inf / out-of-range measurements are rejected before the solver; extreme in-range states
and jumps between them are solved or fall back to the certified saturated feedback; a step
whose budget is spent gets the fallback with reason "deadline" (checked with a fake clock: no
timing assertion here; the timings are in ``python -m testbench.perf controller``), also when
the budget went to a design's set-up or to an injected slow solver; after ``prepare()`` no step
sets anything up (counted); a set-up the solver refuses gives "solver-failed" and is tried once,
any other set-up error propagates. ``switch_rule="hold"``: a step that holds takes its force
interval and its angle from the held design's model, and a held solve that ends in a fallback
is not used."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from gcmpc_fmu import das
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc.backends import SetupRefusedError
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


class _SetUps:
    """Counts every set-up a step could do lazily: a design's online problem
    (``GCMPC._init_online``: condensed matrices, terminal rows), a backend (DAQP's or
    Clarabel's workspace), DAQP's model set-up and factorization, a formulation's per-step
    input map, a terminal set, the schedule's nearest-point table, the driver model."""

    def __init__(self, monkeypatch) -> None:  # type: ignore[no-untyped-def]
        from gcmpc_fmu import schedule, terminal_sets
        from gcmpc_fmu.gcmpc import GCMPC
        from gcmpc_fmu.gcmpc.backend_clarabel import ClarabelBackend
        from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend
        from gcmpc_fmu.gcmpc.formulation import Formulation

        self.n: dict[str, int] = {}
        for owner, name in ((GCMPC, "_init_online"), (DaqpBackend, "__init__"),
                            (DaqpBackend, "_setup"), (ClarabelBackend, "__init__"),
                            (Formulation, "_input_map"), (schedule.GainSchedule,
                                                          "_build_nearest")):
            self._count(monkeypatch, owner, name, f"{owner.__name__}.{name}")
        self._count(monkeypatch, terminal_sets, "design_set", "design_set")
        self._count(monkeypatch, das, "reference_step", "reference_step")

    def _count(self, monkeypatch, owner, name: str, key: str) -> None:  # type: ignore[no-untyped-def]
        real = getattr(owner, name)
        self.n[key] = 0

        def counted(*a, **k):  # type: ignore[no-untyped-def]
            self.n[key] += 1
            return real(*a, **k)

        monkeypatch.setattr(owner, name, counted)


def _states(n: int, st, rng) -> list[tuple[float, float, float, float]]:  # type: ignore[no-untyped-def]
    """Random in-range states and the corners of the accepted box, jumping every step."""
    lim = (st.max_abs_vx, st.max_abs_vy, st.max_abs_r, st.max_abs_delta)
    out = []
    for k in range(n):
        if k % 4 == 0:
            x = [rng.choice([-1.0, 1.0]) * m for m in lim]
        else:
            x = [rng.uniform(-m, m) for m in lim]
        x[0] = abs(x[0])
        out.append(tuple(x))
    return out


def test_no_set_up_inside_a_step_after_prepare(ctl, monkeypatch) -> None:
    """After prepare() no step sets anything up, whatever the input (random and extreme
    in-range states, jumping every step, with the backup and its screen in use); the same
    states on a controller that was not prepared do set up, inside its steps, and it counts
    them (so the counters see a set-up where there is one)."""
    from gcmpc_fmu import terminal_sets

    print(f"seed {SEED}")
    states = _states(120, ctl.settings, np.random.default_rng(SEED))
    # lazy terminal sets (LazyTerminalSets), each computed on a grid point's first use: a
    # stand-in for the set computation (seconds per design) that finds no set
    sets: list[object] = []
    monkeypatch.setattr(terminal_sets, "design_set",
                        lambda gp, *a: sets.append(gp) or "no set (test stand-in)")
    # no deadline: the solvers' wall-clock limits would let the machine's load pick the
    # paths; what is set up where does not depend on it (prepare(solvers=True) as under one)
    kw = dict(terminal="invariant-box", terminal_lazy=True, deadline=None, **GRID)
    # each its own copy of the schedule (a pickled copy drops the nearest-point table that
    # ctl's prepare built), so that building the table is seen where it happens
    ready = make_controller("gcmpc", schedule=pickle.loads(pickle.dumps(ctl.schedule)), **kw)
    lazy = make_controller("gcmpc", schedule=pickle.loads(pickle.dumps(ctl.schedule)), **kw)
    assert sets == []  # lazy: none computed yet
    ready.prepare(solvers=True)
    n_designs = sum(gp.design is not None for row in ready.schedule.points for gp in row)
    assert all(m.prepared for m in ready._mpcs.values()) and len(ready._mpcs) == n_designs
    assert len(sets) == n_designs and ready.prepare_time > 0.0
    counts = _SetUps(monkeypatch)
    seen = set()
    for x in states:
        cmd = ready.step(meas(*x[:3]), x[3])
        seen.add(cmd.reason or cmd.status)
    print(f"prepared: {sorted(seen)}; set-ups {counts.n}")
    assert ready.setups_in_step == 0
    assert set(counts.n.values()) == {0}, counts.n
    assert {"optimal", "soft"} & seen and seen - {"optimal", "soft"}  # solved and others
    for x in states:
        lazy.step(meas(*x[:3]), x[3])
    print(f"not prepared: set-ups {counts.n}, setups_in_step {lazy.setups_in_step}")
    designs = counts.n["GCMPC._init_online"]
    assert 0 < designs <= n_designs and counts.n["ClarabelBackend.__init__"] > 0  # (backup)
    assert lazy.setups_in_step == designs + counts.n["reference_step"]
    assert counts.n["DaqpBackend._setup"] >= designs
    assert counts.n["design_set"] == designs  # the lazy terminal sets
    assert counts.n["GainSchedule._build_nearest"] == 1  # lazy's table, on its first step
    # a reset keeps what is set up: still nothing set up in the steps
    ready.reset()
    before = dict(counts.n)
    for x in states[:20]:
        ready.step(meas(*x[:3]), x[3])
    assert counts.n == before and ready.setups_in_step == 0


def test_a_set_up_that_spends_the_budget_gives_the_fallback(ctl, monkeypatch) -> None:
    """A controller that was not prepared sets a design up inside the step, before the
    step's clock check: a set-up that takes the whole budget (6 ms on a fake clock) starts
    no solve and gives the certified saturated feedback, reason "deadline", counted; the
    design is then set up and the next step is solved in time."""
    from gcmpc_fmu.gcmpc import GCMPC

    ft = _FakeTime()
    c = make_controller("gcmpc", schedule=ctl.schedule, **GRID)
    c._clock = ft
    real_prepare = GCMPC.prepare

    def slow_prepare(self, *a, **k):  # type: ignore[no-untyped-def]
        ft.now += 6e-3
        return real_prepare(self, *a, **k)

    solves: list[int] = []
    real_solve = GCMPC.solve
    monkeypatch.setattr(GCMPC, "prepare", slow_prepare)
    monkeypatch.setattr(GCMPC, "solve",
                        lambda self, *a, **k: solves.append(1) or real_solve(self, *a, **k))
    m = meas(20.0, 0.1, 0.05)
    cmd = c.step(m, 0.02)
    check(cmd, None, 0.0)
    assert cmd.status == "fallback" and cmd.reason == "deadline"
    assert math.isfinite(cmd.cost_bound) and cmd.solve_time >= c.settings.deadline
    # the design and the driver model at 20 m/s (not tabulated either)
    assert solves == [] and c.setups_in_step == 2 and c.reasons == {"deadline": 1}
    cmd = c.step(m, 0.02)  # set up now: solved, nothing set up again
    # (the solver's own wall-clock limit may end this solve on a loaded machine: not the rule's)
    assert cmd.reason != "deadline" and solves == [1] and c.setups_in_step == 2


def test_a_set_up_the_solver_refuses_gives_the_fallback_once(ctl, monkeypatch) -> None:
    """A design whose DAQP set-up the solver refuses (as the C DAQP build's model does,
    ``CDaqpModel.setup``: SetupRefusedError) inside a step of a controller that was not prepared:
    the step returns the certified fallback with reason "solver-failed", every time, never
    raises, and the refusal is recorded once: the set-up is tried once and counted once in
    ``setups_in_step``, not again in later steps nor after a reset. (No backup, as in C, and
    no deadline: the reason is then the refused set-up's whatever the load.)"""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    c = make_controller("gcmpc", schedule=ctl.schedule, backup=None, deadline=None, **GRID)
    tries: list[int] = []
    msg = "DAQP (C build) refused the problem: flag -1"

    def refuse(self) -> None:  # type: ignore[no-untyped-def]
        tries.append(1)
        raise SetupRefusedError(msg)

    monkeypatch.setattr(DaqpBackend, "_setup", refuse)
    m = meas(20.0, 0.1, 0.05)
    gp = c.schedule.select(20.0, math.atan((0.1 - c._p.b * 0.05) / 20.0))
    prev: float | None = None
    first = None
    for k in range(4):
        if k == 2:  # the design once and the driver model at 20 m/s (not tabulated either)
            assert c.setups_in_step == 2 and c.reasons == {"solver-failed": 2}
            c.reset()  # keeps the record, as it keeps what is set up
            prev = None
        cmd = c.step(m, 0.02)
        check(cmd, prev, c.rate_step(20.0))
        assert cmd.status == "fallback" and cmd.reason == "solver-failed"
        assert math.isfinite(cmd.cost_bound)
        prev = cmd.delta
        if k == 0:
            first = (cmd.Fyf_des, c._last_model[1].copy())
    assert tries == [1], tries  # set up once, refused once
    assert c.setups_in_step == 0 and c.reasons == {"solver-failed": 2}  # (since the reset)
    assert c.setup_refused == {(gp.vx, gp.alpha_hat_r): f"SetupRefusedError: {msg}"}
    # the first step's answer is the design's saturated feedback, the library's for its x0
    assert first is not None
    fb = c._mpcs[id(gp)].fallback(first[1], o=gp.constraints.o_at(20.0, c._dv))
    assert first[0] == pytest.approx(float(fb.u[0]) * c.spec.force_scale, rel=1e-12)


def test_a_broken_backend_set_up_is_not_taken_for_a_refusal(ctl, monkeypatch) -> None:
    """A set-up that fails with a programming error (a TypeError of a broken backend) is not
    a solver's refusal: it propagates from the step (it would otherwise show only as a
    permanent "solver-failed" fallback), and nothing is recorded as refused."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    c = make_controller("gcmpc", schedule=ctl.schedule, backup=None, deadline=None, **GRID)

    def broken(self) -> None:  # type: ignore[no-untyped-def]
        raise TypeError("unsupported operand type(s) (a bug)")

    monkeypatch.setattr(DaqpBackend, "_setup", broken)
    with pytest.raises(TypeError, match="a bug"):
        c.step(meas(20.0, 0.1, 0.05), 0.02)
    assert c.setup_refused == {}


def test_a_refusal_of_the_daqp_wheel_in_prepare_is_recorded_not_raised(ctl, monkeypatch
                                                                      ) -> None:
    """The daqp wheel refuses a set-up by returning a negative flag (``Model.setup`` ->
    (-1, 0.0)), not by raising: the backend turns it into the refusal (SetupRefusedError), and
    ``prepare()`` records every refused design in ``setup_refused`` and carries on, as the C
    controller's prepare does; a step on a refused design gives the fallback with reason
    "solver-failed" and sets nothing up."""
    import daqp

    real = daqp.Model

    class Refusing(real):  # type: ignore[misc, valid-type]
        def setup(self, *a, **k):  # type: ignore[no-untyped-def]
            return (-1, 0.0)

    monkeypatch.setattr(daqp, "Model", Refusing)
    c = make_controller("gcmpc", schedule=ctl.schedule, backup=None, deadline=None, **GRID)
    c.prepare(solvers=True)
    n = sum(gp.design is not None for row in c.schedule.points for gp in row)
    assert len(c.setup_refused) == n > 0
    assert all(v == "SetupRefusedError: DAQP refused the problem: flag -1"
               for v in c.setup_refused.values())
    cmd = c.step(meas(20.0, 0.1, 0.05), 0.02)
    assert cmd.status == "fallback" and cmd.reason == "solver-failed"
    assert math.isfinite(cmd.delta) and c.setups_in_step == 0


def test_a_refused_backup_does_not_disable_a_working_primary(ctl, monkeypatch) -> None:
    """Clarabel primary, DAQP backup that the solver refuses: ``prepare()`` sets the primary up
    first and alone, so the design is not recorded as refused and its steps are solved by the
    primary, as in a lockstep run (which sets up the primary only)."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    def refuse(self) -> None:  # type: ignore[no-untyped-def]
        raise SetupRefusedError("DAQP refused the problem: flag -1")

    monkeypatch.setattr(DaqpBackend, "_setup", refuse)
    c = make_controller("gcmpc", schedule=ctl.schedule, backend="clarabel", backup="daqp",
                        deadline=None, **GRID)
    c.prepare(solvers=True)
    assert c.setup_refused == {}
    cmd = c.step(meas(20.0, 0.1, 0.05), 0.02)
    assert cmd.status in ("optimal", "soft") and cmd.reason == "", (cmd.status, cmd.reason)
    assert c.setups_in_step == 0


def test_the_refusal_predicate_on_the_solvers_real_errors() -> None:
    """``das.is_setup_refusal`` on what the solvers really raise: the C DAQP build's model
    (``CDaqpModel``, the Python backend's C DAQP) refusing a row with blower > bupper is a
    refusal; Clarabel's constructor error on inconsistent data (a plain Exception, structural:
    a programming error in this code) is not, nor are the usual programming errors."""
    import clarabel
    import scipy.sparse as sp

    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix(np.ones((3, 2)))
    st = clarabel.DefaultSettings()
    st.verbose = False
    with pytest.raises(Exception) as got:  # 3 rows, a cone of 2
        clarabel.DefaultSolver(P, np.zeros(2), A, np.zeros(3), [clarabel.NonnegativeConeT(2)],
                               st)
    print(f"clarabel: {got.type.__name__}: {got.value}")
    assert not das.is_setup_refusal(got.value)
    for bug in (TypeError("x"), ValueError("x"), AttributeError("x"), KeyError("x"),
                NotImplementedError("x"), RecursionError("x"), RuntimeError("x")):
        assert not das.is_setup_refusal(bug), bug
    try:
        from fmu_build.build import FmuBuildError
        from fmu_build.controller.daqp_c import daqp_model_library

        lib = daqp_model_library()
    except (FmuBuildError, OSError) as exc:  # no C compiler here: that half not checked
        pytest.skip(f"no C DAQP build: {exc}")
    from gcmpc_fmu.gcmpc.backend_daqp import CDaqpModel

    with pytest.raises(RuntimeError) as got:  # 1 <= x_0 + x_1 <= 0: refused
        CDaqpModel(str(lib)).setup(np.eye(2), np.zeros(2), np.ones((1, 2)),
                                   np.array([1e30, 1e30, 0.0]), np.array([-1e30, -1e30, 1.0]),
                                   np.zeros(3, dtype=np.int32))
    print(f"C DAQP: {got.type.__name__}: {got.value}")
    assert das.is_setup_refusal(got.value)


def test_a_late_solve_gives_the_certified_fallback(ctl, monkeypatch) -> None:
    """An injected slow solver: DAQP's real solve, then 6 ms on the fake clock. Its (good)
    answer is past the 5 ms deadline, so the step uses the saturated feedback -K_0 x0 of the
    same design (reason "deadline", counted), the same command as the library's fallback."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    ft = _FakeTime()
    c = make_controller("gcmpc", schedule=ctl.schedule, rate_fraction=None, **GRID)
    c._clock = ft
    c.prepare()
    real = DaqpBackend.solve

    def slow(self):  # type: ignore[no-untyped-def]
        res = real(self)
        ft.now += 6e-3
        return res

    monkeypatch.setattr(DaqpBackend, "solve", slow)
    m = meas(20.0, 0.1, 0.05)
    cmd = c.step(m, 0.02)
    assert cmd.status == "fallback" and cmd.reason == "deadline" and c.reasons == {"deadline": 1}
    mpc = c._last_mpc
    assert mpc is not None
    vx = 20.0
    fb = mpc.fallback(c._last_model[1], o=c.schedule.select(vx, math.atan(
        (0.1 - c._p.b * 0.05) / vx)).constraints.o_at(vx, c._dv))
    assert cmd.Fyf_des == pytest.approx(float(fb.u[0]) * c.spec.force_scale, rel=1e-12)
    assert cmd.cost_bound == pytest.approx(fb.cost_bound * c._cost_scale, rel=1e-12)


# ---- switch_rule="hold" ---------------------------------------------------------------------
# two designs at 20 m/s, 0 and 3 deg (the 0 deg design's hard problem is feasible at the second
# step's state, whose alpha_r = 2 deg lies in the 3 deg cell); the 3 deg design's solve is made
# to report "infeasible" (the real solve, its status and reason replaced), as in
# tests/test_terminal_control_invariant.py
HOLD_SPEC = dict(vx_grid=(20.0,), alpha_grid_deg=(0.0, 3.0))


@pytest.fixture(scope="module")
def hold_schedule():
    from gcmpc_fmu.schedule import DesignSpec, load_schedule

    return load_schedule(DesignSpec(**HOLD_SPEC))


class _Pinned:
    """A schedule stand-in that hands out one grid point for every (vx, alpha_r): a
    controller pinned to that design (``GCMPCController.step`` reads ``select`` only without
    blend bands)."""

    def __init__(self, gp) -> None:  # type: ignore[no-untyped-def]
        self.gp = gp

    def select(self, vx: float, alpha_r: float):  # type: ignore[no-untyped-def]
        return self.gp


def _hard(schedule, **kw):  # type: ignore[no-untyped-def]
    return das.GCMPCController(schedule.spec, schedule=schedule, soft=False, deadline=None,
                               **kw)


def _report_infeasible(ctrl, gp) -> None:  # type: ignore[no-untyped-def]
    mpc = ctrl._mpc(gp)
    orig = mpc.solve

    def infeasible(*a, **k):  # type: ignore[no-untyped-def]
        sol = orig(*a, **k)
        sol.status, sol.reason = "infeasible", "infeasible"
        return sol

    mpc.solve = infeasible


def _hold_states(schedule):  # type: ignore[no-untyped-def]
    """The steps' (measurement, driver request): three at alpha_r = 1.4 deg (the 0 deg cell),
    then one at 1.6 deg (the 3 deg cell), yaw rate 0.1 rad/s, the driver at 0.01 rad: small
    moves, so the solutions are inside the rate bound (the angle is not the bound's end)."""
    b = schedule.spec.params.b
    r = 0.1  # rad/s

    def at(alpha_deg: float) -> VehicleMeasurement:  # alpha_r = atan((vy - b r)/vx)
        return meas(20.0, 20.0 * math.tan(math.radians(alpha_deg)) + b * r, r)

    return [(at(1.4), 0.01)] * 3 + [(at(1.6), 0.01)]


def test_a_hold_step_commands_what_the_held_design_alone_commands(hold_schedule) -> None:
    """A step that holds (default front_angle "mid-step") takes everything from the held design:
    the force interval of its solve and the mid-step slip of its angle. Its command equals the
    one of a controller pinned to the held design through the same steps (the scheduled
    design's model gives another mid-step slip here: mixing the two moved the angle by
    2.7e-6 rad and the force by 0.06 N)."""
    straight, slipping = hold_schedule.points[0]
    hold = _hard(hold_schedule, switch_rule="hold")
    _report_infeasible(hold, slipping)
    pinned = _hard(hold_schedule)
    pinned.schedule = _Pinned(straight)
    *before, (m1, d1) = _hold_states(hold_schedule)
    for m0, d0 in before:
        for c in (hold, pinned):
            assert c.step(m0, d0).status == "optimal"
    got, want = hold.step(m1, d1), pinned.step(m1, d1)
    print(f"hold: delta {got.delta!r} Fyf {got.Fyf_des!r} {got.status}; "
          f"pinned: delta {want.delta!r} Fyf {want.Fyf_des!r} {want.status}")
    assert hold.holds == 1 and got.status == want.status == "optimal"
    assert hold.one_step_model()["F"] is straight.design.system.F
    assert got.Fyf_des == pytest.approx(want.Fyf_des, rel=1e-12, abs=1e-9)  # N
    assert got.delta == pytest.approx(want.delta, rel=0.0, abs=1e-12)  # rad
    assert got.cost_bound == pytest.approx(want.cost_bound, rel=1e-12)
    assert hold.rate_stats == pinned.rate_stats
    x0 = hold._last_model[1]
    c_held, c_sched = hold._mid_coefficients(straight, x0), hold._mid_coefficients(slipping, x0)
    print(f"mid-step (c0, c1): held {c_held}, scheduled {c_sched}")
    assert abs(c_held[0] - c_sched[0]) > 1e-6 or abs(c_held[1] - c_sched[1]) > 1e-6


@pytest.mark.parametrize("reason", ["solver-failed", "time-limit", "iteration-limit"])
def test_a_held_solve_that_ends_in_a_fallback_is_not_used(hold_schedule, reason) -> None:
    """The held design's solve ending in a fallback (its solve forced to return the library's
    fallback with ``reason``) is no solution: the step is not a hold (``holds`` stays 0) and
    the scheduled design's infeasible result stands, the same command as the "nearest" rule's
    at the same step."""
    straight, slipping = hold_schedule.points[0]
    hold, nearest = _hard(hold_schedule, switch_rule="hold"), _hard(hold_schedule)
    for c in (hold, nearest):
        _report_infeasible(c, slipping)
    *before, (m1, d1) = _hold_states(hold_schedule)
    for m0, d0 in before:
        for c in (hold, nearest):
            assert c.step(m0, d0).status == "optimal"
    held = hold._mpc(straight)
    calls: list[str] = []

    def failing(x0, o=None, u_prev=None, du_max=None, **k):  # type: ignore[no-untyped-def]
        calls.append(reason)
        return held.fallback(x0, o=o, u_prev=u_prev, du_max=du_max, reason=reason)

    held.solve = failing
    got, want = hold.step(m1, d1), nearest.step(m1, d1)
    print(f"hold: {got.status}/{got.reason} delta {got.delta!r}; nearest: {want.status}/"
          f"{want.reason} delta {want.delta!r}")
    assert calls == [reason]  # the held solve was tried
    assert hold.holds == 0
    assert got.status == want.status == "infeasible" and got.reason == want.reason
    assert got.delta == pytest.approx(want.delta, rel=0.0, abs=1e-12)
    assert got.Fyf_des == pytest.approx(want.Fyf_des, rel=1e-12, abs=1e-9)
    assert hold.one_step_model()["F"] is slipping.design.system.F
    assert hold.reasons == nearest.reasons == {"infeasible": 1}
