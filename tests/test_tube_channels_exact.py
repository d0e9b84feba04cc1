"""The per-channel ("box") tube's equalities (issue #11 item 6: tests that catch a broken bound).

``tests/test_tube_channels.py`` checks that the box margins are sound (never below the vertex
worst case) and never above the block. A box bound that is too LARGE passes both, and the
per-row choice of the smaller pair hides it wherever the block is the smaller one. These tests
pin the box margins to values a correct bound must equal, each from an independent
computation, never from the implementation's numbers:

* k = 1 is exact: the row's error term at step 1 is (Mx_i - Mu_i Kt_1)(H w_0 + W_box t_0) with
  w_0 = delta_0 * q_0, |delta_0| <= 1, |t_0| <= 1 and q_0 any vector of norm phi_0 (the
  margin is for every nominal trajectory with that phi); its maximum, enumerated over the
  vertices of delta_0 and t_0 (for each vertex the maximum over q_0 is a vector norm), is
  attained and must equal the margin.
* Decoupled channels: a system made of independent scalar subsystems, state s with its own
  channel perm[s] (diagonal F, G, gains K, Kt and additive box; H, Ex, Eu permuted diagonals;
  a lower-triangular cost factor Lbar, so a unit error of state s alone costs Lbar' e_s). The
  per-channel bound of a row m' e (m_s = (Mx_i - Mu_i Kt_k)_s) is then assembled from the
  scalar subsystems' own margins (one channel: box and block coincide, which is checked too,
  and the block margins are checked exact by ``tests/test_gcmpc_exact_bounds.py``):
  coef[k, i, m] = ||(|m_s| coef_s[k, m])_s||_2, const[k, i] = sum_s |m_s| const_s[k],
  cost[k, m] = ||(cost_s[k, m])_s||_2, and per row the result is this pair or the block's,
  whichever is smaller at phi = 1 (the case is built so that the box pair is strictly smaller
  on most rows and on some steps of the cost).
* ``channels`` is compared by value ("box" built at run time), W_box with "block" refused.
* The additive ball (``W`` without ``W_box``) is a set that a rotation of W's columns does not
  change: its margins must not change either, and they bound the vertex worst case of any box
  inside the ball.

Every case prints its seed; the draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_tube_channels import CASES, _margins, _nominal_phi, _random_case, _vertex_worst

from gcmpc_fmu.gcmpc.margins import margin_data


@pytest.mark.parametrize(("seed", "n", "m", "q", "p", "N", "ratio", "offset"), CASES)
def test_box_margins_at_step_1_are_the_attained_worst_case(seed, n, m, q, p, N, ratio, offset):
    print(f"seed={seed} n={n} m={m} q={q} p={p} N={N} ratio={ratio} offset={offset}")
    c = _random_case(seed, n, m, q, p, N, ratio, offset)
    box = _margins(c, "box")
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.5, 2.0, N)  # any phi: the step-1 margin reads phi_0 only
    rows = c["Mx"] - c["Mu"] @ c["Kt"][1]  # e_0 = 0: e_1 = H w_0 + W_box t_0
    Wb = c["W_box"] if c["W_box"] is not None else np.zeros((n, 0))
    worst = np.full(rows.shape[0], -np.inf)
    for s in itertools.product((-1.0, 1.0), repeat=q):
        for t in itertools.product((-1.0, 1.0), repeat=Wb.shape[1]):
            # max over ||q_0|| = phi_0 of rows H diag(s) q_0 + rows W_box t
            val = np.linalg.norm(rows @ c["H"] * np.array(s), axis=1) * phi[0] + rows @ Wb @ t
            worst = np.maximum(worst, val)
    margin = box.tightening(phi)[1]
    print(f"  step 1: worst {worst.round(5)}, margin {margin.round(5)}")
    np.testing.assert_allclose(margin, worst, rtol=1e-9, atol=1e-12)


def _decoupled_case(seed: int, n: int, N: int, gain: str, h_zero: bool = False):
    """n independent scalar subsystems x_s+ = F_s x_s + G_s u_s + H_s w_l + Wb_s t_s with
    w_l = delta_l (Ex_l x_s + Eu_l u_s), channel l = perm[s] (a random permutation: channels
    and states are numbered differently, so a row norm taken for a column norm shows),
    diagonal gains, a lower-triangular cost factor; rows: the n states and three random
    mixes of states and inputs. ``gain``: "given" (Kt given) or "theta" (Kt = theta K);
    ``h_zero``: no multiplicative part (H = 0: the additive box alone)."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    P = np.eye(n)[:, perm]  # P[l, s] = 1 for l = perm[s]: channel l reads / feeds state s
    F = np.diag(rng.uniform(0.6, 1.05, n) * rng.choice((-1.0, 1.0), n))
    G = np.diag(rng.uniform(0.5, 1.5, n))
    H = P.T * rng.uniform(0.5, 1.5, n) * (0.0 if h_zero else 1.0)
    # the channels' strengths differ (the block bound couples them at the strongest one): the
    # first state's channel feeds back weakly, and it carries most of the cost correction
    ex = np.r_[rng.uniform(0.02, 0.1), rng.uniform(0.3, 0.5, n - 1)]  # per state
    Ex = P * ex[None, :]
    Eu = P * rng.uniform(0.0, 0.2, n)[None, :]
    Wb = np.diag(rng.uniform(0.01, 0.1, n))
    K = np.stack([np.diag(0.3 * rng.standard_normal(n)) for _ in range(N)])
    theta = 0.4
    Kt = (0.5 * K + np.stack([np.diag(0.2 * rng.standard_normal(n)) for _ in range(N)])
          if gain == "given" else theta * K)
    # a lower-triangular cost factor (Rbar = Lbar Lbar'): the correction of a unit error of
    # state s alone is Lbar' e_s, row s of Lbar, whose norm the scalar subsystem takes
    Lbar = np.stack([np.diag(np.r_[rng.uniform(1.0, 2.0), rng.uniform(0.05, 0.2, n - 1)])
                     + np.tril(0.3 * rng.standard_normal((n, n)), -1) for _ in range(N)])
    Mx = np.vstack([np.eye(n), rng.standard_normal((3, n))])
    Mu = np.vstack([np.zeros((n, n)), rng.standard_normal((3, n))])
    return dict(F=F, G=G, H=H, Ex=Ex, Eu=Eu, W_box=Wb, K=K, Kt=Kt, Lbar=Lbar, Mx=Mx, Mu=Mu,
                theta=theta, given=gain == "given", perm=perm)


def _md(c: dict, channels: str, s: int | None = None):
    """margin_data of the case, or (``s``) of its scalar subsystem of state s (its channel
    perm[s], its one row: the state, its cost factor ||Lbar' e_s||); W = sqrt(p) W_box
    contains the box."""
    if s is None:
        F, G, H, Ex, Eu, Wb = (c[f] for f in ("F", "G", "H", "Ex", "Eu", "W_box"))
        K, Lbar, Kt, Mx, Mu = c["K"], c["Lbar"], c["Kt"], c["Mx"], c["Mu"]
    else:
        st, ch = [s], [c["perm"][s]]
        F, G, Wb = (c[f][np.ix_(st, st)] for f in ("F", "G", "W_box"))
        H = c["H"][np.ix_(st, ch)]
        Ex, Eu = c["Ex"][np.ix_(ch, st)], c["Eu"][np.ix_(ch, st)]
        K, Kt = (c[f][:, s:s + 1, s:s + 1] for f in ("K", "Kt"))
        Lbar = np.linalg.norm(c["Lbar"][:, s, :], axis=-1)[:, None, None]
        Mx, Mu = np.eye(1), np.zeros((1, 1))
    W = math.sqrt(Wb.shape[1]) * Wb
    return margin_data(F, G, H, Ex, Eu, K, Lbar, Mx, Mu, c["theta"], W,
                       Kt=Kt if c["given"] else None, channels=channels,
                       W_box=Wb if channels == "box" else None)


@pytest.mark.parametrize(("seed", "gain", "h_zero"), [
    (501, "given", False), (502, "given", False), (503, "theta", False), (504, "theta", False),
    (505, "given", True)])
def test_decoupled_channels_give_the_scalar_subsystems_margins(seed, gain, h_zero):
    n, N = 3, 5
    print(f"seed={seed} n={n} N={N} gain={gain} h_zero={h_zero}")
    c = _decoupled_case(seed, n, N, gain, h_zero)
    print(f"  channel of each state: {c['perm']}")
    box, blk = _md(c, "box"), _md(c, "block")
    sub = [_md(c, "block", s) for s in range(n)]
    # one channel: the box |delta| <= 1 is the block ||D|| <= 1, its box of W the ball
    for s in range(n):
        one = _md(c, "box", s)
        for f in ("coef", "const", "cost_coef"):
            np.testing.assert_allclose(getattr(one, f), getattr(sub[s], f), rtol=1e-9,
                                       atol=1e-13)
    sub_coef = np.stack([d.coef[:, 0, :] for d in sub], axis=-1)  # (N, N, n): [k, m, s]
    sub_const = np.stack([d.const[:, 0] for d in sub], axis=-1)  # (N, n)
    sub_cost = np.stack([d.cost_coef for d in sub], axis=-1)  # (N, N, n)
    Kt = c["Kt"] if c["given"] else c["theta"] * c["K"]
    me = np.abs(c["Mx"][None] - c["Mu"][None] @ Kt)  # (N, nr, n): |m_l| of row i at step k
    coef = np.linalg.norm(me[:, :, None, :] * sub_coef[:, None], axis=-1)
    const = np.einsum("kil,kl->ki", me, sub_const)
    cost = np.linalg.norm(sub_cost, axis=-1)
    ones = np.ones(N)
    s_box, s_blk = coef @ ones + const, blk.coef @ ones + blk.const
    tie = np.abs(s_box - s_blk) <= 1e-9 * np.maximum(s_blk, 1e-12)
    use = s_box < s_blk
    exp_coef = np.where(use[:, :, None], coef, blk.coef)
    exp_const = np.where(use, const, blk.const)
    k = ~tie
    np.testing.assert_allclose(box.coef[k], exp_coef[k], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(box.const[k], exp_const[k], rtol=1e-9, atol=1e-13)
    # at a tie either pair: the same tightening at phi = 1
    np.testing.assert_allclose(box.coef @ ones + box.const, np.minimum(s_box, s_blk),
                               rtol=1e-9, atol=1e-13)
    c_box, c_blk = cost @ ones, blk.cost_coef @ ones
    ctie = np.abs(c_box - c_blk) <= 1e-9 * np.maximum(c_blk, 1e-12)
    exp_cost = np.where((c_box < c_blk)[:, None], cost, blk.cost_coef)
    np.testing.assert_allclose(box.cost_coef[~ctie], exp_cost[~ctie], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(box.cost_coef @ ones, np.minimum(c_box, c_blk), rtol=1e-9,
                               atol=1e-13)
    print(f"  rows on the box pair: {int(np.sum(use & k))} of {use.size}; cost steps on the "
          f"box: {int(np.sum((c_box < c_blk) & ~ctie))} of {N}")
    # the case has teeth: the box pair is strictly the smaller one on many rows (the block
    # bound couples the channels at the strongest one), and on the cost where it has one
    assert np.sum(use & k) >= 5
    if not h_zero:
        assert np.sum((c_box < c_blk) & ~ctie) >= 1


@pytest.mark.parametrize("seed", [405, 406, 410])
def test_ball_margins_do_not_see_a_rotation_of_the_ball(seed):
    """W without W_box: the additive channel is the ball {W d : ||d|| <= 1}, the same set for
    W Q (Q orthogonal), so the box tube's margins must be the same; they bound the vertex
    worst case of the box W_box inside the ball, and are strictly below the block on some
    rows (the case has the offset channel the error cannot feed)."""
    print(f"seed={seed}")
    c = _random_case(seed, 4, 1, 3, 2, 4, 0.35, offset_channel=True)
    W = math.sqrt(2) * c["W_box"]
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((2, 2)))

    def md(Wd, channels):
        return margin_data(c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["K"], c["Lbar"],
                           c["Mx"], c["Mu"], 1.0, Wd, Kt=c["Kt"], channels=channels)

    a, b, blk = md(W, "box"), md(W @ Q, "box"), md(W, "block")
    for f in ("coef", "const", "cost_coef"):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-9, atol=1e-13)
    phi = _nominal_phi(c)
    worst, cost_worst = _vertex_worst(c)
    k = np.arange(1, 4)
    assert np.all(worst[k] <= a.tightening(phi)[k] * (1 + 1e-9) + 1e-12)
    assert np.all(cost_worst <= a.cost_coef @ phi * (1 + 1e-9) + 1e-12)
    ones = np.ones(4)
    strict = a.tightening(ones) < blk.tightening(ones) * (1 - 1e-6)
    print(f"  rows strictly below the block: {int(strict.sum())} of {strict.size}")
    assert strict.sum() >= 2


def test_the_channels_argument_is_compared_by_value():
    """``channels`` is a value: a "box" built at run time (a spec read from a file) is the
    literal's, with or without W_box; and W_box with "block" is refused by name."""
    seed = 404
    print(f"seed={seed}")
    c = _random_case(seed, 3, 1, 2, 2, 4, 0.1)
    Wb = c["W_box"]
    W = math.sqrt(Wb.shape[1]) * Wb
    args = (c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["K"], c["Lbar"], c["Mx"], c["Mu"], 1.0,
            W)
    runtime = "".join(("bo", "x"))  # equal to "box", another str object
    for W_box in (Wb, None):
        lit = margin_data(*args, Kt=c["Kt"], channels="box", W_box=W_box)
        run = margin_data(*args, Kt=c["Kt"], channels=runtime, W_box=W_box)
        assert run.channels == "box"
        for f in ("coef", "const", "cost_coef"):
            np.testing.assert_array_equal(getattr(run, f), getattr(lit, f))
    with pytest.raises(ValueError, match="W_box is the additive box"):
        margin_data(*args, Kt=c["Kt"], channels="block", W_box=Wb)
