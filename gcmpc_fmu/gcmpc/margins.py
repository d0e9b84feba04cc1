"""Robustness margins (constraint tightening) for one consistent error-feedback gain.

The error gain is Kt_k = theta K_k (``theta``), or any given sequence Kt_k (``Kt``); with a
given Kt the cost correction below uses K_k - Kt_k in place of (1 - theta) K_k.

Split the true state x_k = z_k + e_k into the nominal prediction z and the error e:

    z_{k+1} = (F - G K_k) z_k + G v_k,  z_0 = x_0
    u_k     = -K_k z_k + v_k - Kt_k e_k,  Kt_k = theta K_k
    e_{k+1} = (F - G Kt_k) e_k + H w_k,  e_0 = 0,  ||w_k|| <= ||Ex x_k + Eu u_k||

so e_k = sum_{j<k} Phi_e(k, j+1) H w_j with Phi_e(k, j+1) = Ae_{k-1} ... Ae_{j+1}, Ae = F - G Kt.
Since Ex x_k + Eu u_k = (Ex - Eu K_k) z_k + Eu v_k + (Ex - Eu Kt_k) e_k,

    ||w_k|| <= phi_k + sum_{j<k} rho(k, j) ||w_j||,
    rho(k, j) = ||(Ex - Eu Kt_k) Phi_e(k, j+1) H||_2
    phi_k    = ||(Ex - Eu K_k) z_k + Eu v_k||_2

and by induction ||w_k|| <= phibar_k with phibar = (I - rho)^-1 phi =: Cphi phi (rho strictly lower
triangular, so Cphi is lower triangular with nonnegative entries). Row i at step k reads

    Mx_i x_k + Mu_i u_k = (Mx_i - Mu_i K_k) z_k + Mu_i v_k + (Mx_i - Mu_i Kt_k) e_k

and the worst case of the last term over the 2-norm balls of the w_j is at most
sum_j ||(Mx_i - Mu_i Kt_k) Phi_e(k, j+1) H||_2 phibar_j = (Gam Cphi)[k, i, :] @ phi.

Additive channel (x+ = ... + W d_k, ||d_k|| <= 1): the error gains e_{k+1} = Ae_k e_k + H w_k
+ W d_k, so e_k also holds sum_{j<k} Phi_e(k, j+1) W d_j. Its part of Ex x_k + Eu u_k is bounded
by the constant c_k = sum_{j<k} ||(Ex - Eu Kt_k) Phi_e(k, j+1) W||_2, so

    ||w_k|| <= phi_k + c_k + sum_{j<k} rho(k, j) ||w_j||   =>   ||w_k|| <= (Cphi (phi + c))_k,

and row i at step k gains sum_{j<k} ||(Mx_i - Mu_i Kt_k) Phi_e(k, j+1) W||_2 (the d_j are
independent unit balls: each term is the exact worst case of its own d_j). The tightening is

    coef[k, i, :] @ phi + const[k, i],
    const[k, i] = (Gam Cphi c)[k, i] + sum_{j<k} ||(Mx_i - Mu_i Kt_k) Phi_e(k, j+1) W||_2.

All coefficients are computed once per design.

Per-channel tube (``channels="box"``): when D_k = diag(delta_k) with |delta_{k,l}| <= 1 (each
channel l of w on its own, the vehicle's tire channels) the bound above still holds (the box
lies inside the ball), but a tighter one follows from the channels. With q_k = Ex x_k + Eu u_k
and w_{k,l} = delta_{k,l} q_{k,l}, elementwise |w_k| <= |q_k| <= |qn_k| + |qe_k| where
qn_k = (Ex - Eu K_k) z_k + Eu v_k (phi_k = ||qn_k||_2) and qe_k = sum_{j<k} R(k, j) w_j
(+ the additive part), R(k, j) = (Ex - Eu Kt_k) Phi_e(k, j+1) H (q x q). So, elementwise,

    |w_k| <= b_k,   b_k = |qn_k| + cw_k + sum_{j<k} |R(k, j)| b_j,   i.e. b = C (|qn| + cw),
    C = (I - |R|)^-1 (block lower triangular, nonnegative: the abs values, channel by channel),

cw_k[l] = sum_{j<k} ||[(Ex - Eu Kt_k) Phi_e(k, j+1) W]_l||_2 (``W_box``: the 1-norm of that
row of ... W_box, whose columns are independent |t| <= 1). Row i at step k: with
a(k, i, j) = (Mx_i - Mu_i Kt_k) Phi_e(k, j+1) H, the error term is at most
sum_j |a(k, i, j)|' b_j = sum_m c(k, i, m)' (|qn_m| + cw_m), c(k, i, m) = sum_j C[j, m]'
|a(k, i, j)| >= 0, and by Cauchy-Schwarz c' |qn_m| <= ||c||_2 phi_m, so

    coef_box[k, i, m] = ||c(k, i, m)||_2,
    const_box[k, i] = sum_m c(k, i, m)' cw_m + sum_{j<k} ||(Mx_i - Mu_i Kt_k) Phi_e W||_2
                      (W_box: the 1-norm of (Mx_i - Mu_i Kt_k) Phi_e W_box).

Each is a valid bound for every phi, so per (k, i) the row keeps whichever of the block and box
coefficient pairs is smaller at phi = 1 per step (a whole pair, never a mix), and the cost
correction per k likewise (its box form: ||sum_j B_j w_j||_2 <= sum_m ||sum_j C[j, m]'
colnorm(B_j)||_2 phi_m, B_j = Lbar_k' (K_k - Kt_k) Phi_e(k, j+1) H, d = 0). rho, Cphi and
w_const stay the block's (the terminal rows read them; they are valid bounds on ||w_k||_2).
The online problem is unchanged (phi_k is the same scalar per step): only the data differ.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

__all__ = ["CHANNELS", "MarginData", "choose_theta", "margin_data"]

CHANNELS = ("block", "box")  # margin_data(channels=): D a full block, or diagonal per channel


@dataclass
class MarginData:
    """Margin coefficients for error gain Kt_k = theta K_k.

    rho (N, N): rho[k, j], j < k.   Cphi (N, N): phibar = Cphi @ phi.
    coef (N, nr, N): tightening of row i at step k = coef[k, i, :] @ phi + const[k, i] (user
    units of the row). const (N, nr): the additive channel's constant part (0 without W).
    w_const (N,): c, the additive channel's constant in the bound of ||w_k||, so that
    ||w_k|| <= (Cphi @ (phi + w_const))_k. cost_coef (N, N): ||Lbar_k' (1 - theta) K_k e_k|| <=
    cost_coef[k] @ phi (extra offset; with d = 0: the cost bound is for d = 0, docs/gcmpc.md).
    (``const`` / ``w_const`` None on a record pickled before the additive channel: zero.)
    ``Kt`` (N, m, n): the error gains when they were given (None: theta K).
    ``channels``: "block" (||D||_2 <= 1) or "box" (D diagonal, |delta_i| <= 1: coef, const and
    cost_coef per (k, i) the smaller of the block and per-channel bounds; rho, Cphi, w_const
    the block's).
    """

    theta: float
    rho: np.ndarray
    Cphi: np.ndarray
    coef: np.ndarray
    cost_coef: np.ndarray
    const: np.ndarray | None = None
    w_const: np.ndarray | None = None
    Kt: np.ndarray | None = None
    channels: str = "block"

    def const_or_zero(self) -> np.ndarray:
        """The constant tightening (N, nr), zeros when there is none."""
        if self.const is None:
            return np.zeros(self.coef.shape[:2])
        return self.const

    def tightening(self, phi: np.ndarray) -> np.ndarray:
        """The tightening (N, nr) of every row at every step for the disturbance bounds phi (N,):
        coef @ phi + const."""
        return self.coef @ np.asarray(phi, dtype=float) + self.const_or_zero()


def margin_data(
    F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
    K: np.ndarray, Lbar: np.ndarray, Mx: np.ndarray, Mu: np.ndarray, theta: float,
    W: np.ndarray | None = None, Kt: np.ndarray | None = None, channels: str = "block",
    W_box: np.ndarray | None = None,
) -> MarginData:
    """Margin coefficients; ``Lbar[k]`` is the Cholesky factor of Rbar_k (Rbar = L L');
    ``W`` (n, p) the additive channel (None: none); ``Kt`` (N, m, n) the error gains (None:
    theta K; given, ``theta`` is only recorded). ``channels="box"``: D_k is diagonal with
    |delta_i| <= 1 (module docstring, per-channel tube); ``W_box`` (n, p'), only with "box":
    the additive channel as W_box t with |t_j| <= 1 independently (a box whose ball W must
    contain: W_box t in {W d : ||d||_2 <= 1}, the caller's claim; None: the ball of W)."""
    if channels not in CHANNELS:
        raise ValueError(f"channels must be one of {CHANNELS}, got {channels!r}")
    if W_box is not None and channels != "box":
        raise ValueError('W_box is the additive box of channels="box" only')
    if W_box is not None and (W is None or not np.any(W)):
        # the block pair would bound no additive channel while the box pair bounds W_box:
        # the per-row minimum of the two could drop it
        raise ValueError("W_box needs the ball W that contains it (W is None or zero)")
    N = K.shape[0]
    nr = Mx.shape[0]
    given = Kt is not None
    Kt = np.asarray(Kt, dtype=float) if given else theta * K
    if Kt.shape != K.shape:
        raise ValueError(f"Kt has shape {Kt.shape}, expected {K.shape} (that of K)")
    mult = H.shape[1] > 0 and bool(np.any(H)) and bool(np.any(Ex) or np.any(Eu))
    add = W is not None and W.size > 0 and bool(np.any(W))
    z = np.zeros((N, N))
    if not mult and not add:
        return MarginData(theta=float(theta), rho=z, Cphi=np.eye(N), coef=np.zeros((N, nr, N)),
                          cost_coef=z.copy(), const=np.zeros((N, nr)), w_const=np.zeros(N),
                          Kt=Kt if given else None)
    Ae = F[None] - G[None] @ Kt  # (N, n, n): Ae_k = F - G Kt_k
    Ee = Ex[None] - Eu[None] @ Kt  # (N, q, n): Ex - Eu Kt_k
    Me = Mx[None] - Mu[None] @ Kt  # (N, nr, n): Mx - Mu Kt_k
    low = np.tril(np.ones((N, N), dtype=bool), -1)  # (k, j) with j < k
    rho = np.zeros((N, N))
    Gam = np.zeros((N, nr, N))
    cc = np.zeros((N, N))
    c = np.zeros(N)  # the additive channel's constant in the bound of ||w_k||
    GamW = np.zeros((N, nr))  # the additive channel's direct part of the row tightening
    PH = _transitions(Ae, H) if mult else None  # PH[k, j] = Phi_e(k, j+1) H, j < k
    PW = _transitions(Ae, W) if add else None
    if mult:
        rho = np.where(low, np.linalg.norm(Ee[:, None] @ PH, 2, axis=(-2, -1)), 0.0)
        Gam = np.where(low[:, None, :], np.linalg.norm(Me[:, None] @ PH, axis=3)
                       .transpose(0, 2, 1), 0.0)
        if given:
            Dk = np.swapaxes(Lbar, 1, 2) @ (K - Kt)
            cc = np.where(low, np.linalg.norm(Dk[:, None] @ PH, 2, axis=(-2, -1)), 0.0)
        elif theta < 1.0:
            Dk = np.swapaxes(Lbar, 1, 2) @ K
            cc = np.where(low, (1.0 - theta) * np.linalg.norm(Dk[:, None] @ PH, 2,
                                                              axis=(-2, -1)), 0.0)
    if add:
        if mult:
            c = np.where(low, np.linalg.norm(Ee[:, None] @ PW, 2, axis=(-2, -1)), 0.0).sum(1)
        GamW = np.where(low[:, :, None], np.linalg.norm(Me[:, None] @ PW, axis=3),
                        0.0).sum(1)
    Cphi = np.linalg.inv(np.eye(N) - rho)
    Cphi = np.maximum(Cphi, 0.0)  # exact: entries are sums of products of nonnegative rho
    coef = np.einsum("kij,jl->kil", Gam, Cphi)
    const = np.einsum("kij,j->ki", Gam, Cphi @ c) + GamW
    md = MarginData(theta=float(theta), rho=rho, Cphi=Cphi, coef=coef, cost_coef=cc @ Cphi,
                    const=const, w_const=c, Kt=Kt if given else None)
    if channels == "box":
        Wc = W_box if W_box is not None else W
        add_c = Wc is not None and Wc.size > 0 and bool(np.any(Wc))
        md = _per_channel(md, H, Ee, Me, K, Lbar, Kt, PH,
                          _transitions(Ae, Wc) if add_c else None, W_box is not None, given)
    return md


def _transitions(Ae: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, N, n, c): [k, j] = Phi_e(k, j+1) X = Ae_{k-1} ... Ae_{j+1} X for j < k (0 else)."""
    N = Ae.shape[0]
    out = np.zeros((N, N, *X.shape))
    for k in range(1, N):
        out[k, :k - 1] = Ae[k - 1][None] @ out[k - 1, :k - 1]
        out[k, k - 1] = X
    return out


def _per_channel(md: MarginData, H: np.ndarray, Ee: np.ndarray, Me: np.ndarray,
                 K: np.ndarray, Lbar: np.ndarray, Kt: np.ndarray, PH: np.ndarray | None,
                 PW: np.ndarray | None, w_is_box: bool, given: bool) -> MarginData:
    """The per-channel tube of the module docstring: ``md`` (the block margins) with coef,
    const and cost_coef per (k, i) (cost: per k) the smaller at phi = 1 of the per-channel
    and the block bounds; ``PH`` / ``PW`` the transitions of H and of the additive channel
    (:func:`_transitions`; None: no such part), ``w_is_box``: PW's columns are a box."""
    N, nr = md.coef.shape[:2]
    q = H.shape[1]
    low = np.tril(np.ones((N, N), dtype=bool), -1)
    Rabs = np.zeros((N, q, N, q))  # |R(k, j)| at [k, :, j, :]
    A = np.zeros((N, nr, N, q))  # |a(k, i, j)|
    B = np.zeros((N, N, q))  # colnorm(Lbar_k' (K_k - Kt_k) Phi_e(k, j+1) H) at [k, j]
    if PH is not None:
        Rabs = np.abs(Ee[:, None] @ PH).transpose(0, 2, 1, 3)
        A = np.abs(Me[:, None] @ PH).transpose(0, 2, 1, 3)
        if given or md.theta < 1.0:
            Dk = np.swapaxes(Lbar, 1, 2) @ ((K - Kt) if given else (1.0 - md.theta) * K)
            B = np.where(low[:, :, None], np.linalg.norm(Dk[:, None] @ PH, axis=2), 0.0)
    cw = np.zeros((N, q))  # the additive part of |qe_k| per channel
    dW = np.zeros((N, nr))  # the additive channel's direct part of the rows
    if PW is not None:  # worst |rows @ PW t| per row over t's set, summed over j < k

        def wnorm(X: np.ndarray) -> np.ndarray:
            return np.abs(X).sum(axis=-1) if w_is_box else np.linalg.norm(X, axis=-1)

        dW = np.where(low[:, :, None], wnorm(Me[:, None] @ PW), 0.0).sum(1)
        if PH is not None:
            cw = np.where(low[:, :, None], wnorm(Ee[:, None] @ PW), 0.0).sum(1)
    C = np.linalg.inv(np.eye(N * q) - Rabs.reshape(N * q, N * q))
    C = np.maximum(C, 0.0).reshape(N, q, N, q)  # exact: sums of products of entries >= 0
    # c(k, i, m) = sum_j C[j, :, m, :]' |a(k, i, j)|: (N, nr, N, q)
    cvec = np.einsum("kijl,jlmp->kimp", A, C)
    coef_box = np.linalg.norm(cvec, axis=3)
    const_box = np.einsum("kimp,mp->ki", cvec, cw) + dW
    cost_box = np.linalg.norm(np.einsum("kjl,jlmp->kmp", B, C), axis=2)
    ones = np.ones(N)
    use = coef_box @ ones + const_box <= md.coef @ ones + md.const
    use_c = cost_box @ ones <= md.cost_coef @ ones
    return dataclasses.replace(
        md, coef=np.where(use[:, :, None], coef_box, md.coef),
        const=np.where(use, const_box, md.const),
        cost_coef=np.where(use_c[:, None], cost_box, md.cost_coef), channels="box")


def choose_theta(
    F, G, H, Ex, Eu, K, Lbar, Mx, Mu, grid: np.ndarray | None = None,
    W: np.ndarray | None = None, channels: str = "block", W_box: np.ndarray | None = None,
) -> MarginData:
    """Pick theta in (0, 1] minimizing the sum of row-normalized tightening coefficients (with
    an additive channel W: plus the row-normalized constant tightening, i.e. the tightening at
    phi = 1 per step; without W the constant is 0 and the choice is the one of coef alone).
    ``channels`` / ``W_box``: those of :func:`margin_data` (the score of those margins)."""
    if grid is None:
        grid = np.linspace(0.05, 1.0, 20)
    rown = np.linalg.norm(np.hstack([Mx, Mu]), axis=1)
    rown[rown == 0] = 1.0
    best: MarginData | None = None
    best_score = np.inf
    for th in grid:
        md = margin_data(F, G, H, Ex, Eu, K, Lbar, Mx, Mu, float(th), W, channels=channels,
                         W_box=W_box)
        score = float(np.sum(md.coef / rown[None, :, None]))
        if md.const is not None and np.any(md.const):
            score += float(np.sum(md.const / rown[None, :]))
        if np.isfinite(score) and score < best_score * (1 - 1e-9):
            best, best_score = md, score
    assert best is not None
    return best
