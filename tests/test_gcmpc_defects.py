"""Issue #11 item 4: the library defects, each with a test that failed before its fix."""

from __future__ import annotations

import numpy as np
import pytest
from _gcmpc_helpers import random_problem

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError, UncertainSystem
from gcmpc_fmu.gcmpc.formulation import PathResult


def test_horizon_one_refuses_state_rows_it_cannot_keep() -> None:
    """With N = 1 the only step is k = 0, whose state rows involve only the measured state: they
    were dropped silently and every solve was "optimal". Now a clear error."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(0, 3, 1)
    with pytest.raises(GCMPCError, match="horizon=1"):
        GCMPC(sysm, Q, R, horizon=1, Mx=Mx, Mu=Mu, o=o)
    # input rows alone are fine at N = 1 (they act on u_0)
    sol = GCMPC(sysm, Q, R, horizon=1, Mx=Mx[-2:], Mu=Mu[-2:], o=o[-2:]).solve(np.ones(3))
    assert sol.status == "optimal" and abs(sol.u[0]) <= o[-1] + 1e-9


def test_soft_socp_is_never_reported_infeasible() -> None:
    """A soft problem is feasible by construction. On this system (10 % uncertainty, states
    beyond their rows) Clarabel used to report PrimalInfeasible after 2 iterations."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(3, 6, 1, h=0.1)
    mpc = GCMPC(sysm, Q, R, horizon=10, Mx=Mx, Mu=Mu, o=o, soft=True, backend="clarabel")
    qp = GCMPC.from_design(mpc.design, soft=True, backend="daqp")
    for _ in range(10):
        x0 = rng.uniform(-3, 3, 6)
        sol = mpc.solve(x0)
        assert sol.status in ("optimal", "soft"), sol.info
        ref = qp.solve(x0)  # the QP (more conservative) needs at least as much slack
        assert ref.status in ("optimal", "soft")


def test_the_backup_also_answers_an_infeasible_qp(monkeypatch) -> None:
    sysm, Q, R, Mx, Mu, o, _ = random_problem(2, 4, 2)
    x0 = np.array([1.5, -1.0, 0.5, 0.8]) * 0.3
    ref = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="clarabel").solve(x0)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="daqp",
                backup="clarabel")
    monkeypatch.setattr(mpc.backend_of("daqp"), "solve",
                        lambda: PathResult("infeasible", "daqp exitflag -1"))
    sol = mpc.solve(x0)
    assert sol.path == "clarabel" and sol.status == ref.status == "optimal"
    np.testing.assert_allclose(sol.u, ref.u, rtol=1e-6, atol=1e-8)


def test_slack_is_a_fraction_of_the_bound() -> None:
    """x+ = x + u, |x| <= 2, |u| <= 0.1, from x0 = 2.5: the rows must give. ``slack`` is the
    largest row slack over its bound (it was the slack in normalized row units, 1/||row||
    times the user units: not a fraction of anything)."""
    sysm = UncertainSystem([[1.0]], [[1.0]], np.zeros((1, 1)), np.zeros((1, 1)),
                           np.zeros((1, 1)))
    Mx = np.array([[1.0], [-1.0], [0.0], [0.0]])
    Mu = np.array([[0.0], [0.0], [1.0], [-1.0]])
    o = np.array([2.0, 2.0, 0.1, 0.1])
    for backend in ("clarabel", "daqp"):
        mpc = GCMPC(sysm, [[1.0]], [[0.01]], horizon=5, Mx=Mx, Mu=Mu, o=o, soft=True,
                    backend=backend)
        sol = mpc.solve([2.5])
        assert sol.status == "soft"
        frac = sol.slacks / o[None, :]
        assert sol.slack == pytest.approx(float(frac.max()), rel=1e-9), backend
        k, i = np.unravel_index(np.argmax(frac), frac.shape)
        x_k = sol.x_pred[k, 0] if i < 2 else sol.u_pred[k, 0]  # the row's value ...
        assert abs(x_k) - o[i] == pytest.approx(sol.slack * o[i], rel=1e-4)  # ... its excess
        normalized = float(np.max(sol._s))  # the old report
        assert abs(normalized - sol.slack) > 1e-3 * sol.slack


def test_margins_come_from_the_formula_not_from_free_epigraphs() -> None:
    """On inactive rows the SOCP's epigraph variables t are free above ||y||: the margins
    reported from them were arbitrary there. Now margins = coef @ phi on every row."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(4, 4, 1, h=0.08)
    mpc = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o, backend="clarabel")
    loose = 0
    for _ in range(5):
        sol = mpc.solve(0.3 * rng.uniform(-1, 1, 4))
        if sol.status != "optimal":
            continue
        true = mpc.design.margins.coef @ sol.phi
        ok = ~np.isnan(sol.margins)
        np.testing.assert_allclose(sol.margins[ok], true[ok], rtol=1e-12, atol=1e-15)
        loose += int(np.any(sol.solver_margins[ok] > true[ok] * 1.01 + 1e-9))
    assert loose >= 1  # the epigraphs are indeed loose somewhere: the old report was wrong
