"""Tests that would catch a broken bound (issue #11 item 6).

Random systems whose uncertainty is 10-40 % of ||F||, initial states on the edge of the feasible
set (so constraints are active), horizons N = 1, 6, 10, and a multi-step adversary
(:mod:`_adversary`: projected gradient over the whole disturbance sequence plus vertex sequences)
against: the margins (a brute-force worst case of every tight row must not exceed the margin
the design computed, and the true system driven by that sequence keeps the row), the cost bound
(a cost-maximizing adversary must not exceed ``cost_bound``), and the closed loop (the state rows
of the next state hold under an adversary aiming several steps ahead).

Every case prints its seed; the draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
from _adversary import (
    Horizon,
    check_tightest_rows,
    row_objective,
    uncertain_problem,
    worst_case,
)

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError

# (seed, n, m, q, uncertainty ratio ||H|| ||Ex|| / ||F||)
SYSTEMS = [(101, 3, 1, 2, 0.10), (102, 4, 2, 2, 0.25), (103, 3, 1, 2, 0.40), (104, 2, 1, 1, 0.30)]
TOL = 1e-7


def _edge_state(mpc: GCMPC, direction: np.ndarray, cap: float) -> tuple[np.ndarray, object]:
    """The state s * direction with the largest s <= cap whose hard problem is feasible
    (bisection), and its solution: constraints are active there."""
    lo, hi = 0.0, cap
    sol_hi = mpc.solve(hi * direction)
    if sol_hi.status == "optimal":
        return hi * direction, sol_hi
    best = mpc.solve(0.0 * direction)
    assert best.status == "optimal"
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        sol = mpc.solve(mid * direction)
        if sol.status == "optimal":
            lo, best = mid, sol
        else:
            hi = mid
    return lo * direction, best


def _problem(seed, n, m, q, ratio, N, theta="auto"):
    sysm, Q, R, Mx, Mu, o, rng = uncertain_problem(seed, n, m, q, ratio)
    ratio_real = np.linalg.norm(sysm.H, 2) * np.linalg.norm(sysm.Ex, 2) / np.linalg.norm(sysm.F, 2)
    assert 0.1 - 1e-9 <= ratio_real <= 0.4 + 1e-9
    if N == 1:  # one step: only the rows with an input part act (pure state rows are refused)
        keep = np.any(Mu != 0, axis=1)
        Mx, Mu, o = Mx[keep], Mu[keep], o[keep]
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=theta)
    return mpc, Mx, Mu, o, rng


def _directions(rng, n, count):
    d = rng.standard_normal((count, n))
    return d / np.max(np.abs(d), axis=1, keepdims=True)  # on the unit box's surface


@pytest.mark.parametrize("N", [6, 10])
@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_margins_bound_the_multi_step_worst_case(seed, n, m, q, ratio, N):
    """For the tightest rows of each step of an edge-of-feasibility solve, the multi-step
    worst case of the error term (Mx_i - Mu_i Kt_k) e_k is at most the design's margin
    coef[k, i, :] @ phi, and the TRUE system under that disturbance sequence keeps the row."""
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio} N={N}")
    mpc, Mx, Mu, o, rng = _problem(seed, n, m, q, ratio, N)
    checked = active = 0
    tight = np.inf
    for direction in _directions(rng, n, 2):
        _x0, sol = _edge_state(mpc, direction, cap=3.0)
        for _k, i, adv, marg, nom in check_tightest_rows(mpc, sol, Mx, Mu, o, rng, tol=TOL):
            checked += 1
            if marg > 1e-6:
                tight = min(tight, adv / marg)
                if nom + marg >= o[i] - 1e-5:
                    active += 1
    print(f"rows checked {checked}, active with a margin {active}, "
          f"min adversary/margin {tight:.3f}")
    assert active >= 1  # the test exercises rows whose margin decides feasibility


def _cost_objective(hz: Horizon, Q, R, S):
    """J(e) = sum_k x_k'Q x_k + u_k'R u_k + x_N'S x_N with x = z + e, u = un - Kt e."""
    N = hz.N

    def g(e):
        x = hz.z + e
        u = hz.un - np.einsum("kij,kj->ki", hz.Kt, e[:N])
        return float(np.einsum("ki,ij,kj->", x[:N], Q, x[:N]) + np.einsum("ki,ij,kj->", u, R, u)
                     + x[N] @ S @ x[N])

    def ge(e):
        x = hz.z + e
        u = hz.un - np.einsum("kij,kj->ki", hz.Kt, e[:N])
        out = np.zeros_like(e)
        out[:N] = 2 * x[:N] @ Q - 2 * np.einsum("kij,ki->kj", hz.Kt, u @ R)
        out[N] = 2 * S @ x[N]
        return out

    return g, ge


@pytest.mark.parametrize("theta", ["auto", 0.3])
@pytest.mark.parametrize("N", [1, 6, 10])
@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_cost_bound_against_a_cost_maximizing_adversary(seed, n, m, q, ratio, N, theta):
    """The realized cost of the horizon policy under the cost-maximizing disturbance sequence
    (and on the true system) stays below ``sol.cost_bound``."""
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio} N={N} theta={theta}")
    mpc, _Mx, _Mu, _o, rng = _problem(seed, n, m, q, ratio, N, theta)
    d = mpc.design
    worst_ratio = 0.0
    for direction in _directions(rng, n, 2):
        for scale in (1.0, 0.5):
            x0, sol = _edge_state(mpc, direction, cap=3.0)
            if scale != 1.0:
                sol = mpc.solve(scale * x0)
                assert sol.status == "optimal"
            hz = Horizon.of(mpc, sol)
            g, ge = _cost_objective(hz, d.Q, d.R, d.S)
            J, dirs = worst_case(hz, g, ge, rng, vertex_max=64, iters=60)
            x, u, _ = hz.true_run(dirs)
            J_true = float(sum(x[k] @ d.Q @ x[k] + u[k] @ d.R @ u[k] for k in range(N))
                           + x[N] @ d.S @ x[N])
            assert J_true == pytest.approx(J, rel=1e-9, abs=1e-12)
            assert sol.cost_bound * (1 + 1e-9) + 1e-12 >= J, (J, sol.cost_bound)
            worst_ratio = max(worst_ratio, J / sol.cost_bound)
    print(f"theta={d.theta:.2f} max adversarial J / cost_bound = {worst_ratio:.3f}")


def _closed_loop(seed, n, m, q, ratio, N):
    mpc, Mx, Mu, o, rng = _problem(seed, n, m, q, ratio, N)
    d = mpc.design
    state = ~np.any(Mu != 0, axis=1)
    steps = infeasible = 0
    worst = -np.inf
    for direction in _directions(rng, n, 3):
        # near the edge of the feasible set, inside the unit state box
        x = 0.95 * _edge_state(mpc, direction, cap=0.97)[0]
        for _ in range(12):
            sol = mpc.solve(x)
            if sol.status != "optimal":
                assert sol.status == "infeasible", sol.info
                infeasible += 1
                break
            assert np.all(Mx @ x + Mu @ sol.u <= o + TOL)
            hz = Horizon.of(mpc, sol)
            # aim several steps ahead: the first disturbance of the worst sequence for the
            # tightest state row at step h (h = 1 for N = 1)
            h = min(3, N)
            e_rows = Mx[state]
            i = int(np.argmax(e_rows @ sol.x_pred[h] - o[state]))
            g, ge = row_objective(e_rows[i], h)
            _, dirs = worst_case(hz, g, ge, rng, steps=h, vertex_max=16, iters=20, starts=2)
            xs, _, _ = hz.true_run(dirs)
            x = xs[1]
            steps += 1
            worst = max(worst, float(np.max(Mx[state] @ x - o[state])))
    return steps, infeasible, worst, d


@pytest.mark.parametrize("N", [6, 10])
@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_closed_loop_state_rows_hold_under_a_multi_step_adversary(seed, n, m, q, ratio, N):
    """Receding horizon on the true state, starting near the edge of the state box: while the
    solves are feasible, every applied input keeps its rows and the next state keeps the state
    rows, with the disturbance chosen to push toward the tightest row several steps ahead."""
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio} N={N}")
    steps, infeasible, worst, _ = _closed_loop(seed, n, m, q, ratio, N)
    print(f"steps {steps}, runs ended infeasible {infeasible}, worst state row - o {worst:.3g}")
    assert steps >= 3
    assert worst <= TOL


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS[:1])
def test_horizon_1_with_pure_state_rows_is_refused_by_name(seed, n, m, q, ratio):
    """With N = 1 the only constraint step is k = 0, whose pure state rows involve only the
    measured state: no state row would constrain the next state. The library refuses the
    problem naming the horizon instead of reporting "optimal" for an unconstrained state."""
    sysm, Q, R, Mx, Mu, o, _ = uncertain_problem(seed, n, m, q, ratio)
    with pytest.raises(GCMPCError, match="horizon=1"):
        GCMPC(sysm, Q, R, horizon=1, Mx=Mx, Mu=Mu, o=o)
