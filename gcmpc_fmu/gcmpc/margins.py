"""Robustness margins (constraint tightening) for one consistent error-feedback gain.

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
    coef (N, nr, N): tightening of row i at step k = coef[k, i, :] @ phi (user units of the row).
    cost_coef (N, N): ||Lbar_k' (1 - theta) K_k e_k|| <= cost_coef[k] @ phi (extra offset).
    """

    theta: float
    rho: np.ndarray
    Cphi: np.ndarray
    coef: np.ndarray
    cost_coef: np.ndarray


def margin_data(
    F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
    K: np.ndarray, Lbar: np.ndarray, Mx: np.ndarray, Mu: np.ndarray, theta: float,
) -> MarginData:
    """Margin coefficients; ``Lbar[k]`` is the Cholesky factor of Rbar_k (Rbar = L L')."""
    N = K.shape[0]
    nr = Mx.shape[0]
    Kt = theta * K
    if H.shape[1] == 0 or not np.any(H) or not (np.any(Ex) or np.any(Eu)):
        z = np.zeros((N, N))
        return MarginData(theta=float(theta), rho=z, Cphi=np.eye(N), coef=np.zeros((N, nr, N)),
                          cost_coef=z.copy())
    rho = np.zeros((N, N))
    Gam = np.zeros((N, nr, N))
    cc = np.zeros((N, N))
    for j in range(N - 1):
        PH = H.copy()  # Phi_e(k, j+1) H at k = j + 1
        for k in range(j + 1, N):
            rho[k, j] = np.linalg.norm((Ex - Eu @ Kt[k]) @ PH, 2)
            Gam[k, :, j] = np.linalg.norm((Mx - Mu @ Kt[k]) @ PH, axis=1)
            if theta < 1.0:
                cc[k, j] = (1.0 - theta) * np.linalg.norm(Lbar[k].T @ K[k] @ PH, 2)
            PH = (F - G @ Kt[k]) @ PH
    Cphi = np.linalg.inv(np.eye(N) - rho)
    Cphi = np.maximum(Cphi, 0.0)  # exact: entries are sums of products of nonnegative rho
    coef = np.einsum("kij,jl->kil", Gam, Cphi)
    return MarginData(theta=float(theta), rho=rho, Cphi=Cphi, coef=coef, cost_coef=cc @ Cphi)


def choose_theta(
    F, G, H, Ex, Eu, K, Lbar, Mx, Mu, grid: np.ndarray | None = None
) -> MarginData:
    """Pick theta in (0, 1] minimizing the sum of row-normalized tightening coefficients."""
    if grid is None:
        grid = np.linspace(0.05, 1.0, 20)
    rown = np.linalg.norm(np.hstack([Mx, Mu]), axis=1)
    rown[rown == 0] = 1.0
    best: MarginData | None = None
    best_score = np.inf
    for th in grid:
        md = margin_data(F, G, H, Ex, Eu, K, Lbar, Mx, Mu, float(th))
        score = float(np.sum(md.coef / rown[None, :, None]))
        if np.isfinite(score) and score < best_score * (1 - 1e-9):
            best, best_score = md, score
    assert best is not None
    return best
