"""The online problem's matrices against an independent simulation (issue #11 item 6).

``Formulation`` writes the problem the solver sees: objective H, f; envelope rows A_env x <= b_env;
the QP's polyhedral epigraph rows A_sig x <= b_sig; the rate rows A_du x <= b_du. For random
variables x = [w, t, s_du] and data (x0, o, u_prev, du_max) these tests check each block
against quantities recomputed from their definition by simulating the nominal policy
(z_{k+1} = F z_k + G u_k, u_k = -K_k z_k + v_k, v = T w), not from the block's own matrices:

* row r of A_env x - b_env is rs_r (Mx_i z_k + Mu_i u_k + coef[k, i] @ phi + const[k, i] - o_i)
  (rs_r > 0: the same row; phi_j = t_j / sy_j), so the envelope is the tightened constraint;
* the rate rows are +-(u_0 - u_prev) - du_max and +-(u_k - u_{k-1}) - du_max, k = 1..h,
  each times a positive scale, and their slack columns (first input, planning) subtract;
* the QP's epigraph rows imply t_a >= ||sy y_a||_2 (max over the block + t = ||sy y_a||_1
  for "1-norm"), and they are absent on the SOCP;
* 0.5 x'H x + f'x = ||w||^2 + du_weight ||u_0 - u_prev||^2 (- du_weight ||u_prev + K_0 x0||^2,
  a constant) + the rate slacks' (lin s + quad s^2);
* a bound of inf or no rate bound is the clip O_CLIP (no constraint);
* ``post`` gives Cw w, A_env x, y_k and u_0 of the simulation.

Seeds are printed; draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
from _gcmpc_helpers import nominal_rollout, random_problem

from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
from gcmpc_fmu.gcmpc.condensed import O_CLIP

CASES = [  # seed, m, q, backend, soft, du_weight, du_horizon, additive
    (501, 1, 2, "daqp", True, 0.3, 2, 0.05),
    (502, 2, 2, "daqp", False, 0.0, False, 0.0),
    (503, 2, 3, "clarabel", True, 0.2, True, 0.03),
    (504, 1, 1, "osqp", True, 0.0, 1, 0.0),
]


@pytest.mark.parametrize(("seed", "m", "q", "backend", "soft", "du_weight", "du_horizon",
                          "additive"), CASES)
def test_formulation_rows_and_objective_equal_the_simulated_problem(
        seed, m, q, backend, soft, du_weight, du_horizon, additive):
    print(f"seed={seed} m={m} q={q} backend={backend} soft={soft} du_weight={du_weight} "
          f"du_horizon={du_horizon} additive={additive}")
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, 3, m, q=q, h=0.15)
    if additive:
        sysm = UncertainSystem(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu,
                               additive * rng.standard_normal((3, 1)))
    N = 4
    sw, dsw = (1e3, 20.0), (7.0, 3.0)
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5, backend=backend,
                soft=soft, du_weight=du_weight, du_horizon=du_horizon, slack_weights=sw,
                du_slack_weights=dsw)
    form = mpc.backend_of(backend).form
    cd, d = mpc.cd, mpc.design
    nv, nt = cd.nv, cd.nt
    h = 0 if du_horizon is False else (N - 1 if du_horizon is True else int(du_horizon))
    h = min(h, N - 1)
    nsd = (2 if h else 1) if soft else 0
    assert form.nx == nv + nt + nsd
    md = d.margins
    const = md.const_or_zero()
    o_ext = o * rng.uniform(0.5, 1.5, o.size)
    for trial in range(3):
        x0 = rng.uniform(-1.0, 1.0, 3)
        u_prev = rng.uniform(-0.5, 0.5, m)
        du_max = rng.uniform(0.1, 0.4, m)
        w = rng.uniform(-1.0, 1.0, nv)
        t = rng.uniform(0.0, 1.0, nt)
        sd = rng.uniform(0.0, 0.5, nsd)
        x = np.r_[w, t, sd]
        # both update paths write the same vectors (checked in test_gcmpc_online.py); take the
        # fused one, then the block one, alternately
        (form.update if trial % 2 == 0 else form.update_blocks)(x0, o_ext, u_prev, du_max)
        v = cd.T @ w
        z, u, y = nominal_rollout(mpc.design, x0, v)
        phi = np.zeros(N)
        phi[cd.t_steps] = t / cd.sy
        # envelope rows: the tightened user rows, times a positive scale
        user = np.array([Mx[i] @ z[k] + Mu[i] @ u[k] + md.coef[k, i] @ phi + const[k, i]
                         - o_ext[i] for k, i in zip(cd.rows_k, cd.rows_i, strict=True)])
        got = form.A_env @ x - form.b_env
        assert np.all(cd.rs > 0)
        np.testing.assert_allclose(got, cd.rs * user, rtol=1e-9, atol=1e-10)
        # rate rows: +-(du) - du_max, each times a positive scale, minus its slack
        du = [u[0] - u_prev] + [u[k] - u[k - 1] for k in range(1, h + 1)]
        want, slack_col = [], []
        for k, dk in enumerate(du):
            for sgn in (1.0, -1.0):
                want.append(sgn * dk - du_max)
                slack_col += [0 if k == 0 else 1] * m
        want = np.concatenate(want)
        assert form.A_du.shape[0] == want.size == 2 * m * (h + 1)
        got_du = form.A_du @ np.r_[w, t, np.zeros(nsd)] - form.b_du
        scale = got_du / want
        assert np.all(scale > 0)
        np.testing.assert_allclose(got_du, scale * want, rtol=1e-9)
        # the scale is the row's own: the same for + and - of a component at a step
        sc = scale.reshape(h + 1, 2, m)
        np.testing.assert_allclose(sc[:, 0], sc[:, 1], rtol=1e-9)
        if nsd:
            drop = form.A_du @ x - form.A_du @ np.r_[w, t, np.zeros(nsd)]
            np.testing.assert_allclose(drop, -sd[np.array(slack_col) if nsd == 2 else 0],
                                       rtol=1e-12, atol=1e-15)
        # the QP's epigraph rows: t_a >= ||sy y_a||_2 implied, = the 1-norm bound
        if backend == "clarabel":
            assert form.A_sig.shape[0] == 0
        else:
            nsg = form.A_sig.shape[0] // max(nt, 1)
            assert nsg * nt == form.A_sig.shape[0] and (nt == 0 or nsg == 2 ** q)
            blk = (form.A_sig @ x - form.b_sig).reshape(nt, nsg)
            for a, j in enumerate(cd.t_steps):
                top = float(np.max(blk[a])) + t[a]
                sy_y = cd.sy[a] * y[j]
                assert top >= np.linalg.norm(sy_y) * (1 - 1e-12) - 1e-12
                assert top == pytest.approx(float(np.sum(np.abs(sy_y))), rel=1e-9, abs=1e-12)
        # objective
        obj = 0.5 * x @ form.H @ x + form.f @ x
        c = u_prev + d.K[0] @ x0
        want_obj = float(w @ w) + du_weight * (float((u[0] - u_prev) @ (u[0] - u_prev))
                                              - float(c @ c))
        slack_w = [dsw, sw][:nsd]
        want_obj += sum(lin * s + quad * s * s for (lin, quad), s in zip(slack_w, sd,
                                                                          strict=True))
        assert obj == pytest.approx(want_obj, rel=1e-9, abs=1e-10)
        # post: Cw w, A_env x, y, u_0
        form.post(x, x0)
        np.testing.assert_allclose(form.Cw_w, cd.Cw @ w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(form.Aenv_x, form.A_env @ x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(form.y, y.reshape(-1), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(form.u0, u[0], rtol=1e-9, atol=1e-12)
    # no rate bound: the rate rows are off (clipped); without u_prev the rate part of f is 0
    form.update(x0, o_ext, u_prev, None)
    assert np.all(form.b_du == O_CLIP) and not form.du_on
    form.update(x0, o_ext, None, None)
    assert np.all(form.f[:m] == 0.0)
    # an infinite bound: that row's right side is the clip, the others unchanged
    o_inf = o_ext.copy()
    o_inf[0] = np.inf
    form.update(x0, o_ext, u_prev, du_max)
    ref = form.b_env.copy()
    form.update(x0, o_inf, u_prev, du_max)
    hit = cd.rows_i == 0
    assert hit.any()
    assert np.all(form.b_env[hit] == O_CLIP)
    # (the infinite bound takes the block path: the same values up to round-off)
    np.testing.assert_allclose(form.b_env[~hit], ref[~hit], rtol=1e-12, atol=1e-12)
