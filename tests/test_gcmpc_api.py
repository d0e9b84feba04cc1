"""GCMPC paths vs a cvxpy reference, margins vs brute force, LMI, fallback, bad input, pickling."""

from __future__ import annotations

import pickle

import cvxpy as cp
import numpy as np
import pytest
from _gcmpc_helpers import random_problem

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError, UncertainSystem
from gcmpc_fmu.gcmpc.formulation import PathResult
from gcmpc_fmu.gcmpc.lmi import riccati_fixed_point


def cvxpy_reference(mpc: GCMPC, x0: np.ndarray, u_prev: np.ndarray | None = None,
                    du_max: np.ndarray | None = None, du_weight: float = 0.0) -> float:
    """The exact online problem written directly from the design in cvxpy: min sum v'Rbar v
    [+ du_weight ||u_0 - u_prev||^2], with |u_0 - u_prev| <= du_max when given (hard)."""
    d = mpc.design
    s = d.system
    N, m = d.N, s.m
    v = cp.Variable((N, m))
    phi = cp.Variable(N)
    z = [x0]
    for k in range(N):
        z.append((s.F - s.G @ d.K[k]) @ z[k] + s.G @ v[k])
    cons = [phi[k] >= cp.norm((s.Ex - s.Eu @ d.K[k]) @ z[k] + s.Eu @ v[k], 2) for k in range(N)]
    pure_state = ~np.any(d.Mu != 0, axis=1)
    for k in range(N):
        for i in range(d.Mx.shape[0]):
            if k == 0 and pure_state[i]:
                continue
            lhs = (d.Mx[i] - d.Mu[i] @ d.K[k]) @ z[k] + d.Mu[i] @ v[k] + d.margins.coef[k, i] @ phi
            cons.append(lhs <= d.o[i])
    obj = sum(cp.quad_form(v[k], d.Rbar[k]) for k in range(N))
    if u_prev is not None:
        u0 = -d.K[0] @ x0 + v[0]
        if du_max is not None:
            cons.append(cp.abs(u0 - u_prev) <= du_max)
        if du_weight > 0:
            obj = obj + du_weight * cp.sum_squares(u0 - u_prev)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return float(prob.value)


def offset_cost(mpc, sol):
    return float(sum(sol.v[k] @ mpc.design.Rbar[k] @ sol.v[k] for k in range(mpc.design.N)))


@pytest.mark.parametrize(("seed", "n", "m"), [(0, 2, 1), (2, 4, 2), (3, 6, 1)])
def test_paths_agree_with_cvxpy(seed, n, m):
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m)
    o = 0.5 * o  # make constraints active
    mpc = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    mq = GCMPC.from_design(mpc.design, backend="daqp")
    mo = GCMPC.from_design(mpc.design, backend="osqp")
    active = 0
    for _ in range(6):
        x0 = 0.5 * rng.uniform(-1, 1, n)
        se, sq, so = mpc.solve(x0), mq.solve(x0), mo.solve(x0)
        if se.status != "optimal":
            continue
        ref = cvxpy_reference(mpc, x0)
        assert offset_cost(mpc, se) == pytest.approx(ref, rel=1e-5, abs=1e-7)
        for s in (sq, so):
            if s.status == "optimal":
                assert offset_cost(mpc, s) >= offset_cost(mpc, se) - 1e-6 * (1 + abs(ref))
                # the QP's margins (1-norm bound) dominate the margins of the true phi
                true = mpc.design.margins.coef @ s.phi
                ok = ~np.isnan(s.solver_margins)
                assert np.all(s.solver_margins[ok] >= true[ok] - 1e-9)
                np.testing.assert_allclose(s.margins[ok], true[ok])
        if np.max(np.abs(se.v)) > 1e-6:
            active += 1
    assert active >= 1
    # DAQP and OSQP solve the same QP
    x0 = 0.3 * np.ones(n)
    a, b = mq.solve(x0), mo.solve(x0)
    if a.status == b.status == "optimal":
        assert offset_cost(mpc, a) == pytest.approx(offset_cost(mpc, b), rel=1e-3, abs=1e-6)


def test_margin_is_tight_upper_bound_on_two_state_case():
    """2 states, uncertainty enters at step 0 only: the step-1 margin equals the worst case over
    D (rank-one maximizer) and bounds every sampled D; at step 2 it bounds sampled sequences."""
    rng = np.random.default_rng(5)
    F = np.array([[1.0, 0.1], [0.0, 1.0]])
    G = np.array([[0.005], [0.1]])
    H = np.array([[0.02, 0.0], [0.0, 0.03]])
    Ex = np.array([[0.5, 0.2], [0.1, 0.4]])
    Eu = np.array([[0.1], [0.3]])
    sysm = UncertainSystem(F, G, H, Ex, Eu)
    Mx = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    Mu = np.array([[0.0], [0.0], [1.0]])
    o = np.array([5.0, 5.0, 5.0])
    mpc = GCMPC(sysm, np.eye(2), np.eye(1), horizon=3, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    d = mpc.design
    x0 = np.array([0.7, -0.4])
    sol = mpc.solve(x0)
    assert sol.status == "optimal"
    v = sol.v
    u0 = -d.K[0] @ x0 + v[0]

    def rows_at(Ds):
        x, z = x0.copy(), x0.copy()
        out = []
        for k, D in enumerate(Ds):
            u = -d.K[k] @ z + v[k] - d.Kt[k] @ (x - z)
            x = (F + H @ D @ Ex) @ x + (G + H @ D @ Eu) @ u
            z = (F - G @ d.K[k]) @ z + G @ v[k]
            out.append(Mx @ x + Mu @ (-d.K[k + 1] @ z + v[k + 1] - d.Kt[k + 1] @ (x - z)))
        return out

    nominal1 = rows_at([np.zeros((2, 2))])[0]
    m1 = d.margins.coef[1] @ sol.phi
    y0 = Ex @ x0 + Eu @ u0
    worst = np.zeros(3)
    for i in range(3):
        h = (Mx[i] - Mu[i] @ d.Kt[1]) @ H
        D = np.outer(h, y0) / (np.linalg.norm(h) * np.linalg.norm(y0))
        worst[i] = rows_at([D])[0][i] - nominal1[i]
    np.testing.assert_allclose(worst, m1, rtol=1e-9, atol=1e-12)
    for _ in range(300):
        D = rng.standard_normal((2, 2))
        D /= np.linalg.norm(D, 2)
        assert np.all(rows_at([D])[0] - nominal1 <= m1 + 1e-12)
    # two uncertain steps: sampled sequences stay under the step-2 margin, reasonably tightly
    nominal2 = rows_at([np.zeros((2, 2))] * 2)[1]
    m2 = d.margins.coef[2] @ sol.phi
    best = np.full(3, -np.inf)
    for _ in range(2000):
        Ds = []
        for _ in range(2):
            D = rng.standard_normal((2, 2))
            Ds.append(D / np.linalg.norm(D, 2))
        best = np.maximum(best, rows_at(Ds)[1] - nominal2)
    assert np.all(best <= m2 + 1e-12)
    assert np.all(best[:2] >= 0.5 * m2[:2])


def test_lmi_design_matches_riccati_fixed_point_and_rejects_uncontrollable():
    rng = np.random.default_rng(1)
    n, m, q = 3, 1, 2
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    G = rng.standard_normal((n, m))
    sysm = UncertainSystem(F, G, 0.02 * rng.standard_normal((n, q)),
                           0.3 * rng.standard_normal((q, n)), 0.2 * rng.standard_normal((q, m)))
    Q, R = np.eye(n), np.eye(m)
    mpc = GCMPC(sysm, Q, R, horizon=5, design="lmi")
    d = mpc.design
    assert 0 < d.eps < np.inf
    assert d.check["step_inequality_max_eig"] <= 1e-7
    # independent fixed point from Q with the same eps
    P_fp = riccati_fixed_point(sysm, Q, R, 1.0 / d.eps, Q)
    np.testing.assert_allclose(d.P[0], P_fp, rtol=1e-7)
    assert d.check["lmi_sdp_rel_diff"] < 0.2  # the raw SDP answer is close, not exact
    sol = mpc.solve(np.array([0.1, -0.2, 0.3]))
    assert sol.status == "optimal"
    # the held constant state: eigenvalue 1, not controllable
    Fb = np.array([[0.9, 0.1], [0.0, 1.0]])
    Gb = np.array([[1.0], [0.0]])
    sb = UncertainSystem(Fb, Gb, np.array([[0.1], [0.0]]), np.array([[0.1, 0.0]]), np.zeros((1, 1)))
    with pytest.raises(GCMPCError, match="uncontrollable mode"):
        GCMPC(sb, np.eye(2), np.eye(1), horizon=5, design="lmi")
    # the Riccati design works on it
    assert GCMPC(sb, np.eye(2), np.eye(1), horizon=5).solve([0.1, 1.0]).status == "optimal"


@pytest.mark.parametrize("path", ["clarabel", "daqp"])
def test_solver_failure_gives_saturated_fallback(path, monkeypatch):
    sysm, Q, R, Mx, Mu, o, _rng = random_problem(2, 4, 2)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend=path)
    x0 = np.array([1.5, -1.0, 0.5, 0.8]) * 0.3
    p = mpc.backend_of(path)

    def boom(*a, **k):
        raise RuntimeError("injected")

    monkeypatch.setattr(p, "solve", boom)
    sol = mpc.solve(x0)
    expected = np.clip(-mpc.design.K[0] @ x0, -0.2, 0.2)
    assert sol.status == "fallback"
    np.testing.assert_allclose(sol.u, expected)
    assert np.all(np.isfinite(sol.u)) and np.isfinite(sol.cost_bound)
    monkeypatch.setattr(p, "solve", lambda *a, **k: PathResult("failed", "MaxIterations"))
    sol = mpc.solve(x0)
    assert sol.status == "fallback" and "MaxIterations" in sol.info
    np.testing.assert_allclose(sol.u, expected)
    # a returned point that violates the constraints is not "optimal"
    bad = PathResult("solved", "Solved", w=np.full(mpc.cd.nv, 50.0), t=np.zeros(mpc.cd.nt))
    monkeypatch.setattr(p, "solve", lambda *a, **k: bad)
    assert mpc.solve(x0).status == "fallback"


def test_backup_path_answers_when_the_qp_solver_fails(monkeypatch):
    sysm, Q, R, Mx, Mu, o, _rng = random_problem(2, 4, 2)
    x0 = np.array([1.5, -1.0, 0.5, 0.8]) * 0.3
    ref = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="clarabel").solve(x0)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="daqp", backup="clarabel")
    monkeypatch.setattr(mpc.backend_of("daqp"), "solve",
                        lambda *a, **k: PathResult("failed", "daqp exitflag -2"))
    sol = mpc.solve(x0)
    # the exact path solved the step: its optimum, not the saturated feedback
    assert sol.status == ref.status and sol.path == "clarabel"
    np.testing.assert_allclose(sol.u, ref.u, rtol=1e-6, atol=1e-8)
    assert "daqp failed" in sol.info and "exitflag -2" in sol.info
    # without a backup the same failure is the saturated fallback
    plain = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="daqp")
    monkeypatch.setattr(plain.backend_of("daqp"), "solve",
                        lambda *a, **k: PathResult("failed", "daqp exitflag -2"))
    assert plain.solve(x0).status == "fallback"
    with pytest.raises(GCMPCError, match="backup"):
        GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, backup="simplex")


def test_bad_input_and_infeasibility():
    sysm, Q, R, Mx, Mu, o, _rng = random_problem(0, 3, 1)
    with pytest.raises(GCMPCError, match=r"G has shape"):
        UncertainSystem(sysm.F, np.ones((2, 1)), sysm.H, sysm.Ex, sysm.Eu)
    with pytest.raises(GCMPCError, match=r"Eu has shape"):
        UncertainSystem(sysm.F, sysm.G, sysm.H, sysm.Ex, np.ones((3, 1)))
    with pytest.raises(GCMPCError, match="R must be positive definite"):
        GCMPC(sysm, Q, np.zeros((1, 1)), horizon=5)
    with pytest.raises(GCMPCError, match="Q must be positive semidefinite"):
        GCMPC(sysm, -Q, R, horizon=5)
    with pytest.raises(GCMPCError, match="o has"):
        GCMPC(sysm, Q, R, horizon=5, Mx=Mx, Mu=Mu, o=o[:-1])
    mpc = GCMPC(sysm, Q, R, horizon=5, Mx=Mx, Mu=Mu, o=o)
    with pytest.raises(ValueError, match="NaN"):
        mpc.solve([np.nan, 0, 0])
    with pytest.raises(ValueError, match="x0 has 2 entries"):
        mpc.solve([0.0, 0.0])
    # an impossible bound: u <= -1 and -u <= -1
    o_bad = o.copy()
    o_bad[-2:] = -1.0
    for path in ("clarabel", "daqp"):
        s = mpc.solve(np.zeros(3), o=o_bad, backend=path)
        assert s.status in ("infeasible", "fallback") and np.all(np.isfinite(s.u))
    soft = GCMPC.from_design(mpc.design, soft=True)
    s = soft.solve(np.zeros(3), o=o_bad)
    assert s.status == "soft" and s.slack > 0.5
    # per-solve o: a tighter input bound is respected
    o2 = o.copy()
    o2[-2:] = 0.05
    s = mpc.solve(np.array([0.2, -0.2, 0.1]), o=o2)
    assert s.status == "optimal" and abs(s.u[0]) <= 0.05 + 1e-8


def test_du_weight_and_pickled_design_round_trip():
    sysm, Q, R, Mx, Mu, o, rng = random_problem(3, 4, 1)
    mpc = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    d2 = pickle.loads(pickle.dumps(mpc.design))
    m2 = GCMPC.from_design(d2)
    x0 = 0.3 * rng.uniform(-1, 1, 4)
    np.testing.assert_allclose(m2.solve(x0).u, mpc.solve(x0).u, rtol=1e-8, atol=1e-10)
    m3 = pickle.loads(pickle.dumps(mpc))
    np.testing.assert_allclose(m3.solve(x0).u, mpc.solve(x0).u, rtol=1e-8, atol=1e-10)
    u_prev = np.array([0.5])
    base = mpc.solve(x0)
    smooth = GCMPC.from_design(d2, du_weight=100.0).solve(x0, u_prev=u_prev)
    assert abs(smooth.u[0] - 0.5) < abs(base.u[0] - 0.5)
    v = smooth.v
    expected = (x0 @ d2.P[0] @ x0 + sum(v[k] @ d2.Rbar[k] @ v[k] for k in range(8))
                + 100.0 * float((smooth.u - u_prev) @ (smooth.u - u_prev)))
    if d2.theta == 1.0:
        assert smooth.cost_bound == pytest.approx(expected, rel=1e-9)
    else:
        assert smooth.cost_bound >= expected * (1 - 1e-12)


def test_vehicle_shaped_system():
    """The 6-state augmented vehicle system (two uncontrollable modes at 1) with the envelope."""
    from gcmpc_fmu.afi import augmented_system
    from gcmpc_fmu.envelope import envelope_constraints, tracking_cost
    from gcmpc_fmu.uncertain_tire import axle_envelopes
    from gcmpc_fmu.vehicle import VehicleParams

    p = VehicleParams()
    front, rear = axle_envelopes(p)
    vx = 20.0
    con = envelope_constraints(p, front, rear, vx)
    cost = tracking_cost()
    for uncertain in (True, False):
        aug = augmented_system(p, front, rear, vx, 0.0, uncertain=uncertain)
        s = UncertainSystem(aug.F, aug.G, aug.H, aug.Ex, aug.Eu)
        mpc = GCMPC(s, cost.Q, cost.R, horizon=15, Mx=con.Mx, Mu=con.Mu, o=con.o_at(vx),
                    soft=True, du_weight=float(cost.du_weight[0, 0]))
        d = mpc.design
        assert d.check["terminal"].startswith("Q")  # no stabilizing DARE
        if uncertain:
            assert d.eps_how == "fraction of eps_max" and d.eps == pytest.approx(0.95 * d.eps_max)
            with pytest.raises(GCMPCError, match="uncontrollable"):
                GCMPC(s, cost.Q, cost.R, horizon=15, design="lmi")
        x0 = np.array([0.5, 0.3, 0.05, 0.4, 0.25, 1.0])
        for path in ("clarabel", "daqp"):
            sol = mpc.solve(x0, backend=path, u_prev=np.zeros(1))
            assert sol.status in ("optimal", "soft")
            assert abs(sol.u[0]) <= con.o_at(vx)[4] / con.Mu[4, 0] + 1e-6


# ---------------------------------------------------------------- first-input rate bound
def _paths(design, soft=False, **kw):
    return {"socp": GCMPC.from_design(design, soft=soft, **kw),
            "daqp": GCMPC.from_design(design, soft=soft, backend="daqp", **kw),
            "osqp": GCMPC.from_design(design, soft=soft, backend="osqp", **kw)}


@pytest.mark.parametrize(("seed", "n", "m"), [(0, 2, 1), (2, 4, 2), (3, 6, 1), (4, 3, 2)])
def test_rate_bound_holds_on_random_systems(seed, n, m):
    """|u_0 - u_prev| <= du_max for every "optimal" answer of every path (hard and soft); a
    "soft" answer reports its excess; fallbacks stay in the rate box when the input rows allow
    it. The bound is active in a good share of the cases (the unbounded answer violates it)."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    # feas_tol (1e-6) is in normalized row units: the rate row j is divided by ||T0_j||
    tol = 1.0001e-6 * float(np.max(np.linalg.norm(base.cd.T[:m, :m], axis=1)))
    active = 0
    for soft in (False, True):
        for name, mpc in _paths(base.design, soft=soft, du_weight=0.5).items():
            for _ in range(8):
                x0 = 0.6 * rng.uniform(-1, 1, n)
                u_prev = rng.uniform(-0.8, 0.8, m)
                du_max = rng.uniform(0.01, 0.3, m)
                free = mpc.solve(x0, u_prev=u_prev)
                sol = mpc.solve(x0, u_prev=u_prev, du_max=du_max)
                exc = np.max(np.abs(sol.u - u_prev) - du_max)
                assert sol.du_slack == pytest.approx(max(exc, 0.0), abs=1e-9), name
                if sol.status == "optimal":  # within the a-posteriori check's tolerance
                    assert exc <= tol, (name, soft, exc)
                elif sol.status == "soft":
                    assert sol.slack > 0
                else:  # fallback: the box and the input rows |u| <= 1 intersect here
                    assert exc <= 1e-9 and np.all(np.abs(sol.u) <= 1 + 1e-9)
                if free.status == "optimal" and np.any(np.abs(free.u - u_prev) > du_max + 1e-6):
                    active += 1
    assert active >= 8


@pytest.mark.parametrize(("seed", "n", "m"), [(0, 2, 1), (2, 4, 2), (3, 6, 1)])
def test_paths_agree_with_cvxpy_with_rate_bound_active(seed, n, m):
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m)
    mpc = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=0.5 * o, du_weight=0.3)
    ps = _paths(mpc.design, du_weight=0.3)
    checked = 0
    for _ in range(10):
        x0 = 0.5 * rng.uniform(-1, 1, n)
        u_prev = rng.uniform(-0.4, 0.4, m)
        free = ps["socp"].solve(x0, u_prev=u_prev)
        if free.status != "optimal":
            continue
        # a bound that cuts the unbounded answer: half its change, at least 0.005
        du_max = np.maximum(0.5 * np.abs(free.u - u_prev), 0.005)
        if not np.any(np.abs(free.u - u_prev) > du_max + 1e-4):
            continue
        se = ps["socp"].solve(x0, u_prev=u_prev, du_max=du_max)
        if se.status != "optimal":
            continue
        ref = cvxpy_reference(mpc, x0, u_prev, du_max, du_weight=0.3)
        du = se.u - u_prev
        j_se = offset_cost(mpc, se) + 0.3 * float(du @ du)
        assert j_se == pytest.approx(ref, rel=1e-5, abs=1e-7)
        tol = 1.0001e-6 * float(np.max(np.linalg.norm(mpc.cd.T[:m, :m], axis=1)))
        assert np.max(np.abs(du) - du_max) <= tol
        assert np.max(np.abs(du) - du_max) >= -1e-5  # the bound is active at the optimum
        for key in ("daqp", "osqp"):
            s = ps[key].solve(x0, u_prev=u_prev, du_max=du_max)
            if s.status == "optimal":
                dq = s.u - u_prev
                assert offset_cost(mpc, s) + 0.3 * float(dq @ dq) >= j_se - 1e-6 * (1 + ref)
                assert np.max(np.abs(dq) - du_max) <= tol
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("soft", [False, True])
def test_infinite_rate_bound_is_the_old_behaviour(soft):
    sysm, Q, R, Mx, Mu, o, rng = random_problem(2, 4, 2)
    mpc = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=0.5 * o, du_weight=0.2)
    for name, mp in _paths(mpc.design, soft=soft, du_weight=0.2).items():
        # OSQP (ADMM, eps 1e-6 relative to a soft objective ~1e5) answers from a different
        # warm start only to ~1e-4; the exact and active-set paths agree to round-off
        atol = 3e-4 if name == "osqp" else 1e-9
        for _ in range(4):
            x0 = 0.5 * rng.uniform(-1, 1, 4)
            u_prev = rng.uniform(-0.4, 0.4, 2)
            a = mp.solve(x0, u_prev=u_prev)
            b = mp.solve(x0, u_prev=u_prev, du_max=np.inf)
            # a finite bound in between switches the rows on; off again gives the same answer
            mp.solve(x0, u_prev=u_prev, du_max=0.01)
            c = mp.solve(x0, u_prev=u_prev, du_max=[np.inf, np.inf])
            d = mp.solve(x0, u_prev=None, du_max=np.inf)
            e = mp.solve(x0)
            assert a.status == b.status == c.status
            np.testing.assert_allclose(b.u, a.u, rtol=0, atol=atol)
            np.testing.assert_allclose(c.u, a.u, rtol=0, atol=atol)
            np.testing.assert_allclose(d.u, e.u, rtol=0, atol=atol)
            assert b.du_slack == 0.0
    with pytest.raises(GCMPCError, match="du_max needs u_prev"):
        mpc.solve(np.zeros(4), du_max=0.1)
    with pytest.raises(GCMPCError, match="du_max must be >= 0"):
        mpc.solve(np.zeros(4), u_prev=np.zeros(2), du_max=-0.1)
    with pytest.raises(GCMPCError, match="du_max has 3 entries"):
        mpc.solve(np.zeros(4), u_prev=np.zeros(2), du_max=[0.1, 0.1, 0.1])


@pytest.mark.parametrize("path", ["clarabel", "daqp"])
def test_rate_bound_fallback_and_soft_conflict(path, monkeypatch):
    """An input bound u <= -0.5 against u_prev = 0.5 with du_max = 0.1: the hard problem is
    infeasible; its fallback takes the input-feasible point nearest to the rate box (-0.5). The
    soft problem answers "soft" with the excess reported. A solver failure inside a compatible
    box saturates to the intersection of the box and the input rows."""
    sysm, Q, R, Mx, Mu, o, _rng = random_problem(0, 3, 1)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, backend=path)
    o_neg = o.copy()
    o_neg[-2] = -0.5  # u <= -0.5 (row Mu = +1)
    up, dm = np.array([0.5]), np.array([0.1])
    hard = mpc.solve(np.zeros(3), o=o_neg, u_prev=up, du_max=dm)
    assert hard.status in ("infeasible", "fallback")
    np.testing.assert_allclose(hard.u, [-0.5], atol=1e-12)  # the input rows win over the box
    soft = GCMPC.from_design(mpc.design, soft=True, backend=path, du_slack_weights=(1e7, 1e5))
    s = soft.solve(np.zeros(3), o=o_neg, u_prev=up, du_max=dm)
    assert s.status == "soft" and s.slack > 0
    assert s.du_slack == pytest.approx(max(abs(s.u[0] - 0.5) - 0.1, 0.0), abs=1e-9)
    # solver failure: -K0 x0 clipped to the box [0.1, 0.3] (inside |u| <= 1)
    x0 = np.array([1.5, -1.0, 0.5])
    p = mpc.backend_of(path)
    monkeypatch.setattr(p, "solve", lambda *a, **k: PathResult("failed", "MaxIterations"))
    fb = mpc.solve(x0, u_prev=np.array([0.2]), du_max=0.1)
    expected = np.clip(np.clip(-mpc.design.K[0] @ x0, 0.1, 0.3), -1.0, 1.0)
    assert fb.status == "fallback"
    np.testing.assert_allclose(fb.u, expected, atol=1e-12)
    # a returned point that breaks the rate bound is not accepted
    w = np.zeros(mpc.cd.nv)
    w[0] = 0.9 / mpc.cd.T[0, 0] - 0.0  # v_0 = 0.9
    bad = PathResult("solved", "Solved", w=w, t=np.full(mpc.cd.nt, 1e3))
    monkeypatch.setattr(p, "solve", lambda *a, **k: bad)
    out = mpc.solve(np.zeros(3), u_prev=np.array([0.0]), du_max=0.1)
    assert out.status == "fallback" and abs(out.u[0]) <= 0.1 + 1e-12


def test_planning_rate_rows_bound_the_nominal_plan():
    """du_horizon = h: the nominal plan's input changes of steps 1..h obey du_max too (hard
    problem, "optimal"), the later ones are free, and the first input's bound still holds."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(3, 6, 1)
    base = GCMPC(sysm, Q, R, horizon=8, Mx=Mx, Mu=Mu, o=o)
    with pytest.raises(GCMPCError, match="du_horizon"):
        GCMPC.from_design(base.design, du_horizon=-1)
    plain = GCMPC.from_design(base.design)
    n_ok = n_cut = 0
    for name, mp in _paths(base.design, du_horizon=4).items():
        for _ in range(6):
            x0 = 0.4 * rng.uniform(-1, 1, 6)
            u_prev = rng.uniform(-0.3, 0.3, 1)
            du_max = np.array([0.15])
            sol = mp.solve(x0, u_prev=u_prev, du_max=du_max)
            if sol.status != "optimal":
                continue
            n_ok += 1
            d_plan = np.abs(np.diff(sol.u_pred[:, 0]))
            assert abs(sol.u[0] - u_prev[0]) <= 0.15 + 1e-5, name
            assert np.all(d_plan[:4] <= 0.15 + 1e-5), (name, d_plan)
            ref = plain.solve(x0, u_prev=u_prev, du_max=du_max)
            if ref.status == "optimal":  # fewer rows: no worse
                assert offset_cost(plain, ref) <= offset_cost(mp, sol) + 1e-6
                n_cut += int(np.any(np.abs(np.diff(ref.u_pred[:5, 0])) > 0.15 + 1e-4))
    assert n_ok >= 6
    assert n_cut >= 1  # without the planning rows the plan moves faster
