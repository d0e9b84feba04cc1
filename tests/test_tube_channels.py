"""The per-channel tube (issue #11 item 2): margins for D_k = diag(delta_k), |delta_i| <= 1.

``margin_data(..., channels="box")`` bounds the error term of every row by propagating the
error channel by channel (``gcmpc_fmu/gcmpc/margins.py``, "Per-channel tube"). Soundness: on
random systems (printed seeds, uncertainty 10-40 % of ||F||) the bound is never below the TRUE
worst case, which is the maximum over the box VERTEX sequences: the row's error term at step k
is multilinear in the entries of delta_0 .. delta_{k-1} and of the additive box's t_j (each
enters every product at most once: w_j = delta_j * q_j with q_j a function of the earlier
entries only), so its maximum over the box is attained at a vertex; the cost correction's norm
is convex in each entry with the others fixed, so its maximum is at a vertex too. The
enumeration covers every vertex sequence (2^((q + p) k) of them).

Tightness: the box bound is never above the block bound (per row the smaller pair is kept) and
strictly below it where the channels are not coupled as a full block assumes: a channel that
the error cannot feed (the vehicle's rear-force offset channel, on the constant state), and the
slalom design's rear-slip rows at the tail of the horizon.

Every case prints its seed; the draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np
import pytest
from _adversary import scaled_channels
from test_tube_error_gain import _BOX, _vehicle_design

from gcmpc_fmu.gcmpc.margins import margin_data
from gcmpc_fmu.schedule import (
    DesignSpec,
    build_schedule,
    finish_design,
    rederive_schedule,
)


def _random_case(seed: int, n: int, m: int, q: int, p: int, N: int, ratio: float,
                 offset_channel: bool = False):
    """A random uncertain system with a random nominal gain K, error gain Kt, cost factor Lbar,
    rows (Mx, Mu) and additive box W_box (p columns; W = sqrt(p) W_box contains it).
    ``offset_channel``: the last state is a constant (x_n = 1, untouched by the dynamics, by
    H and by W) and the last channel reads only it (the vehicle's rear-force offset)."""
    rng = np.random.default_rng(seed)
    F = rng.standard_normal((n, n))
    F *= 1.05 / max(abs(np.linalg.eigvals(F)))
    G = rng.standard_normal((n, m))
    H, Ex, Eu = scaled_channels(rng, F, G, q, ratio)
    W_box = 0.05 * rng.standard_normal((n, p)) if p else None
    if offset_channel:
        F[-1, :], F[:, -1] = 0.0, 0.3 * rng.standard_normal(n)
        F[-1, -1] = 1.0
        G[-1], H[-1] = 0.0, 0.0
        Ex[-1, :], Eu[-1] = 0.0, 0.0
        Ex[-1, -1] = ratio
        if W_box is not None:
            W_box[-1] = 0.0
    K = 0.3 * rng.standard_normal((N, m, n))
    Kt = 0.6 * K + 0.2 * rng.standard_normal((N, m, n))
    Lbar = np.stack([np.linalg.cholesky(np.eye(m) + 0.1 * a @ a.T)
                     for a in rng.standard_normal((N, m, m))])
    nr = 4
    Mx = rng.standard_normal((nr, n))
    Mu = rng.standard_normal((nr, m))
    if offset_channel:
        Mx[:, -1] = 0.0
    x0 = rng.standard_normal(n)
    if offset_channel:
        x0[-1] = 1.0
    v = 0.5 * rng.standard_normal((N, m))
    return dict(F=F, G=G, H=H, Ex=Ex, Eu=Eu, W_box=W_box, K=K, Kt=Kt, Lbar=Lbar, Mx=Mx, Mu=Mu,
                x0=x0, v=v)


def _margins(c: dict, channels: str):
    W_box = c["W_box"]
    W = None if W_box is None else math.sqrt(W_box.shape[1]) * W_box
    return margin_data(c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["K"], c["Lbar"], c["Mx"],
                       c["Mu"], 1.0, W, Kt=c["Kt"], channels=channels,
                       W_box=W_box if channels == "box" else None)


def _nominal_phi(c: dict) -> np.ndarray:
    """phi_k = ||(Ex - Eu K_k) z_k + Eu v_k||_2 along the nominal z (u = -K z + v)."""
    z = c["x0"].copy()
    N = c["K"].shape[0]
    phi = np.zeros(N)
    for k in range(N):
        u = -c["K"][k] @ z + c["v"][k]
        phi[k] = np.linalg.norm(c["Ex"] @ z + c["Eu"] @ u)
        z = c["F"] @ z + c["G"] @ u
    return phi


def _vertex_worst(c: dict) -> tuple[np.ndarray, np.ndarray]:
    """Over every vertex sequence (delta_j, t_j) in {-1, 1}^(q + p), j < N - 1, simulated on the
    true system under u = -K z + v - Kt e: the largest error term of every row at every step
    (N, nr) and the largest ||Lbar_k' (K_k - Kt_k) e_k||_2 with t = 0 (N,)."""
    F, G, H, Ex, Eu, Wb = c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["W_box"]
    K, Kt, Lbar, Mx, Mu = c["K"], c["Kt"], c["Lbar"], c["Mx"], c["Mu"]
    N, q = K.shape[0], H.shape[1]
    p = 0 if Wb is None else Wb.shape[1]
    worst = np.full((N, Mx.shape[0]), -np.inf)
    cost = np.zeros(N)
    for with_t in (True, False):
        pp = p if with_t else 0
        verts = np.array(list(itertools.product((-1.0, 1.0), repeat=(q + pp) * (N - 1))))
        seq = verts.reshape(len(verts), N - 1, q + pp)
        S = len(verts)
        x = np.tile(c["x0"], (S, 1))
        z = c["x0"].copy()
        for k in range(N):
            un = -K[k] @ z + c["v"][k]
            e = x - z
            u = un[None, :] - e @ Kt[k].T
            if with_t:
                worst[k] = np.maximum(worst[k], np.max(e @ (Mx - Mu @ Kt[k]).T, axis=0))
            else:
                cost[k] = np.max(np.linalg.norm(e @ ((K[k] - Kt[k]).T @ Lbar[k]), axis=1))
            if k == N - 1:
                break
            y = x @ Ex.T + u @ Eu.T
            x = x @ F.T + u @ G.T + (seq[:, k, :q] * y) @ H.T
            if pp:
                x = x + seq[:, k, q:] @ Wb.T
            z = F @ z + G @ un
        del x
    return worst, cost


CASES = [  # seed, n, m, q, p, N, ratio, offset channel
    (401, 3, 1, 2, 1, 4, 0.40, False),
    (402, 2, 1, 2, 0, 5, 0.30, False),
    (403, 4, 2, 3, 1, 3, 0.25, False),
    (404, 3, 1, 2, 2, 4, 0.10, False),
    (405, 4, 1, 3, 1, 4, 0.35, True),
    (406, 3, 2, 2, 1, 4, 0.40, True),
]


@pytest.mark.parametrize(("seed", "n", "m", "q", "p", "N", "ratio", "offset"), CASES)
def test_box_margins_are_never_below_the_vertex_worst_case(seed, n, m, q, p, N, ratio, offset):
    print(f"seed={seed} n={n} m={m} q={q} p={p} N={N} ratio={ratio} offset={offset}")
    c = _random_case(seed, n, m, q, p, N, ratio, offset)
    phi = _nominal_phi(c)
    box = _margins(c, "box")
    blk = _margins(c, "block")
    worst, cost_worst = _vertex_worst(c)
    t_box, t_blk = box.tightening(phi), blk.tightening(phi)
    k = np.arange(1, N)
    assert np.all(worst[k] <= t_box[k] * (1 + 1e-9) + 1e-12), (worst, t_box)
    assert np.all(cost_worst <= box.cost_coef @ phi * (1 + 1e-9) + 1e-12)
    # the block bound is sound here too (the box lies inside the ball): the reference
    assert np.all(worst[k] <= t_blk[k] * (1 + 1e-9) + 1e-12)
    assert np.all(box.coef @ np.ones(N) + box.const <= blk.coef @ np.ones(N) + blk.const + 1e-12)
    assert np.all(box.cost_coef @ np.ones(N) <= blk.cost_coef @ np.ones(N) + 1e-12)
    # the block's record of ||w_k|| (what the terminal rows read) is unchanged
    for f in ("rho", "Cphi", "w_const"):
        np.testing.assert_array_equal(getattr(box, f), getattr(blk, f))
    ratio_box = worst[k].max(axis=0) / t_box[k].max(axis=0)
    ratio_blk = worst[k].max(axis=0) / t_blk[k].max(axis=0)
    print(f"  worst / bound per row: box {ratio_box.round(3)}, block {ratio_blk.round(3)}; "
          f"rows on the box bound {int(np.sum(t_box[k] < t_blk[k] - 1e-12))} of {worst[k].size}")


@pytest.mark.parametrize("offset", [False, True])
def test_box_margins_are_tighter_than_the_block_at_the_tail(offset):
    """On 20 random systems (seeds 405-424, q = 3 channels, N = 6, 35 % uncertainty) the box
    bound of the last step's rows, summed at phi = 1, is below the block bound on every seed
    and by more than 10 % on the median one; with a channel the error cannot feed (the offset
    channel on the constant state) by more than 15 % on the median one."""
    ratios = []
    for seed in range(405, 425):
        c = _random_case(seed, 4, 1, 3, 1, 6, 0.35, offset_channel=offset)
        box, blk = _margins(c, "box"), _margins(c, "block")
        ones = np.ones(6)
        ratios.append(box.tightening(ones)[-1].sum() / blk.tightening(ones)[-1].sum())
    r = np.array(ratios)
    print(f"offset={offset} seeds 405-424: tail box / block {r.round(3)}")
    assert np.all(r < 1.0)
    assert np.median(r) < (0.85 if offset else 0.9)


@functools.lru_cache(maxsize=4)
def _library_design(vx: float, alpha_deg: float):
    """The slalom box's system and library design (make_design) at (vx, alpha_hat_r)."""
    return _vehicle_design(vx, alpha_deg, "theta")


def _vehicle(vx: float, alpha_deg: float, **fields):
    """The design of DesignSpec(box=_BOX, **fields): the library design with the margin
    fields applied (finish_design, what compute_design does; rederive test below)."""
    sysm, d0 = _library_design(vx, alpha_deg)
    return sysm, finish_design(DesignSpec(box=_BOX, **fields), sysm, d0)


@pytest.mark.parametrize(("vx", "alpha_deg"), [(22.0, 2.0), (12.0, -2.0)])
def test_box_tube_narrows_the_slalom_designs_rear_slip_tail(vx, alpha_deg):
    """The slalom's box: the per-channel tube (DesignSpec tube_channels="box") of the rear-slip
    rows at k = N-1 (where the block tube was as wide as the bound) is narrower than the block
    one, with the library's theta (by > 5 %) and with the tube error gain (by > 15 %); the
    nominal design is the same."""
    ones = None
    tails = {}
    for eg in ("theta", "tube"):
        _s, d_blk = _vehicle(vx, alpha_deg, error_gain=eg)
        _s, d_box = _vehicle(vx, alpha_deg, error_gain=eg, tube_channels="box")
        for f in ("K", "P", "Rbar"):
            np.testing.assert_array_equal(getattr(d_box, f), getattr(d_blk, f))
        assert d_box.margins.channels == "box" and d_blk.margins.channels == "block"
        ones = np.ones(d_blk.N)
        o = np.abs(d_blk.o)
        t_blk = d_blk.margins.tightening(ones) / o
        t_box = d_box.margins.tightening(ones) / o
        tails[eg] = (t_blk[-1, :2], t_box[-1, :2])
        print(f"vx={vx} alpha={alpha_deg} error_gain={eg}: theta {d_blk.margins.theta:.2f} -> "
              f"{d_box.margins.theta:.2f}; rear-slip rows at k = N-1 / bound "
              f"{t_blk[-1, :2].round(3)} -> {t_box[-1, :2].round(3)}; widest row "
              f"{t_blk.max():.3f} -> {t_box.max():.3f}")
    assert np.all(tails["theta"][1] < 0.95 * tails["theta"][0])
    assert np.all(tails["tube"][1] < 0.85 * tails["tube"][0])


@pytest.mark.parametrize(("vx", "alpha_deg", "seed"), [(22.0, 2.0, 13)])
def test_box_tube_margins_bound_the_vehicles_box_worst_case(vx, alpha_deg, seed):
    """The box tube design's margins of the rear-slip and yaw-rate rows at k = 1 and N-1 are at
    least the worst error term found over box vertex sequences of the tire channels and the
    additive box (coordinate ascent from random starts, :mod:`test_tube_error_gain`)."""
    from test_tube_error_gain import check_vehicle_margins_bound_the_box_worst

    print(f"seed={seed} vx={vx} alpha={alpha_deg}")
    rng = np.random.default_rng(seed)
    sysm, d = _vehicle(vx, alpha_deg, error_gain="tube", tube_channels="box")
    check_vehicle_margins_bound_the_box_worst(sysm, d, rng)


def test_rederived_schedule_is_the_built_one_and_the_field_keys_the_cache():
    """``rederive_schedule`` (the measurement tool of ``testbench.slack_use --base-schedule``)
    gives the designs ``build_schedule`` computes for the new margin fields, and
    ``tube_channels`` enters the cache key (its default keeps the key of a spec without it)."""
    base_spec = DesignSpec(box=_BOX, horizon=6, vx_grid=(22.0,), alpha_grid_deg=(2.0,))
    spec = dataclasses.replace(base_spec, tube_channels="box", error_gain="tube",
                               rear_slip_steps=4)
    assert spec.key() != base_spec.key()
    assert dataclasses.replace(spec, tube_channels="block").key() != spec.key()
    derived = rederive_schedule(build_schedule(base_spec), spec)
    built = build_schedule(spec)
    assert derived.spec == built.spec == spec
    for r0, r1 in zip(derived.points, built.points, strict=True):
        for a, b in zip(r0, r1, strict=True):
            assert (a.design is None) == (b.design is None)
            if a.design is None:
                continue
            np.testing.assert_array_equal(a.design.row_steps, b.design.row_steps)
            assert a.design.margins.channels == b.design.margins.channels == "box"
            for f in ("coef", "const", "cost_coef"):
                np.testing.assert_allclose(getattr(a.design.margins, f),
                                           getattr(b.design.margins, f), rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="outside MARGIN_FIELDS"):
        rederive_schedule(built, dataclasses.replace(spec, horizon=5))
    with pytest.raises(ValueError, match="tube_channels"):
        DesignSpec(tube_channels="diagonal")


def test_an_additive_box_without_its_ball_is_refused():
    """W_box without the ball W that contains it is refused: the block pair would then bound
    no additive channel, and the per-row minimum of the pairs could drop the box's part."""
    seed = 7
    print(f"seed={seed}")
    c = _random_case(seed, 3, 1, 2, 2, 4, 0.2)
    assert c["W_box"] is not None
    with pytest.raises(ValueError, match="W_box needs the ball W"):
        margin_data(c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["K"], c["Lbar"], c["Mx"],
                    c["Mu"], 1.0, None, Kt=c["Kt"], channels="box", W_box=c["W_box"])
    with pytest.raises(ValueError, match="W_box needs the ball W"):
        margin_data(c["F"], c["G"], c["H"], c["Ex"], c["Eu"], c["K"], c["Lbar"], c["Mx"],
                    c["Mu"], 1.0, 0.0 * c["W_box"], Kt=c["Kt"], channels="box",
                    W_box=c["W_box"])
