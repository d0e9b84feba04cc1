"""The condensed rows of the online problem against an independent simulation (issue #11 item 6).

``condense`` builds, once per design, the rows the solver sees. These tests recompute every
quantity the guarantee depends on from its definition, by simulating the nominal policy step by
step (z_{k+1} = F z_k + G u_k, u_k = -K_k z_k + v_k), not from the condensed matrices:

* the kept rows are exactly the (k, i) with a nonzero row, less the pure state rows at k = 0
  (they involve only the measured state), then the extra rows, each with its step;
* each kept row's nominal value nom_x x0 + nom_v v is Mx_i z_k + Mu_i u_k of the simulation,
  its margin coefficients and constant are the design's coef[k, i] and const[k, i];
* y_k = Ex z_k + Eu u_k (the argument of phi_k) is Yx_raw[k] x0 + Yv_raw[k] v, and the scaled
  epigraph rows give sy y_k; an epigraph variable exists for every step whose phi enters a
  margin (and none for the others);
* v = T w with sum_k v_k' Rbar_k v_k = ||w||^2;
* the normalized row rs (Cw w + Ct t) <= rs (o - const - Cx x0) is the user's row times a
  positive scale, and that scale makes the (w, t) part of unit norm, or ROW_FLOOR x the row's
  physical norm when that is larger.

Seeds are printed; draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
from _gcmpc_helpers import nominal_rollout, random_problem

from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
from gcmpc_fmu.gcmpc.condensed import ROW_FLOOR, ExtraRows, condense


def _problem(seed: int, m: int, additive: float, mixed: bool):
    """A random system (n = 3) with box rows, optionally one mixed row 0.5 x_0 + 0.5 u_0 <= o,
    a zero row, and an additive channel."""
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, 3, m, q=2, h=0.15)
    if additive:
        sysm = UncertainSystem(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu,
                               additive * rng.standard_normal((3, 1)))
    if mixed:
        Mx = np.vstack([Mx, 0.5 * np.eye(1, 3), np.zeros((1, 3))])
        Mu = np.vstack([Mu, 0.5 * np.eye(1, m), np.zeros((1, m))])
        o = np.r_[o, 1.5, 1.0]
    return sysm, Q, R, Mx, Mu, o, rng


@pytest.mark.parametrize(("seed", "m", "additive", "mixed", "N"),
                         [(401, 1, 0.0, True, 5), (402, 2, 0.05, True, 4),
                          (403, 1, 0.03, False, 2), (1403, 1, 0.03, False, 2)])
def test_condensed_rows_equal_the_simulated_rows(seed, m, additive, mixed, N):
    print(f"seed={seed} m={m} additive={additive} mixed={mixed} N={N}")
    sysm, Q, R, Mx, Mu, o, rng = _problem(seed, m, additive, mixed)
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    d = mpc.design
    n, q, nr = sysm.n, sysm.q, Mx.shape[0]
    # an extra row on z_N with its own margin and constant
    a = rng.standard_normal(n)
    cd0 = condense(d)
    ex_coef = np.abs(rng.standard_normal((1, N)))
    ex_coef[0, -1] = 0.0  # phi_{N-1} then enters no margin: no epigraph variable for it
    extra = ExtraRows(nom_x=(a @ cd0.Zx[-1])[None], nom_v=(a @ cd0.Zv[-1])[None],
                      coef=ex_coef, o=np.array([2.0]), step=np.array([N]),
                      const=np.array([0.01]))
    cd = condense(d, extra)
    # kept rows: every nonzero row at every step, less the pure state rows at k = 0
    nonzero = np.any(Mx != 0, axis=1) | np.any(Mu != 0, axis=1)
    pure_state = ~np.any(Mu != 0, axis=1)
    want = [(k, i) for k in range(N) for i in range(nr)
            if nonzero[i] and not (k == 0 and pure_state[i])]
    assert cd.n_design_rows == len(want)
    assert list(zip(cd.rows_k[:len(want)].tolist(), cd.rows_i[:len(want)].tolist(),
                    strict=True)) == want
    assert cd.rows_k[-1] == N and cd.rows_i[-1] == nr  # the extra row indexes [o; extra.o]
    np.testing.assert_array_equal(cd.o_extra, extra.o)
    md = d.margins
    const = md.const if md.const is not None else np.zeros((N, nr))
    for r, (k, i) in enumerate(want):
        np.testing.assert_array_equal(cd.coef_rows[r], md.coef[k, i])
        assert cd.const_rows[r] == const[k, i]
    np.testing.assert_array_equal(cd.coef_rows[-1], ex_coef[0])
    assert cd.const_rows[-1] == 0.01
    if additive:
        assert np.any(cd.const_rows[:len(want)] > 0)
    # nominal row values and y_k against the simulation, for random (x0, v)
    for _ in range(3):
        x0 = rng.uniform(-1.0, 1.0, n)
        v = rng.uniform(-1.0, 1.0, N * m)
        z, u, y = nominal_rollout(d, x0, v)
        for k in range(N + 1):
            np.testing.assert_allclose(cd.Zx[k] @ x0 + cd.Zv[k] @ v, z[k], atol=1e-10)
        vals = cd.nom_x @ x0 + cd.nom_v @ v
        sim = [Mx[i] @ z[k] + Mu[i] @ u[k] for k, i in want] + [a @ z[N]]
        np.testing.assert_allclose(vals, sim, rtol=1e-10, atol=1e-10)
        for k in range(N):
            np.testing.assert_allclose(cd.Yx_raw[k] @ x0 + cd.Yv_raw[k] @ v, y[k],
                                       rtol=1e-10, atol=1e-10)
        # v = T w: the cost's sum v_k' Rbar_k v_k is ||w||^2, and the scaled epigraph rows
        w = np.linalg.solve(cd.T, v)
        rbar = sum(float(v[k * m:(k + 1) * m] @ d.Lbar[k] @ d.Lbar[k].T @ v[k * m:(k + 1) * m])
                   for k in range(N))
        assert float(w @ w) == pytest.approx(rbar, rel=1e-10)
        for ai, j in enumerate(cd.t_steps):
            np.testing.assert_allclose(cd.Yw[ai] @ w + cd.Yx[ai] @ x0, cd.sy[ai] * y[j],
                                       rtol=1e-10, atol=1e-12)
        # the normalized row (moved to the right side: rs (o - const - Cx x0)) is the user's
        # row times rs > 0: same left side Cw w + Ct t for t_a = sy_a phi_a
        phi = np.linalg.norm(y, axis=1)
        t = cd.sy * phi[cd.t_steps]
        lhs = cd.Cw @ w + cd.Ct @ t + cd.Cx @ x0
        user = vals + cd.coef_rows @ phi
        np.testing.assert_allclose(lhs, cd.rs * user, rtol=1e-9, atol=1e-12)
    assert np.all(cd.rs > 0)
    # an epigraph variable for each phi_j that enters a margin (and y_j can be nonzero)
    enters = [j for j in range(N) if np.any(md.coef[:, :, j] > 0) or np.any(ex_coef[:, j] > 0)]
    assert cd.t_steps.tolist() == enters
    assert q > 0 and cd.Yw.shape == (len(enters), q, N * m)
    # the scale: unit norm of the (w, t) part, floored at ROW_FLOOR x the physical norm
    wt = np.linalg.norm(np.hstack([cd.Cw, cd.Ct]), axis=1)
    phys = np.r_[np.linalg.norm(np.hstack([Mx, Mu]), axis=1)[cd.rows_i[:len(want)]],
                 np.linalg.norm(np.hstack([extra.nom_x, extra.nom_v]), axis=1)]
    raw = wt / cd.rs  # the row's (w, t) norm before scaling
    np.testing.assert_allclose(1.0 / cd.rs, np.maximum(raw, ROW_FLOOR * phys), rtol=1e-10)
    # every row the floor does not act on is scaled to a unit (w, t) part, and there is one
    clear = raw >= ROW_FLOOR * phys
    assert clear.any()
    np.testing.assert_allclose(wt[clear], 1.0, rtol=1e-10)
    # the floor acts on rows that BARELY depend on (w, t) only: every row whose (w, t) norm is
    # at least a tenth of its physical norm is scaled to a unit (w, t) part (seeds 401-403
    # have such rows; seed 1403 has none: its largest R + G'PG make every (w, t) part < 0.07
    # of the physical norm, so it checks the rest only)
    strong = raw >= 0.1 * phys
    np.testing.assert_allclose(wt[strong], 1.0, rtol=1e-10)
    print(f"rows {cd.nrows}, epigraphs {cd.nt}, floored rows "
          f"{int(np.sum(raw < ROW_FLOOR * phys))}")


def test_a_row_with_a_tiny_w_part_is_floored_at_its_physical_norm():
    """A state row whose dependence on (w, t) is tiny (x_0 with G's first entry ~ 0 at step
    1): its scale is ROW_FLOOR x ||[Mx_i, Mu_i]||, not the tiny norm (which would scale its bound
    and slack up by orders of magnitude)."""
    seed = 404
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, _ = random_problem(seed, 3, 1, q=2, h=0.15)
    G = sysm.G.copy()
    G[0] = 1e-7
    F = sysm.F.copy()
    F[0, 1:] = 0.0  # x_0 at step 1 depends on x0 only (and on v through G[0] ~ 0)
    sysm = UncertainSystem(F, G, sysm.H, 1e-3 * sysm.Ex, 1e-3 * sysm.Eu, None)
    mpc = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    cd = condense(mpc.design)
    r = int(np.flatnonzero((cd.rows_k == 1) & (cd.rows_i == 0))[0])
    raw = np.linalg.norm(np.hstack([cd.Cw[r], cd.Ct[r]])) / cd.rs[r]
    phys = np.linalg.norm(np.r_[Mx[0], Mu[0]])
    assert raw < ROW_FLOOR * phys
    assert 1.0 / cd.rs[r] == pytest.approx(ROW_FLOOR * phys, rel=1e-12)


def test_horizon_one_accepts_input_rows_and_a_zero_row():
    """horizon=1 refuses pure state rows (they act from k = 1 on); input rows and a zero row
    0 x + 0 u <= 1 (which constrains nothing) are accepted, and the input rows hold."""
    seed = 405
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, 3, 1, q=2, h=0.15)
    keep = ~np.any(Mu != 0, axis=1)  # the state rows ...
    Mx1 = np.vstack([Mx[~keep], np.zeros((1, 3))])  # ... left out, a zero row added
    Mu1 = np.vstack([Mu[~keep], np.zeros((1, 1))])
    o1 = np.r_[o[~keep], 1.0]
    mpc = GCMPC(sysm, Q, R, horizon=1, Mx=Mx1, Mu=Mu1, o=o1)
    assert mpc.cd.nrows == int(np.sum(~keep))  # the zero row is not kept
    sol = mpc.solve(rng.uniform(-1.0, 1.0, 3))
    assert sol.status == "optimal"
    assert np.all(Mu1[:-1] @ sol.u <= o1[:-1] + 1e-7)


def test_an_all_zero_extra_row_keeps_the_problem_finite():
    """An extra row 0 x0 + 0 v + 0 phi <= 1 (e.g. a degenerate terminal facet) has no norm to
    normalize by: its scale stays finite (1) and the online problem solves as without it."""
    seed = 406
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, 3, 1, q=2, h=0.15)
    base = GCMPC(sysm, Q, R, horizon=4, Mx=Mx, Mu=Mu, o=o)
    d = base.design
    extra = ExtraRows(nom_x=np.zeros((1, 3)), nom_v=np.zeros((1, 4)), coef=np.zeros((1, 4)),
                      o=np.array([1.0]), step=np.array([4]))
    cd = condense(d, extra)
    assert np.all(np.isfinite(cd.rs)) and cd.rs[-1] == 1.0
    assert np.all(np.isfinite(cd.Cw)) and np.all(np.isfinite(cd.Ct))
    x0 = 0.3 * rng.uniform(-1.0, 1.0, 3)
    a, b = base.solve(x0), GCMPC.from_design(d, extra_rows=extra).solve(x0)
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(b.u, a.u, rtol=1e-6, atol=1e-8)
