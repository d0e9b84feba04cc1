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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MarginData", "choose_theta", "margin_data"]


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
    """

    theta: float
    rho: np.ndarray
    Cphi: np.ndarray
    coef: np.ndarray
    cost_coef: np.ndarray
    const: np.ndarray | None = None
    w_const: np.ndarray | None = None
    Kt: np.ndarray | None = None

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
    W: np.ndarray | None = None, Kt: np.ndarray | None = None,
) -> MarginData:
    """Margin coefficients; ``Lbar[k]`` is the Cholesky factor of Rbar_k (Rbar = L L');
    ``W`` (n, p) the additive channel (None: none); ``Kt`` (N, m, n) the error gains (None:
    theta K; given, ``theta`` is only recorded)."""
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
    rho = np.zeros((N, N))
    Gam = np.zeros((N, nr, N))
    cc = np.zeros((N, N))
    c = np.zeros(N)  # the additive channel's constant in the bound of ||w_k||
    GamW = np.zeros((N, nr))  # the additive channel's direct part of the row tightening
    for j in range(N - 1):
        PH = H.copy() if mult else None  # Phi_e(k, j+1) H at k = j + 1
        PW = W.copy() if add else None  # Phi_e(k, j+1) W at k = j + 1
        for k in range(j + 1, N):
            Ae = F - G @ Kt[k]
            if mult:
                rho[k, j] = np.linalg.norm((Ex - Eu @ Kt[k]) @ PH, 2)
                Gam[k, :, j] = np.linalg.norm((Mx - Mu @ Kt[k]) @ PH, axis=1)
                if given:
                    cc[k, j] = np.linalg.norm(Lbar[k].T @ (K[k] - Kt[k]) @ PH, 2)
                elif theta < 1.0:
                    cc[k, j] = (1.0 - theta) * np.linalg.norm(Lbar[k].T @ K[k] @ PH, 2)
                PH = Ae @ PH
            if add:
                if mult:
                    c[k] += np.linalg.norm((Ex - Eu @ Kt[k]) @ PW, 2)
                GamW[k] += np.linalg.norm((Mx - Mu @ Kt[k]) @ PW, axis=1)
                PW = Ae @ PW
    Cphi = np.linalg.inv(np.eye(N) - rho)
    Cphi = np.maximum(Cphi, 0.0)  # exact: entries are sums of products of nonnegative rho
    coef = np.einsum("kij,jl->kil", Gam, Cphi)
    const = np.einsum("kij,j->ki", Gam, Cphi @ c) + GamW
    return MarginData(theta=float(theta), rho=rho, Cphi=Cphi, coef=coef, cost_coef=cc @ Cphi,
                      const=const, w_const=c, Kt=Kt if given else None)


def choose_theta(
    F, G, H, Ex, Eu, K, Lbar, Mx, Mu, grid: np.ndarray | None = None,
    W: np.ndarray | None = None,
) -> MarginData:
    """Pick theta in (0, 1] minimizing the sum of row-normalized tightening coefficients (with
    an additive channel W: plus the row-normalized constant tightening, i.e. the tightening at
    phi = 1 per step; without W the constant is 0 and the choice is the one of coef alone)."""
    if grid is None:
        grid = np.linspace(0.05, 1.0, 20)
    rown = np.linalg.norm(np.hstack([Mx, Mu]), axis=1)
    rown[rown == 0] = 1.0
    best: MarginData | None = None
    best_score = np.inf
    for th in grid:
        md = margin_data(F, G, H, Ex, Eu, K, Lbar, Mx, Mu, float(th), W)
        score = float(np.sum(md.coef / rown[None, :, None]))
        if md.const is not None and np.any(md.const):
            score += float(np.sum(md.const / rown[None, :]))
        if np.isfinite(score) and score < best_score * (1 - 1e-9):
            best, best_score = md, score
    assert best is not None
    return best
