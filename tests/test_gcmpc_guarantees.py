"""Closed-loop and open-loop guarantees of the GCMPC on random uncertain systems."""

from __future__ import annotations

import numpy as np
import pytest
from _gcmpc_helpers import adversarial_D, draw_D, random_problem, step_true

from gcmpc_fmu.gcmpc import GCMPC

CASES = [(0, 2, 1), (1, 3, 1), (2, 4, 2), (3, 6, 1), (4, 5, 2)]
KINDS = ["random", "vertex", "adversarial"]


def _D(kind, sysm, Mx, o, x, u, rng):
    if kind == "adversarial":
        return adversarial_D(sysm, Mx, o, x, u, rng)
    return draw_D(kind, sysm.q, rng)


def _x0(rng, n, scale=0.6):
    return scale * rng.uniform(-1, 1, n)


@pytest.mark.parametrize(("seed", "n", "m"), CASES)
@pytest.mark.parametrize("path", ["clarabel", "daqp"])
def test_closed_loop_constraints_and_one_step_bound(seed, n, m, path):
    """Receding horizon on the TRUE state for 3 horizons: every row holds at every step, and the
    one-step guaranteed-cost inequality x'Qx + u'Ru + x1'P_1 x1 <= x'P_0 x + v0'Rbar_0 v0 holds.

    Without a terminal set recursive feasibility is not guaranteed: the guarantee covers the
    steps whose solve was feasible (a run stops at the first infeasible solve, which must be
    rare from these initial states)."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m)
    N = 8
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, backend=path)
    d = mpc.design
    solved = total = 0
    for kind in KINDS * 2:
        x = _x0(rng, n, 0.4)
        for _ in range(3 * N):
            sol = mpc.solve(x)
            total += 1
            if sol.status != "optimal":
                assert sol.status == "infeasible", sol.info
                assert np.all(np.isfinite(sol.u))
                break
            solved += 1
            u = sol.u
            assert np.all(Mx @ x + Mu @ u <= o + 1e-7)
            D = _D(kind, sysm, Mx, o, x, u, rng)
            assert np.linalg.norm(D, 2) <= 1 + 1e-12
            x1 = step_true(sysm, x, u, D)
            lhs = x @ Q @ x + u @ R @ u + x1 @ d.P[1] @ x1
            rhs = x @ d.P[0] @ x + sol.v[0] @ d.Rbar[0] @ sol.v[0]
            assert lhs <= rhs * (1 + 1e-9) + 1e-10
            x = x1
            assert np.all(Mx @ x <= o + 1e-7)  # state rows at the next step
    assert solved >= 0.8 * total


@pytest.mark.parametrize(("seed", "n", "m"), CASES)
@pytest.mark.parametrize("theta", ["auto", 1.0, 0.3])
def test_open_loop_policy_constraints_and_cost_bound(seed, n, m, theta):
    """The horizon policy u_k = -K_k z_k + v_k - Kt_k (x_k - z_k) from one solve keeps every row at
    every step k < N and realizes J = sum x'Qx + u'Ru + x_N'S x_N <= cost_bound, for any D."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m)
    N = 8
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=theta)
    d = mpc.design
    ok = 0
    for trial in range(12):
        x0 = _x0(rng, n, 0.8 * 0.6 ** (trial % 6))
        sol = mpc.solve(x0)
        if sol.status != "optimal":
            assert sol.status == "infeasible"
            continue
        ok += 1
        kind = KINDS[trial % 3]
        x, z, J = x0.copy(), x0.copy(), 0.0
        for k in range(N):
            u = -d.K[k] @ z + sol.v[k] - d.Kt[k] @ (x - z)
            rows = Mx @ x + Mu @ u
            keep = np.ones(len(o), bool) if k > 0 else ~np.any(Mx != 0, axis=1)
            assert np.all(rows[keep] <= o[keep] + 1e-7), (k, kind)
            J += x @ Q @ x + u @ R @ u
            D = _D(kind, sysm, Mx, o, x, u, rng)
            xn = step_true(sysm, x, u, D)
            z = (sysm.F - sysm.G @ d.K[k]) @ z + sysm.G @ sol.v[k]
            x = xn
        J += x @ d.S @ x
        assert sol.cost_bound * (1 + 1e-9) + 1e-10 >= J
        np.testing.assert_allclose(sol.x_pred[0], x0)
    assert ok >= 4


def test_cost_bound_is_reasonably_tight_for_the_nominal_system():
    """With no uncertainty and theta = 1 the bound equals the realized nominal cost exactly."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(7, 3, 1, h=0.0)
    mpc = GCMPC(sysm, Q, R, horizon=10, Mx=Mx, Mu=Mu, o=o)
    assert mpc.design.eps == np.inf and np.all(mpc.design.margins.coef == 0)
    sol = mpc.solve(_x0(rng, 3))
    J = sum(sol.x_pred[k] @ Q @ sol.x_pred[k] + sol.u_pred[k] @ R @ sol.u_pred[k]
            for k in range(10)) + sol.x_pred[10] @ mpc.design.S @ sol.x_pred[10]
    assert sol.cost_bound == pytest.approx(J, rel=1e-9)
