"""The online problem: settings validated in one place, the backend registry, solver limits and
their reasons, the solver-free fallback, and extra constraint rows added at setup."""

from __future__ import annotations

import numpy as np
import pytest
from _gcmpc_helpers import random_problem

from gcmpc_fmu.gcmpc import (
    GCMPC,
    REASONS,
    ExtraRows,
    GCMPCError,
    GCMPCSettings,
    available_backends,
    backend_names,
)
from gcmpc_fmu.gcmpc.formulation import PathResult


def test_settings_are_validated_once_and_name_the_field() -> None:
    assert {"daqp", "osqp", "clarabel"} <= set(backend_names())
    assert {"daqp", "osqp", "clarabel"} <= set(available_backends())
    for bad, word in [(dict(backend="simplex"), "backend"), (dict(backup="lp"), "backup"),
                      (dict(du_weight=-1.0), "du_weight"), (dict(slack_weights=(1.0,)), "slack"),
                      (dict(du_horizon=-2), "du_horizon"), (dict(time_limit=0.0), "time_limit"),
                      (dict(iter_limit=0), "iter_limit"),
                      (dict(solver_options={"gurobi": {}}), "solver_options")]:
        with pytest.raises(GCMPCError, match=word):
            GCMPCSettings(**bad)
    with pytest.raises(GCMPCError, match="unknown GCMPC setting"):
        GCMPCSettings.of(path="qp")
    s = GCMPCSettings.of(GCMPCSettings(soft=True), backend="daqp")
    assert s.soft and s.backend == "daqp" and s.du_slack_weights == s.slack_weights


def test_one_formulation_per_kind_shared_by_the_qp_backends() -> None:
    sysm, Q, R, Mx, Mu, o, _ = random_problem(3, 3, 1)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, backend="daqp")
    d, q = mpc.backend_of("daqp"), mpc.backend_of("osqp")
    assert d.form is q.form and d.form.kind == "qp"
    c = mpc.backend_of("clarabel")
    assert c.form.kind == "socp" and c.form is not d.form
    x0 = np.array([0.4, -0.3, 0.2])
    a, b = mpc.solve(x0, backend="daqp"), mpc.solve(x0, backend="osqp")
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(a.u, b.u, atol=1e-4)
    assert a.reason == "" and np.isfinite(a.solver_time) and a.solver_time <= a.solve_time


@pytest.mark.parametrize("backend", ["daqp", "clarabel"])
def test_a_solver_limit_gives_the_certified_fallback_with_its_reason(backend) -> None:
    sysm, Q, R, Mx, Mu, o, _ = random_problem(5, 4, 2)
    x0 = np.array([1.5, -1.0, 0.5, 0.8]) * 0.3
    ref = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend=backend).solve(x0)
    assert ref.status == "optimal" and ref.iterations > 1
    limited = GCMPC.from_design(GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o).design,
                                backend=backend, iter_limit=1)
    sol = limited.solve(x0)
    assert sol.status == "fallback" and sol.reason == "iteration-limit", sol.info
    np.testing.assert_allclose(sol.u, np.clip(-limited.design.K[0] @ x0, -0.2, 0.2))
    assert np.isfinite(sol.cost_bound) and sol.reason in REASONS
    free = limited.fallback(x0, reason="deadline")
    assert free.status == "fallback" and free.reason == "deadline"
    np.testing.assert_allclose(free.u, sol.u)
    assert free.cost_bound == pytest.approx(sol.cost_bound)


def test_reasons_of_failure_and_infeasibility(monkeypatch) -> None:
    sysm, Q, R, Mx, Mu, o, _ = random_problem(2, 4, 2)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=0.2 * o, backend="daqp")
    x0 = np.array([1.5, -1.0, 0.5, 0.8]) * 0.3
    b = mpc.backend_of("daqp")
    monkeypatch.setattr(b, "solve", lambda: PathResult("failed", "daqp exitflag -2"))
    assert mpc.solve(x0).reason == "solver-failed"
    monkeypatch.setattr(b, "solve", lambda: PathResult("infeasible", "daqp exitflag -1"))
    sol = mpc.solve(x0)
    assert sol.status == "infeasible" and sol.reason == "infeasible"
    bad = PathResult("solved", "ok", w=np.full(mpc.cd.nv, 50.0), t=np.zeros(mpc.cd.nt))
    monkeypatch.setattr(b, "solve", lambda: bad)
    assert mpc.solve(x0).reason == "check-failed"


@pytest.mark.parametrize("backend", ["daqp", "clarabel"])
def test_extra_rows_are_enforced_with_their_margins(backend) -> None:
    """An extra row on z_N (a terminal bound) added at setup: the solution satisfies it with
    the row's own margin, and without it the bound is violated (so the row is what acts)."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(1, 3, 1)
    base = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, backend=backend)
    cd, d = base.cd, base.design
    x0 = np.array([0.3, -0.2, 0.15])
    free = base.solve(x0)
    assert free.status == "optimal"
    zN = free.x_pred[-1]
    a = np.zeros(3)
    a[int(np.argmax(np.abs(zN)))] = np.sign(zN[np.argmax(np.abs(zN))])
    coef = np.full((1, d.N), 0.01)  # a margin of 0.01 per unit of each phi_j
    bound = 0.5 * float(a @ zN)
    extra = ExtraRows(nom_x=(a @ cd.Zx[-1])[None], nom_v=(a @ cd.Zv[-1])[None], coef=coef,
                      o=np.array([bound]), step=np.array([d.N]))
    mpc = GCMPC.from_design(d, backend=backend, extra_rows=extra)
    sol = mpc.solve(x0)
    assert sol.status == "optimal", sol.info
    lhs = a @ sol.x_pred[-1] + coef[0] @ sol.phi
    assert lhs <= bound + 1e-6
    assert a @ zN + coef[0] @ free.phi > bound + 1e-3


def test_daqp_native_soft_rows_give_the_explicit_slack_problem() -> None:
    """DAQP's soft constraints with weights (slack_lin, 1 / (2 slack_quad)) solve the same
    problem as explicit slack variables: same input, same slack, on steps where the envelope
    rows must give (tight bounds)."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(7, 3, 1)
    design = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o).design
    kw = dict(soft=True, slack_weights=(10.0, 5.0))
    native = GCMPC.from_design(design, backend="daqp", **kw)
    explicit = GCMPC.from_design(design, backend="daqp", **kw,
                                 solver_options={"daqp": {"native_soft": False}})
    exact = GCMPC.from_design(design, backend="clarabel", **kw)
    o_tight = o.copy()
    o_tight[:6] = 0.05  # state bounds the initial states violate: the rows must give
    n_soft = 0
    for _ in range(10):
        x0 = rng.uniform(-0.6, 0.6, 3)
        a, b = native.solve(x0, o=o_tight), explicit.solve(x0, o=o_tight)
        assert a.status == b.status
        if a.status == "soft":
            n_soft += 1
            np.testing.assert_allclose(a.u, b.u, atol=1e-6)
            assert a.slack == pytest.approx(b.slack, rel=1e-4, abs=1e-7)
            assert exact.solve(x0, o=o_tight).status == "soft"  # the rows must give there too
    assert n_soft >= 5


@pytest.mark.parametrize("soft,m,dw", [(True, 1, 0.3), (False, 2, 0.0), (True, 2, 0.1)])
def test_fused_step_maps_equal_the_block_by_block_vectors(soft, m, dw) -> None:
    """The per-step input map (one product Z @ [x0, o, u_prev, du_max]) writes the same f and
    b as the block-by-block update, with and without a rate bound and an infinite bound (which
    takes the block path); the output map gives Cw w, A_env x, y and u_0 of the formulas."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(7, 3, m)
    mpc = GCMPC(sysm, Q, R, horizon=5, Mx=Mx, Mu=Mu, o=o, backend="daqp", soft=soft,
                du_weight=dw, du_horizon=2)
    form = mpc.backend_of("daqp").form
    form.b0[:] = rng.uniform(-0.1, 0.1, form.b0.size)  # a constant part, on both paths
    form.n_o = -1  # (the input map is rebuilt at the next update, reading b0)
    print("seed 7")
    for trial in range(6):
        x0 = rng.uniform(-1, 1, 3)
        om = o * rng.uniform(0.5, 1.5, o.size)
        up = rng.uniform(-1, 1, m) if trial % 3 else None
        dm = rng.uniform(0.05, 0.5, m) if (up is not None and trial % 2) else None
        if trial == 5:
            om[0] = np.inf
        form.update(x0, om, up, dm)
        fused_b, fused_f, on = form.b.copy(), form.f.copy(), form.du_on
        form.update_blocks(x0, om, up, dm)
        np.testing.assert_allclose(fused_b, form.b, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fused_f, form.f, rtol=1e-12, atol=1e-12)
        assert on == form.du_on
        x = rng.standard_normal(form.nx)
        form.post(x, x0)
        cd = form.cd
        w = x[:cd.nv]
        np.testing.assert_allclose(form.Cw_w, cd.Cw @ w, atol=1e-12)
        np.testing.assert_allclose(form.Aenv_x, form.A_env @ x, atol=1e-12)
        v = cd.T @ w
        y = np.concatenate([cd.Yx_raw[k] @ x0 + cd.Yv_raw[k] @ v for k in range(cd.N)])
        np.testing.assert_allclose(form.y, y, atol=1e-12)
        np.testing.assert_allclose(form.u0, v[:m] - mpc.design.K[0] @ x0, atol=1e-12)


def test_screen_sends_states_far_outside_the_rows_to_the_backup_first() -> None:
    """With ``screen``, a state violating a row by more than it (normalized, at zero offsets)
    is solved by the backup directly; a state inside is solved by the primary; both answers
    are the problem's (soft: a certified solver solution, no fallback)."""
    sysm, Q, R, Mx, Mu, o, _ = random_problem(3, 3, 1)
    mpc = GCMPC(sysm, Q, R, horizon=5, Mx=Mx, Mu=Mu, o=o, backend="daqp", backup="clarabel",
                soft=True, screen=5.0)
    near = mpc.solve(np.array([0.2, -0.1, 0.1]))
    assert near.path == "daqp" and near.status == "optimal"
    far_x = np.array([40.0, -30.0, 25.0])
    far = mpc.solve(far_x)
    form = mpc.backend_of("daqp").form
    assert -form.b_env.min() > 5.0  # the screen's condition held
    assert far.path == "clarabel" and far.status in ("soft", "optimal") and far.reason == ""
    unscreened = GCMPC.from_design(mpc.design, backend="daqp", backup="clarabel", soft=True)
    assert unscreened.solve(far_x).path == "daqp"
    with pytest.raises(GCMPCError, match="screen"):
        GCMPCSettings(screen=0.0)


def _step_from_data(D: dict, x0, o, u_prev, du_max):
    """docs/controller.md section 8, steps 3-8, from the exported design data alone (the
    algorithm the C controller mirrors): u, status, cost bound."""
    import daqp

    m, N, q = D["m"], D["N"], D["q"]
    z = np.concatenate([x0, o, u_prev, du_max, [1.0]])
    zb = D["Z"] @ z
    nb = zb.size - m
    b = np.minimum(zb[:nb], D["O_CLIP"])
    f = D["f0"].copy()
    if D["du_weight"] > 0:
        f[:m] = zb[nb:]
    model = daqp.Model()
    model.setup(D["H"], f, D["A"], np.concatenate([D["bup_x"], b]), D["blo"], D["sense"])
    if D["native_soft"]:
        model.soft_weights(rho_u=D["rho"], w_u=D["w"])
    if D["settings"]:
        st = model.settings
        st.update(D["settings"])
        model.settings = st
    x, _, flag, _ = model.solve()
    assert flag in (1, 2)
    nx, nr = D["nx"], D["nrows"]
    p = D["Post"] @ np.concatenate([x[:nx], x0])
    cw, ax, y, u0 = p[:nr], p[nr:2 * nr], p[2 * nr:2 * nr + N * q], p[2 * nr + N * q:]
    phi = np.sqrt((y.reshape(N, q) ** 2).sum(axis=1))
    me = D["margin_cost"] @ phi
    b_env = b[:nr]
    s = np.maximum(ax - b_env, 0.0)
    assert np.max(cw + me[:nr] - b_env - s) <= D["feas_tol"]
    sd = max(float(x[D["nv"] + D["nt"]]), 0.0) if D["nsd"] else 0.0
    status = "soft" if max(s.max(), sd) > D["feas_tol"] else "optimal"
    w = x[:D["nv"]]
    e = me[nr:] + np.abs(w)
    cb = x0 @ D["P0"] @ x0 + e @ e + D["du_weight"] * float((u0 - u_prev) @ (u0 - u_prev))
    return u0, status, cb


def test_step_data_reproduces_the_solve() -> None:
    """The per-step algorithm over ``GCMPC.step_data()`` (what the C controller reads) gives
    the library's u, status and cost bound: a change of the per-step math in one of them and
    not in the other fails here."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(11, 4, 1)
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, backend="daqp", soft=True,
                du_weight=0.2, du_horizon=3, slack_weights=(1e3, 10.0))
    D = mpc.step_data()
    print("seed 11")
    seen = set()
    for _ in range(12):
        x0 = rng.uniform(-2.5, 2.5, 4)
        om = o * rng.uniform(0.6, 1.2, o.size)
        up, dm = rng.uniform(-0.5, 0.5, 1), rng.uniform(0.05, 0.6, 1)
        sol = mpc.solve(x0, o=om, u_prev=up, du_max=dm)
        u, status, cb = _step_from_data(D, x0, om, up, dm)
        assert sol.status == status
        np.testing.assert_allclose(sol.u, u, atol=1e-7)
        assert sol.cost_bound == pytest.approx(cb, rel=1e-6)
        seen.add(status)
    assert seen == {"optimal", "soft"}
