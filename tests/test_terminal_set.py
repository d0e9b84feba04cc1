"""Robust positively invariant terminal polytope (gcmpc_fmu.gcmpc.terminal, issue #11 item 3).

Random uncertain systems with a robustly stabilizing terminal gain (the LMI guaranteed-cost
gain), the diagonal box of the uncertainty (2^q vertex matrices). The module's own a-posteriori
check is re-done independently: the polytope's vertices (scipy's half-space intersection) mapped
by every vertex matrix stay inside, sampled points under sampled (non-vertex) delta stay inside
over several steps, the constraints hold on the set, and the set is maximal (a point pushed out
of any facet leaves the constraints under some vertex sequence). The terminal rows on z_N are
checked against the nominal prediction and against the multi-step adversary of ``_adversary``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _adversary import Horizon, uncertain_problem, worst_case
from scipy.optimize import linprog
from scipy.spatial import HalfspaceIntersection

from gcmpc_fmu.gcmpc import GCMPC, make_design
from gcmpc_fmu.gcmpc.terminal import (
    TerminalSetBudgetExceeded,
    TerminalSetEmpty,
    TerminalSetError,
    box_vertices,
    rpi_polytope,
    terminal_rows,
)

SYSTEMS = [(101, 3, 1, 2, 0.10), (106, 3, 1, 2, 0.20)]


def _setup(seed, n, m, q, ratio):
    sysm, Q, R, Mx, Mu, o, rng = uncertain_problem(seed, n, m, q, ratio)
    Kf = make_design(sysm, Q, R, 1, Mx, Mu, o, design="lmi").K[0]
    ts = rpi_polytope(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, Kf, Mx, Mu, o)
    return sysm, Q, R, Mx, Mu, o, rng, Kf, ts


def _polytope_vertices(A, b):
    c = np.zeros(A.shape[1] + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([A, np.linalg.norm(A, axis=1, keepdims=True)]), b_ub=b,
                  bounds=[(None, None)] * A.shape[1] + [(0, None)], method="highs")
    assert res.status == 0 and res.x[-1] > 0
    hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), res.x[:-1])
    return hs.intersections


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_rpi_polytope_is_invariant_inside_the_constraints_and_maximal(seed, n, m, q, ratio):
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio}")
    sysm, _Q, _R, Mx, Mu, o, rng, Kf, ts = _setup(seed, n, m, q, ratio)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, check {ts.check}")
    assert ts.check["invariance_max"] <= 1e-7 and ts.check["inside_constraints_max"] <= 1e-7
    Cx = Mx - Mu @ Kf
    # the vertex condition, with vertices from an independent half-space intersection
    V = _polytope_vertices(ts.A, ts.b)
    verts = box_vertices(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, Kf)
    assert len(verts) == 2 ** q
    for x in V:
        assert np.all(Cx @ x <= o + 1e-7)
        for Av in verts:
            assert np.all(ts.A @ (Av @ x) <= ts.b + 1e-7)
    # sampled points under sampled delta (the true closed loop, not the vertex matrices)
    E = sysm.Ex - sysm.Eu @ Kf
    for _ in range(200):
        x = rng.dirichlet(np.ones(len(V))) @ V
        for _ in range(5):
            delta = rng.uniform(-1, 1, q)
            u = -Kf @ x
            x = sysm.F @ x + sysm.G @ u + sysm.H @ (delta * (E @ x))
            assert ts.contains(x, 1e-7)
            assert np.all(Mx @ x + Mu @ (-Kf @ x) <= o + 1e-7)
    # maximal: a point just outside a facet leaves the constraints under a vertex sequence
    depth = ts.iterations + 1
    for i in range(ts.A.shape[0]):
        res = linprog(-ts.A[i], A_ub=ts.A, b_ub=ts.b, bounds=[(None, None)] * n, method="highs")
        x_out = res.x + 1e-3 * ts.A[i]
        found = False
        for seq in itertools.product(range(len(verts)), repeat=depth):
            x = x_out.copy()
            for j in seq:
                if np.any(Cx @ x > o + 1e-9):
                    found = True
                    break
                x = verts[j] @ x
            if found or np.any(Cx @ x > o + 1e-9):
                found = True
                break
        assert found, f"facet {i}: the point beyond it is robustly kept, the set is not maximal"


def test_empty_or_not_contractive_sets_raise_named_errors():
    sysm, Q, R, Mx, Mu, o, _rng = uncertain_problem(101, 3, 1, 2, 0.1)
    Kf = make_design(sysm, Q, R, 1, Mx, Mu, o, design="lmi").K[0]
    # contradictory constraints: x_1 <= -1 and -x_1 <= -1
    o_bad = o.copy()
    o_bad[0], o_bad[3] = -1.0, -1.0
    with pytest.raises(TerminalSetEmpty):
        rpi_polytope(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, Kf, Mx, Mu, o_bad)
    # no feedback on an unstable scalar system x+ = (1.5 +- 0.1) x, |x| <= 1: the pre-sets
    # shrink geometrically to {0}, never finitely determined
    with pytest.raises(TerminalSetError, match="did not converge"):
        rpi_polytope(np.array([[1.5]]), np.array([[1.0]]), np.array([[0.1]]), np.array([[1.0]]),
                     np.array([[0.0]]), np.zeros((1, 1)), np.array([[1.0], [-1.0]]),
                     np.zeros((2, 1)), np.ones(2), max_iter=20)


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_terminal_rows_on_z_N_bound_the_true_x_N(seed, n, m, q, ratio):
    """nom_x x0 + nom_v v = T z_N (the solver's own prediction), and the multi-step worst case
    of T_i e_N over the disturbance sequences is at most coef_i @ phi: the true x_N satisfies
    T x_N <= T z_N + coef @ phi for every admissible D."""
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio}")
    sysm, Q, R, Mx, Mu, o, rng, _Kf, ts = _setup(seed, n, m, q, ratio)
    N = 6
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
    rows = terminal_rows(mpc.design, ts.A, ts.b)
    assert rows.nom_v.shape == (ts.A.shape[0], N * m) and rows.coef.shape == (ts.A.shape[0], N)
    tight = 0.0
    for _ in range(3):
        x0 = 0.3 * rng.uniform(-1, 1, n)
        sol = mpc.solve(x0)
        assert sol.status == "optimal"
        np.testing.assert_allclose(rows.nom_x @ x0 + rows.nom_v @ sol.v.reshape(-1),
                                   ts.A @ sol.x_pred[N], atol=1e-10)
        margin = rows.coef @ sol.phi
        hz = Horizon.of(mpc, sol)
        for i in rng.choice(ts.A.shape[0], size=3, replace=False):
            c = ts.A[i]

            def g(e, c=c):
                return float(c @ e[N])

            def ge(e, c=c):
                out = np.zeros_like(e)
                out[N] = c
                return out

            adv, dirs = worst_case(hz, g, ge, rng, vertex_max=64, iters=40)
            assert adv <= margin[i] * (1 + 1e-6) + 1e-9
            x, _, _ = hz.true_run(dirs)
            assert c @ x[N] <= c @ sol.x_pred[N] + margin[i] + 1e-9
            tight = max(tight, adv / margin[i] if margin[i] > 0 else 0.0)
    print(f"max adversary / terminal margin {tight:.3f}")
    assert tight > 0.2  # the margins are not vacuous: the adversary reaches a good part of them


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_the_budget_is_a_count_not_a_clock(seed, n, m, q, ratio, monkeypatch):
    """A set that takes k redundancy LPs and i iterations is refused by name with max_lps = k - 1
    or max_iter = i - 1 and found, identical, with exactly k / i, while every Python clock jumps
    by 1e6 s per reading (a CPU- or wall-time limit would refuse it)."""
    import time

    print(f"seed={seed}")
    sysm, _, _, Mx, Mu, o, _, Kf, ts = _setup(seed, n, m, q, ratio)
    k, it = ts.lps, ts.iterations
    assert k > 0 and it > 1
    now = [0.0]

    def jump() -> float:
        now[0] += 1e6
        return now[0]

    for clock in ("process_time", "perf_counter", "monotonic", "time"):
        monkeypatch.setattr(time, clock, jump)
    args = (sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, Kf, Mx, Mu, o)
    with pytest.raises(TerminalSetBudgetExceeded, match=f"max_lps={k - 1}"):
        rpi_polytope(*args, max_lps=k - 1)
    with pytest.raises(TerminalSetBudgetExceeded, match=f"did not converge in {it - 1}"):
        rpi_polytope(*args, max_iter=it - 1)
    for again in (rpi_polytope(*args, max_lps=k), rpi_polytope(*args, max_iter=it)):
        assert again.lps == k and again.iterations == it
        np.testing.assert_array_equal(again.A, ts.A)
        np.testing.assert_array_equal(again.b, ts.b)
    assert now[0] == 0.0  # no clock was read


def test_the_budget_tool_counts_what_max_lps_counts(monkeypatch):
    """``testbench.perf.terminal_budget`` counts the LPs the budget ``max_lps`` counts (the
    pre-set iteration's mapped rows), not every ``_LP.max`` (``remove_redundant`` and
    ``verify_invariance`` solve more): its count of a set is ``ts.lps``, and with the budget
    one below that count the set is refused, so a budget above every counted set keeps it."""
    from gcmpc_fmu.gcmpc import terminal as _terminal
    from testbench.perf import terminal_budget

    print("seed=101")
    monkeypatch.setattr(_terminal._LP, "max", _terminal._LP.max)  # restored after the test
    sysm, _, _, Mx, Mu, o, _, Kf, ts = _setup(*SYSTEMS[0])
    args = (sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, Kf, Mx, Mu, o)
    calls = [0]
    plain = _terminal._LP.max

    def every(lp, c):
        calls[0] += 1
        return plain(lp, c)

    monkeypatch.setattr(_terminal._LP, "max", every)
    cnt = terminal_budget._Counter()  # wraps the counting one: sees every call too
    what, n, found = cnt.run(1e9, lambda: rpi_polytope(*args))
    print(f"tool {what} {n} LPs, ts.lps {ts.lps}, every _LP.max {calls[0]}")
    assert what == "set" and n == ts.lps == found.lps
    assert calls[0] > n  # the redundancy removal and the a-posteriori check: not counted
    what, n, _ = cnt.run(1e9, lambda: rpi_polytope(*args, max_lps=ts.lps - 1))
    assert what == "TerminalSetBudgetExceeded" and n == ts.lps - 1
