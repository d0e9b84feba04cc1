"""The QP's polyhedral bound of the disturbance cones (``GCMPCSettings.qp_norm``).

Both choices must be sound (every row set bounds the 2-norm from above, so the QP's t_k >=
||y_k||_2 and its answers keep the rows under the true phi), and "polygon" must be tighter than
"1-norm": its optimum lies between the exact SOCP's and the 1-norm QP's. Seeds are printed.
"""

from __future__ import annotations

import numpy as np
import pytest
from _adversary import uncertain_problem

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError
from gcmpc_fmu.gcmpc.normbound import QP_NORMS, norm_bound_rows, overestimation


@pytest.mark.parametrize("q", [1, 2, 3, 4])
@pytest.mark.parametrize("kind", QP_NORMS)
def test_rows_bound_the_euclidean_norm_from_above(q, kind):
    """max_i S_i y >= ||y|| for every y (sampled, and along the rows' worst directions), and
    at most overestimation(q) x ||y||."""
    seed = 300 + q
    print(f"seed={seed} q={q} kind={kind}")
    rng = np.random.default_rng(seed)
    S = norm_bound_rows(q, kind)
    y = rng.standard_normal((20000, q))
    # the directions between rows are where a polyhedral bound is loosest / tightest
    mids = S[:, None, :] + S[None, :, :]
    y = np.vstack([y, mids.reshape(-1, q), S])
    y = y[np.linalg.norm(y, axis=1) > 1e-9]
    ratio = np.max(y @ S.T, axis=1) / np.linalg.norm(y, axis=1)
    assert ratio.min() >= 1.0 - 1e-12, ratio.min()
    assert ratio.max() <= overestimation(q, kind) * (1 + 1e-12)
    print(f"rows {S.shape[0]}, ratio {ratio.min():.4f}..{ratio.max():.4f}")
    if kind == "polygon" and q in (2, 3):
        assert overestimation(q, kind) < 0.8 * overestimation(q, "1-norm")


def test_bad_qp_norm_is_refused_by_name():
    with pytest.raises(GCMPCError, match="qp_norm"):
        from gcmpc_fmu.gcmpc import GCMPCSettings
        GCMPCSettings(qp_norm="2-norm")


# absolute slack of the cost comparisons: the solvers stop at ~1e-8 of the cost, so near-zero
# optima (seed 41, n = 4, q = 3: 2.08e-8 against 1.88e-8) are equal within it
J_ABS_TOL = 1e-7


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), [(101, 3, 1, 2, 0.1),
                                                            (112, 4, 1, 3, 0.15)])
def test_polygon_qp_is_sound_and_between_the_socp_and_the_1_norm_qp(seed, n, m, q, ratio):
    """On random uncertain systems with active constraints: every "optimal" polygon-QP answer
    keeps every kept row with the margins of the TRUE phi (the a-posteriori check passed), its
    optimal offset cost is >= the exact SOCP's and <= the 1-norm QP's, and it is feasible
    wherever the 1-norm QP is."""
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio}")
    sysm, Q, R, Mx, Mu, o, rng = uncertain_problem(seed, n, m, q, ratio)
    socp = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o)
    d = socp.design
    one = GCMPC.from_design(d, backend="daqp")
    poly = GCMPC.from_design(d, backend="daqp", qp_norm="polygon")
    counts = {"both": 0, "poly only": 0, "strictly better": 0}
    for _ in range(40):
        x0 = rng.uniform(-1.0, 1.0, n) * rng.uniform(0.2, 1.0)
        a, b, c = socp.solve(x0), poly.solve(x0), one.solve(x0)
        if c.status == "optimal":
            assert b.status == "optimal", (x0, b.status)
        if b.status != "optimal":
            continue
        assert a.status == "optimal"
        # the rows hold at the true phi (x_pred / u_pred of the nominal plan + margins)
        rows = sol_rows(poly, b)
        assert np.all(rows <= 1e-6), rows.max()
        J = [float(sum(s.v[k] @ d.Rbar[k] @ s.v[k] for k in range(d.N))) for s in (a, b, c)]
        assert J[0] <= J[1] * (1 + 1e-6) + J_ABS_TOL
        if c.status == "optimal":
            counts["both"] += 1
            assert J[1] <= J[2] * (1 + 1e-6) + J_ABS_TOL
            counts["strictly better"] += int(J[1] < J[2] * (1 - 1e-6))
        else:
            counts["poly only"] += 1
    print(counts)
    assert counts["both"] >= 5 and counts["strictly better"] >= 1


def sol_rows(mpc: GCMPC, sol) -> np.ndarray:
    """max over kept rows of (nominal row + margin at the true phi - bound) / |bound|."""
    d = mpc.design
    nom = sol.x_pred[: d.N] @ d.Mx.T + sol.u_pred @ d.Mu.T
    tight = d.margins.tightening(sol.phi)
    keep = np.ones_like(nom, dtype=bool)
    keep[0, ~np.any(d.Mu != 0, axis=1)] = False  # pure state rows at k = 0: the measured state
    return ((nom + tight - d.o) / np.maximum(np.abs(d.o), 1e-12))[keep]
