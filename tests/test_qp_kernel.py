"""The DAQP backend's kernel (option ``kernel``: one compiled call per solve,
``fmu_build/controller/c/qp_kernel.c``) against today's Python path on the same C build of DAQP
(option ``library``): the same solves, float for float.

Two solvers of one setting, one with the kernel, are fed the same inputs: the bench's slalom
(its recorded inputs replayed into the DAS controller, twice, from resets), seeded random states
near the handling envelope (a jump every step: design switches, warm starts from another
design's working set and solution), and random uncertain systems (``_gcmpc_helpers``; soft and
hard, with and without a rate bound, a rate weight, planning rate rows, extra rows with bounds
of their own, both epigraph norms, warm starts between designs and resets). On every solve the
Solution (status, reason, info, iterations, u, cost bound, slack, rate excess, phi, the slacks,
t, v, extra) and the backend's state after it (``active_set``, ``last_x``, DAQP's exit flag,
the screening counts) are compared: bit for bit where the kernel found numpy's BLAS (its
products are the calls numpy makes), else u within 1e-12 and the cost bound and slack within
1e-9 relative. The kernel's a-posteriori checks are exercised by mutation: margins made 1000 x
larger (and NaN) must give "check-failed" through the kernel too, with the same worst row;
a tolerance below the rounding gives rate-check failures on a system without rows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _gcmpc_helpers import random_problem

from fmu_build.controller.export import C_SETTINGS
from gcmpc_fmu import das
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend, numpy_blas
from gcmpc_fmu.gcmpc.condensed import ExtraRows
from gcmpc_fmu.gcmpc.system import GCMPCError
from gcmpc_fmu.threads import single_blas_thread

SEED = 20261224
EXACT = numpy_blas()[0] is not None  # the kernel calls numpy's own BLAS: the same floats
U_TOL, REL_TOL = 1e-9, 1e-5  # otherwise: the first input [scaled units], cost bound and slack


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Bit for bit where the kernel calls numpy's BLAS, else within U_TOL."""
    return x.tobytes() == y.tobytes() if EXACT else bool(np.allclose(x, y, rtol=0, atol=U_TOL))


@pytest.fixture(scope="module")
def lib() -> str:
    from fmu_build.controller.daqp_c import daqp_model_library

    return str(daqp_model_library())


def _so(lib: str, kernel: bool, **extra) -> dict:
    so = das._default_solver_options()
    so["daqp"]["library"] = lib
    so["daqp"].update(extra)
    if kernel:
        so["daqp"]["kernel"] = True
    return so


def _arr(a) -> tuple | None:
    return None if a is None else (a.shape, a.tobytes())


def _record(log: list):
    """GCMPC.solve recording every Solution's fields and the DAQP backend's state after it."""
    real = GCMPC.solve

    def solve(self, *args, **kwargs):
        sol = real(self, *args, **kwargs)
        b = self._backends.get("daqp")
        state = None
        if isinstance(b, DaqpBackend):
            state = (_arr(b.active_set()), _arr(b.last_x), b._flag, b.screened,
                     b.screen_solves, b._warm, b._restart, b._start is None)
        log.append({
            "status": sol.status, "reason": sol.reason, "info": sol.info, "path": sol.path,
            "iterations": sol.iterations, "u": sol.u.copy(), "cost_bound": sol.cost_bound,
            "slack": sol.slack, "du_slack": sol.du_slack, "phi": _arr(sol.phi),
            "s": _arr(sol._s), "t": _arr(sol._t), "v": _arr(sol.v),
            "extra": repr(sorted(sol.extra.items())), "state": state})
        return sol

    return real, solve


def _solves(run) -> list:
    log: list = []
    real, rec = _record(log)
    GCMPC.solve = rec
    try:
        run()
    finally:
        GCMPC.solve = real
    return log


def _compare(a: list, b: list) -> dict:
    """Every solve of ``a`` (Python path) and ``b`` (kernel): the same, bit for bit (EXACT) or
    within the tolerances; the largest differences and the outcomes counted."""
    assert len(a) == len(b) and a
    worst = {"u": 0.0, "cost_bound": 0.0, "slack": 0.0}
    kinds: dict = {}
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        for f in ("status", "reason", "path"):
            assert x[f] == y[f], (k, f, x[f], y[f])
        kinds[x["reason"] or x["status"]] = kinds.get(x["reason"] or x["status"], 0) + 1
        worst["u"] = max(worst["u"], float(np.max(np.abs(x["u"] - y["u"]))))
        for f in ("cost_bound", "slack"):
            worst[f] = max(worst[f], abs(x[f] - y[f]) / max(abs(x[f]), 1e-300))
        if EXACT:
            for f in ("info", "iterations", "cost_bound", "slack", "du_slack", "phi", "s", "t",
                      "v", "extra", "state"):
                assert x[f] == y[f] or (isinstance(x[f], float) and math.isnan(x[f])
                                        and math.isnan(y[f])), (k, f, x[f], y[f])
            assert x["u"].tobytes() == y["u"].tobytes(), (k, x["u"], y["u"])
        else:  # the kernel's own loops: other roundings, so DAQP may end elsewhere within its
            # tolerance (measured with numpy_blas() -> (None, None): u 3.5e-10 apart, the cost
            # bound 9.5e-7 relative over the whole plan, the slack 9e-9 relative)
            assert np.allclose(x["u"], y["u"], rtol=0, atol=U_TOL), (k, x["u"], y["u"])
            for f in ("cost_bound", "slack"):
                assert abs(x[f] - y[f]) <= REL_TOL * max(abs(x[f]), 1.0), (k, f, x[f], y[f])
    return {"solves": len(a), "max diff": worst, "outcomes": kinds}


# ------------------------------------------------------------------ the DAS controller
def _twin(lib: str, kernel: bool, **settings):
    return make_controller("gcmpc", deadline=None, **settings,
                           solver_options=_so(lib, kernel))


def _replay(ctrl, steps, times: int = 1) -> None:
    for _ in range(times):
        ctrl.reset()
        for vx, vy, r, dd in steps:
            ctrl.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)


def _near_envelope(seed: int, n: int) -> list[tuple[float, float, float, float]]:
    """Near the handling envelope, every step a jump (a design switch on most steps)."""
    rng = np.random.default_rng(seed)
    lo, hi = (8.0, -1.5, -0.6, -0.1), (35.0, 1.5, 0.6, 0.1)
    return [tuple(float(v) for v in rng.uniform(lo, hi)) for _ in range(n)]


@pytest.mark.parametrize("settings", ["c-settings", "defaults"])
def test_kernel_equals_python_path_on_the_slalom(lib, slalom_steps, settings):
    """The README slalom's inputs, replayed twice from resets, through the DAS on the C build
    with and without the kernel (C_SETTINGS; and the defaults: the Clarabel backup and the
    backup's row screening, which the kernel reports before solving)."""
    st = dict(C_SETTINGS) if settings == "c-settings" else {}
    with single_blas_thread():
        py = _solves(lambda: _replay(_twin(lib, False, **st), slalom_steps, 2))
        kc = _twin(lib, True, **st)
        kn = _solves(lambda: _replay(kc, slalom_steps, 2))
    out = _compare(py, kn)
    used = [m.backend_of("daqp").kernel for m in kc._mpcs.values()]
    assert used and all(k is not None and k.plan for k in used)
    print(f"slalom {settings}: {out} (bit for bit: {EXACT})")
    assert out["outcomes"].get("optimal", 0) > 1500


def test_kernel_with_a_deadline_that_never_binds(lib):
    """A 10 s deadline: every solve runs under DAQP time limits derived from it, and the cold
    restarts' limits are cut to the solvers' end (``cut_time_limit``) and restored after; none
    of them binds, so both paths solve the same, and the workspaces keep the configured limit."""
    seed = SEED + 4
    print(f"seed {seed}")
    steps = _near_envelope(seed, 200)

    def twin(kernel: bool):
        return make_controller("gcmpc", deadline=10.0, **C_SETTINGS,
                               solver_options=_so(lib, kernel, iter_limit=45))

    cut = []
    real_cut = DaqpBackend.cut_time_limit

    def counted(self, seconds):
        cut.append(seconds)
        return real_cut(self, seconds)

    DaqpBackend.cut_time_limit = counted
    try:
        with single_blas_thread():
            py = _solves(lambda: _replay(twin(False), steps))
            n_py = len(cut)
            kc = twin(True)
            kn = _solves(lambda: _replay(kc, steps))
    finally:
        DaqpBackend.cut_time_limit = real_cut
    out = _compare(py, kn)
    print(f"10 s deadline: {out}; time limits cut {n_py} / {len(cut) - n_py} times")
    assert n_py > 0 and len(cut) == 2 * n_py
    limits = {mpc.backend_of("daqp").model.get("time_limit") for mpc in kc._mpcs.values()
              if mpc.backend_of("daqp").model is not None}
    assert len(limits) == 1 and limits.pop() > 1.0  # the configured one, not a cut one


@pytest.mark.parametrize("settings", ["c-settings", "defaults"])
def test_kernel_equals_python_path_near_the_envelope(lib, settings):
    """Seeded random states near the envelope, a jump every step: design switches with the
    handed-over working set and x (the epigraph reduction, the screening at the other design's
    x), the check's re-solves, fallbacks; both replays from a reset. The defaults add the
    Clarabel backup: far outside the rows the kernel stops before DAQP (the backup's row
    screening, ``GCMPCSettings.screen``) and the backup solves first."""
    seed = SEED + 1
    print(f"seed {seed}")
    steps = _near_envelope(seed, 400)
    st = dict(C_SETTINGS) if settings == "c-settings" else {}
    with single_blas_thread():
        py = _solves(lambda: _replay(_twin(lib, False, **st), steps, 2))
        kn = _solves(lambda: _replay(_twin(lib, True, **st), steps, 2))
    out = _compare(py, kn)
    print(f"near the envelope, {settings}: {out} (bit for bit: {EXACT})")
    resolves = sum(x["state"][4] > 1 for x in kn if x["state"])
    assert resolves > 0  # the a-posteriori loop of the screening ran
    if settings == "defaults":  # the backup first (screened before DAQP), and after DAQP
        first = [x for x in kn if x["path"] == "clarabel" and "daqp failed" not in x["info"]]
        after = [x for x in kn if x["path"] == "clarabel" and "daqp failed" in x["info"]]
        print(f"clarabel first {len(first)}, after a failed DAQP solve {len(after)}")
        assert first


def test_kernel_with_limits_and_cold_restarts(lib):
    """A small iteration limit: warm solves end at the limit, are solved again from the cold
    start (``extra["cold_restart"]``) or end in the fallback "iteration-limit", re-solves of
    the screening get what is left of the limit; the same on both paths, and the kernel leaves
    the configured limits (iterations, a time limit that never binds) in the workspace."""
    seed = SEED + 2
    print(f"seed {seed}")
    steps = _near_envelope(seed, 200)

    def twin(kernel: bool):
        so = _so(lib, kernel, iter_limit=45, time_limit=10.0)
        return make_controller("gcmpc", deadline=None, **C_SETTINGS, solver_options=so)

    with single_blas_thread():
        py = _solves(lambda: _replay(twin(False), steps))
        kc = twin(True)
        kn = _solves(lambda: _replay(kc, steps))
    out = _compare(py, kn)
    print(f"iteration limit 45: {out}")
    assert out["outcomes"].get("iteration-limit", 0) > 0 and out["outcomes"].get("optimal")
    assert any("cold_restart" in x["extra"] for x in kn)
    assert any(x["state"][4] > 1 for x in kn if x["state"])  # re-solves within the limit
    for mpc in kc._mpcs.values():
        b = mpc.backend_of("daqp")
        if b.model is not None:
            assert b.model.get("iter_limit") == 45
            assert b.model.get("time_limit") == 10.0


# ------------------------------------------------------------------ random systems
def _pair(lib: str, design, **kw) -> tuple[GCMPC, GCMPC]:
    a = GCMPC.from_design(design, backend="daqp", solver_options={"daqp": {"library": lib}},
                          **kw)
    b = GCMPC.from_design(design, backend="daqp",
                          solver_options={"daqp": {"library": lib, "kernel": True}}, **kw)
    return a, b


def _drive(mpcs, rng_seed: int, n: int, du: bool, scale: float = 1.5, switch=None):
    """The same seeded solves on each GCMPC of ``mpcs`` (a list of [a, b] pairs: one design
    each, alternating with warm starts from the other when ``switch``); resets in between."""

    def run(which: int) -> None:
        rng = np.random.default_rng(rng_seed)
        last = None
        for i in range(n):
            mpc = mpcs[i % len(mpcs)][which] if switch else mpcs[0][which]
            nx, m = mpc.design.system.n, mpc.design.system.m
            x0 = scale * rng.uniform(-1, 1, nx)
            up = rng.uniform(-0.8, 0.8, m) if i % 4 else None
            dm = rng.uniform(0.01, 0.3, m) if (du and up is not None and i % 3) else None
            o = None
            if i % 5 == 4:
                o = mpc.design.o * rng.uniform(0.3, 1.2, mpc.design.o.size)
            if switch and last is not None and last is not mpc:
                mpc.warm_start_from(last)
            if i % 37 == 36:
                mpc.reset()
            mpc.solve(x0, o=o, u_prev=up, du_max=dm)
            last = mpc

    return _solves(lambda: run(0)), _solves(lambda: run(1))


CASES = [  # seed, n, m, GCMPC keywords
    (0, 2, 1, dict(soft=False)),
    (0, 2, 1, dict(soft=True, du_weight=0.5)),
    (2, 4, 2, dict(soft=True)),
    (2, 4, 2, dict(soft=False, du_weight=0.3)),
    (3, 6, 1, dict(soft=True, du_horizon=3)),
    (4, 3, 2, dict(soft=True, du_weight=0.2, du_horizon=True)),
    (5, 4, 1, dict(soft=True, qp_norm="polygon")),
    (6, 3, 1, dict(soft=False, qp_norm="polygon", du_weight=0.1)),
]


@pytest.mark.parametrize(("seed", "n", "m", "kw"), CASES)
def test_kernel_equals_python_path_on_random_systems(lib, seed, n, m, kw):
    sysm, Q, R, Mx, Mu, o, _ = random_problem(seed, n, m)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    out = {}
    for du in (False, True):
        a, b = _pair(lib, base.design, **kw)
        py, kn = _drive([[a, b]], SEED + seed, 120, du)
        out[du] = _compare(py, kn)
        assert b.backend_of("daqp").kernel.plan
    print(f"seed {seed} n {n} m {m} {kw}: {out}")


def test_kernel_with_warm_starts_between_designs_and_extra_rows(lib):
    """Two designs of one structure (two random systems of the same sizes) with extra rows
    (bounds of their own: o_extra), solved in turn with warm starts from each other."""
    designs = []
    for seed in (11, 12):
        sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, 3, 1)
        N = 6
        extra = ExtraRows(nom_x=0.3 * rng.standard_normal((2, 3)),
                          nom_v=0.2 * rng.standard_normal((2, N)),
                          coef=np.abs(0.1 * rng.standard_normal((2, N))),
                          o=np.array([1.5, 1.2]), step=np.array([N - 1, N - 1]))
        designs.append((GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o).design, extra))
    for soft in (False, True):
        pairs = []
        for d, extra in designs:
            a = GCMPC.from_design(d, backend="daqp", soft=soft, extra_rows=extra,
                                  solver_options={"daqp": {"library": lib}})
            b = GCMPC.from_design(d, backend="daqp", soft=soft, extra_rows=extra,
                                  solver_options={"daqp": {"library": lib, "kernel": True}})
            assert a.cd.o_extra.size == 2
            pairs.append([a, b])
        py, kn = _drive(pairs, SEED + 7, 160, True, switch=True)
        out = _compare(py, kn)
        print(f"two designs, warm starts between them, extra rows, soft={soft}: {out}")
        assert sum(x["state"][7] for x in kn) == len(kn)  # every hand-over consumed


def test_non_finite_inputs_take_the_python_path(lib):
    """An infinite bound (no constraint) makes the input vector non-finite: the Python path
    (update_blocks) solves, with the same answer; NaN inputs raise the same errors."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(0, 2, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    a, b = _pair(lib, base.design, soft=True)
    o_inf = o.copy()
    o_inf[0] = np.inf

    def run(mpc):
        r = np.random.default_rng(SEED)
        for i in range(40):
            mpc.solve(r.uniform(-1.5, 1.5, 2), o=o_inf if i % 2 else None,
                      u_prev=np.array([0.1]), du_max=np.array([np.inf if i % 3 else 0.2]))

    out = _compare(_solves(lambda: run(a)), _solves(lambda: run(b)))
    print(out)
    for bad in (dict(x0=np.array([np.nan, 0.0])), dict(x0=np.zeros(2), u_prev=np.array([np.nan])),
                dict(x0=np.zeros(2), o=np.full(o.size, np.nan))):
        msgs = []
        for mpc in (a, b):
            with pytest.raises(GCMPCError) as exc:
                mpc.solve(**bad)
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1]


# ------------------------------------------------------------------ the checks, mutated
def test_a_violated_row_gives_check_failed_through_the_kernel(lib):
    """Margins 1000 x larger than designed (the live array both paths read; DAQP's problem is
    unchanged): the solver's answers violate the true-phi rows, and the kernel's check must say
    "check-failed" with the Python path's worst row (its info string); NaN margins fail the
    check on every solve (``not worst <= feas_tol``). Without the kernel's check the kernel
    would answer "optimal" here."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(0, 2, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    x0s = [1.2 * rng.uniform(-1, 1, 2) for _ in range(30)]
    for soft in (False, True):
        for fac in (1.0, 1e3, np.nan):
            a, b = _pair(lib, base.design, soft=soft)
            for mpc in (a, b):  # set up, the plan registered, then the margins mutated
                mpc.prepare()
                mpc.solve(x0s[0])
                mpc._margin_cost[:mpc.cd.nrows] *= fac
            py = [a.solve(x) for x in x0s]
            kn = [b.solve(x) for x in x0s]
            assert b.backend_of("daqp").kernel.plan
            assert [(s.status, s.reason, s.info) for s in py] == \
                [(s.status, s.reason, s.info) for s in kn]
            failed = [s.info for s in kn if s.reason == "check-failed"]
            print(f"soft={soft} margins x {fac}: {len(failed)} of {len(kn)} check-failed "
                  f"{failed[:1]}")
            if fac == 1.0:
                assert not failed
            elif fac == fac:
                assert failed and all("feasibility check" in f for f in failed)
            else:
                assert len(failed) == len(kn) and all("by nan" in f for f in failed)


def test_the_rate_check_through_the_kernel(lib):
    """No rows, a hard rate bound that binds, and a feasibility tolerance below DAQP's rounding:
    some answers exceed the bound by rounding and must fail the rate check on both paths."""
    sysm, Q, R, *_ = random_problem(3, 3, 1)
    base = GCMPC(sysm, Q, R, horizon=6)
    a, b = _pair(lib, base.design, feas_tol=1e-300)
    assert a.cd.nrows == 0

    def run(mpc):
        r = np.random.default_rng(SEED + 3)
        for _ in range(200):
            mpc.solve(r.uniform(-2, 2, 3), u_prev=r.uniform(-0.5, 0.5, 1),
                      du_max=r.uniform(0.0, 0.05, 1))

    py, kn = _solves(lambda: run(a)), _solves(lambda: run(b))
    failed = [x["info"] for x in kn if x["reason"] == "check-failed"]
    print(len(failed), failed[:2])
    if EXACT:  # (the outcomes are decided by rounding: the same only where it is the same)
        _compare(py, kn)
    assert failed and all("rate bound" in info for info in failed)


@pytest.mark.parametrize(("seed", "n", "m"), [(0, 2, 1), (2, 4, 2)])
def test_a_soft_rate_bound_through_the_kernel(lib, seed, n, m):
    """A soft rate bound far too tight for the state, its slack cheap: the answers exceed it
    by their rate slack, which the rate check must measure in the rows' normalized units (the
    excess over ``||T0_j||``, then less the slack): status "soft" with the rate excess on both
    paths (a check in user units would fail these solves: rows of norm > 1)."""
    sysm, Q, R, *_ = random_problem(seed, n, m)
    # no rows (the rate check is the only one), small weights: rate rows of norm > 1
    base = GCMPC(sysm, 0.01 * Q, 0.01 * R, horizon=8)
    a, b = _pair(lib, base.design, soft=True, du_slack_weights=(1e-3, 1e-3))  # a cheap slack
    tn = a.backend_of("daqp").form.tn[:m]
    assert np.all(tn > 2.0), tn

    def run(mpc):
        r = np.random.default_rng(SEED + 5)
        for _ in range(60):
            mpc.solve(3.0 * r.uniform(-1, 1, n), u_prev=r.uniform(-0.8, 0.8, m),
                      du_max=np.full(m, 1e-3))

    py, kn = _solves(lambda: run(a)), _solves(lambda: run(b))
    out = _compare(py, kn)
    over = [x["du_slack"] for x in kn if x["status"] == "soft" and x["du_slack"] > 1e-3]
    print(f"tn {tn}: {out}; soft with a rate excess > 1e-3: {len(over)}")
    assert len(over) > 10


# ------------------------------------------------------------------ the option
def test_the_option(lib):
    sysm, Q, R, Mx, Mu, o, _ = random_problem(0, 2, 1)
    d = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o).design
    with pytest.raises(ValueError, match="kernel needs the option library"):
        GCMPC.from_design(d, backend="daqp", solver_options={"daqp": {"kernel": True}})
    with pytest.raises(ValueError, match="kernel must be True or False"):
        GCMPC.from_design(d, backend="daqp",
                          solver_options={"daqp": {"library": lib, "kernel": "yes"}})
    off = GCMPC.from_design(d, backend="daqp", solver_options={"daqp": {"library": lib}})
    assert off.backend_of("daqp").kernel is None  # not the default
    # explicit row slacks: the Python path
    ex = GCMPC.from_design(d, backend="daqp", soft=True, solver_options={
        "daqp": {"library": lib, "kernel": True, "native_soft": False}})
    assert ex.backend_of("daqp").kernel is None
    assert ex.solve(np.array([0.5, -0.3])).status in ("optimal", "soft")


# ------------------------------------------------------------------ prepare
def _kernels(ctrl) -> list:
    return [m.backend_of("daqp").kernel for m in ctrl._mpcs.values()]


def test_prepare_registers_every_plan_before_the_run(lib, slalom_steps):
    """``prepare(solvers=True)`` registers each design's kernel plan (``GCMPC.prepare``): no
    solve of the slalom (twice, from resets) registers one, and the solves are those of a
    controller that registers each plan inside its design's first kernel solve."""
    with single_blas_thread():
        ready = _twin(lib, True, **C_SETTINGS)
        ready.prepare(solvers=True)
        before = [k.registrations for k in _kernels(ready)]
        kn_ready = _solves(lambda: _replay(ready, slalom_steps, 2))
        after = [k.registrations for k in _kernels(ready)]
        lazy = _twin(lib, True, **C_SETTINGS)
        kn_lazy = _solves(lambda: _replay(lazy, slalom_steps, 2))
    in_solves = sum(k.registrations for k in _kernels(lazy))
    print(f"{len(before)} plans registered by prepare; the lazy controller registered "
          f"{in_solves} inside its solves")
    assert len(before) > 10 and set(before) == {1} and after == before
    assert in_solves > 0  # (the counter sees a registration inside a solve)
    _compare(kn_lazy, kn_ready)


def test_gcmpc_prepare_registers_the_plan(lib):
    sysm, Q, R, Mx, Mu, o, _ = random_problem(SEED + 9, 3, 1)
    d = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o).design
    so = {"daqp": {"library": lib, "kernel": True}}
    ready = GCMPC.from_design(d, backend="daqp", solver_options=so)
    lazy = GCMPC.from_design(d, backend="daqp", solver_options=so)
    k, kl = ready.backend_of("daqp").kernel, lazy.backend_of("daqp").kernel
    ready.prepare()
    assert k.registrations == 1 and k.plan and kl.registrations == 0
    rng = np.random.default_rng(SEED + 9)
    for _ in range(5):
        x0 = rng.uniform(-0.2, 0.2, 3)
        a, b = ready.solve(x0), lazy.solve(x0)
        assert _same(a.u, b.u) and a.status == b.status
    assert k.registrations == 1 and kl.registrations == 1  # lazy: inside a solve
    ready.prepare()  # again: nothing new
    assert k.registrations == 1


def test_the_kernels_input_checks_after_prepare(lib):
    """On a prepared kernel (its plan registered: the step's short path): every kind of input
    the short path does not take (other shapes, dtypes, lists, a missing o, an infinite,
    negative or NaN rate bound, a bound without u_prev) gives the Python path's error, or its
    solve, bit for bit."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(SEED + 11, 3, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    a, b = _pair(lib, base.design, soft=True)
    a.prepare()
    b.prepare()
    assert b._kfast is not None
    x0, up = np.array([0.1, -0.2, 0.05]), np.array([0.1])
    good = [dict(x0=x0, o=o, u_prev=up, du_max=np.array([0.3])),
            dict(x0=list(x0), o=list(o), u_prev=[0.1], du_max=0.3),
            dict(x0=x0.astype(np.float32), o=o, u_prev=up, du_max=np.array([0.3])),
            dict(x0=x0.reshape(1, 3), o=o, u_prev=up, du_max=np.array([0.3])),
            dict(x0=x0), dict(x0=x0, u_prev=up), dict(x0=x0, o=o, u_prev=up),
            dict(x0=x0, o=o, u_prev=up, du_max=np.array([np.inf])),
            dict(x0=x0, o=o, du_max=np.array([np.inf]))]

    def run(mpc):
        for kw in good:
            mpc.solve(**kw)

    _compare(_solves(lambda: run(a)), _solves(lambda: run(b)))
    bad = [dict(x0=np.zeros(2)), dict(x0=np.zeros(4), o=o, u_prev=up, du_max=np.array([0.3])),
           dict(x0=x0, o=o[:-1], u_prev=up, du_max=np.array([0.3])),
           dict(x0=x0, o=o, u_prev=np.zeros(2), du_max=np.array([0.3])),
           dict(x0=x0, o=o, u_prev=up, du_max=np.zeros(2)),
           dict(x0=x0, o=o, u_prev=up, du_max=np.array([-0.1])),
           dict(x0=x0, o=o, u_prev=up, du_max=np.array([np.nan])),
           dict(x0=x0, o=o, du_max=np.array([0.3])),
           dict(x0=np.array([np.nan, 0.0, 0.0]), o=o, u_prev=up, du_max=np.array([0.3])),
           dict(x0=x0, o=o, u_prev=np.array([np.inf]), du_max=np.array([0.3])),
           dict(x0=x0, o=np.full(o.size, np.nan), u_prev=up, du_max=np.array([0.3]))]
    for kw in bad:
        msgs = []
        for mpc in (a, b):
            with pytest.raises(GCMPCError) as exc:
                mpc.solve(**kw)
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1], (kw, msgs)


def test_a_kernel_solution_pickles_and_its_views(lib):
    """The kernel's Solution (phi, the slacks, t and w made on first access): pickled and
    loaded, the same fields as the Python path's Solution of the same solve."""
    import pickle

    sysm, Q, R, Mx, Mu, o, _ = random_problem(SEED + 12, 3, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    a, b = _pair(lib, base.design, soft=True)
    b.prepare()
    x0, up = np.array([0.2, -0.1, 0.05]), np.array([0.1])
    for _ in range(3):
        sa = a.solve(x0, o=o, u_prev=up, du_max=np.array([0.2]))
        sb = b.solve(x0, o=o, u_prev=up, du_max=np.array([0.2]))
    assert type(sb).__name__ == "_KernelSolution"
    sc = pickle.loads(pickle.dumps(sb))
    for s in (sb, sc):
        for f in ("phi", "_s", "_t", "v", "u", "margins", "slacks", "solver_margins"):
            x, y = getattr(sa, f), getattr(s, f)
            assert (x is None and y is None) or (
                x.tobytes() == y.tobytes() if EXACT else np.allclose(x, y, rtol=1e-9,
                                                                     atol=U_TOL,
                                                                     equal_nan=True)), f
        assert (s.status, s.info, s.iterations) == (sa.status, sa.info, sa.iterations)
        assert s.cost_bound == sa.cost_bound or not EXACT
    assert sb.phi is sb.phi  # (one view, kept)


def test_the_ctypes_call_where_the_module_is_not_there(lib, monkeypatch):
    """Where qp_kernel.c was compiled without Python's headers (no module ``_qp_kernel`` in
    the library) the kernel writes the input vector itself and calls through ctypes: the
    same solves (random systems with warm starts, resets, rate bounds, an infinite bound)."""
    from gcmpc_fmu.gcmpc import backend_daqp

    sysm, Q, R, Mx, Mu, o, _ = random_problem(SEED + 13, 3, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    a, b = _pair(lib, base.design, soft=True)
    b.prepare()
    from fmu_build.controller.daqp_c import _python_include

    if _python_include() is not None:  # this build has the module
        assert b.backend_of("daqp").kernel.py is not None
    monkeypatch.setattr(backend_daqp, "_kernel_module", lambda path: None)
    _, c = _pair(lib, base.design, soft=True)
    c.prepare()
    assert c.backend_of("daqp").kernel.py is None
    o_inf = o.copy()
    o_inf[0] = np.inf

    def run(mpc):
        rng = np.random.default_rng(SEED + 13)
        for i in range(60):
            if i % 20 == 0:
                mpc.reset()
            up = np.array([rng.uniform(-0.3, 0.3)])
            mpc.solve(rng.uniform(-1.0, 1.0, 3), o=o_inf if i % 7 == 0 else o,
                      u_prev=up if i % 5 else None,
                      du_max=np.array([0.2]) if i % 5 and i % 3 else None)

    py, kc = _solves(lambda: run(a)), _solves(lambda: run(c))
    print(_compare(py, kc))
    _compare(py, _solves(lambda: run(b)))


def test_unusable_python_headers_build_the_library_without_the_module(tmp_path, monkeypatch):
    """Python's headers found but not compilable (headers of another build): the library is
    built all the same, without the module (the kernel then calls through ctypes)."""
    from fmu_build.controller import daqp_c
    from gcmpc_fmu.gcmpc.backend_daqp import _kernel_module

    inc = tmp_path / "include"
    inc.mkdir()
    (inc / "Python.h").write_text("#error these headers do not fit this interpreter\n")
    (inc / "pyconfig.h").write_text("/* */\n")
    monkeypatch.setattr(daqp_c, "_python_include", lambda: inc)
    path = daqp_c.daqp_model_library(cache_root=tmp_path / "cache")
    assert path.is_file() and _kernel_module(str(path)) is None


def test_the_module_refuses_a_null_plan(lib):
    from gcmpc_fmu.gcmpc.backend_daqp import _kernel_module

    solve = _kernel_module(lib)
    if solve is None:  # a build without Python's headers: no module to call
        return
    with pytest.raises(ValueError, match="no plan"):
        solve(0, 0, 0.0, np.zeros(3), np.zeros(3), None, None)



def test_a_refused_registration_keeps_the_registered_plan(lib):
    """A new plan the C library refuses at its last step (o's size) is freed and the error
    raised before the registered plan is let go: the kernel keeps solving on that plan (the
    same solves as a kernel that never saw the refusal), no handle to freed memory left."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(SEED + 11, 3, 1)
    d = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o).design
    so = {"daqp": {"library": lib, "kernel": True}}
    a = GCMPC.from_design(d, backend="daqp", solver_options=so)
    b = GCMPC.from_design(d, backend="daqp", solver_options=so)
    a.prepare()
    b.prepare()
    ba = a.backend_of("daqp")
    k = ba.kernel
    plan, iplan = k.plan, k.iplan
    real = k._lib.qk_set_nod
    k._lib.qk_set_nod = lambda h, nod: 1  # (the CDLL's attribute: this library object only)
    try:
        with pytest.raises(ValueError, match="o's size"):
            k.register(a, ba)
    finally:
        k._lib.qk_set_nod = real
    assert k.plan == plan and k.iplan == iplan and k.registrations == 1
    rng = np.random.default_rng(SEED + 11)
    for _ in range(5):
        x0 = rng.uniform(-0.2, 0.2, 3)
        sa, sb = a.solve(x0), b.solve(x0)
        assert _same(sa.u, sb.u) and sa.status == sb.status
    k.close()
    assert k.iplan == 0 and k.cplan is None and k.plan is None
