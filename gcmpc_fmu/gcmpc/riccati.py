"""Finite-horizon robust (guaranteed-cost) Riccati recursion and the choice of eps.

For P_{k+1} >= 0 and eps > 0 with eps * lambda_max(H' P_{k+1} H) < 1:

    X_{k+1} = (P_{k+1}^-1 - eps H H')^-1 = P + P H (eps^-1 I - H' P H)^-1 H' P   (P = P_{k+1})
    Rbar_k  = R + eps^-1 Eu'Eu + G' X_{k+1} G
    K_k     = Rbar_k^-1 (G' X_{k+1} F + eps^-1 Eu' Ex)
    P_k     = Q + eps^-1 Ex'Ex + F' X_{k+1} F - K_k' Rbar_k K_k

and then, for u = -K_k x + v and every w with ||w|| <= ||Ex x + Eu u||,

    x'Qx + u'Ru + (F x + G u + H w)' P_{k+1} (F x + G u + H w) <= x' P_k x + v' Rbar_k v

(S-procedure; derivation in ``docs/gcmpc.md``). The second form of X never inverts P, so a
singular P (e.g. the terminal weight Q of a tracking cost) is fine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .system import GCMPCError, UncertainSystem

__all__ = ["RiccatiResult", "choose_eps", "riccati_recursion", "robust_x"]


@dataclass
class RiccatiResult:
    """Time-varying gains: K[k] (m, n), P[k] (n, n) for k = 0..N (P[N] = S), Rbar[k] (m, m)."""

    K: np.ndarray
    P: np.ndarray
    Rbar: np.ndarray
    X: np.ndarray  # X[k] = X_{k} for k = 1..N stored at index k (index 0 unused, = P[0])


def robust_x(P: np.ndarray, H: np.ndarray, eps_inv: float) -> np.ndarray | None:
    """X = P + P H (eps^-1 I - H'PH)^-1 H'P, or None when eps^-1 I - H'PH is not positive definite.

    ``eps_inv = 0`` with H = 0 means the nominal case (X = P).
    """
    if H.shape[1] == 0 or not np.any(H) or eps_inv == 0.0:
        return P.copy()
    PH = P @ H
    M = eps_inv * np.eye(H.shape[1]) - H.T @ PH
    M = 0.5 * (M + M.T)
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None
    if np.min(np.diag(L)) ** 2 < 1e-12 * max(eps_inv, 1e-300):
        return None
    Y = np.linalg.solve(L, PH.T)  # L^-1 H'P
    X = P + Y.T @ Y
    return 0.5 * (X + X.T)


def riccati_recursion(
    sys: UncertainSystem, Q: np.ndarray, R: np.ndarray, S: np.ndarray, N: int, eps_inv: float
) -> RiccatiResult | None:
    """Run the recursion backwards from P_N = S; None if it leaves the valid eps range."""
    F, G, H, Ex, Eu = sys.F, sys.G, sys.H, sys.Ex, sys.Eu
    n, m = sys.n, sys.m
    K = np.zeros((N, m, n))
    P = np.zeros((N + 1, n, n))
    Rb = np.zeros((N, m, m))
    Xs = np.zeros((N + 1, n, n))
    P[N] = S
    EuEu = eps_inv * (Eu.T @ Eu)
    EuEx = eps_inv * (Eu.T @ Ex)
    ExEx = eps_inv * (Ex.T @ Ex)
    for k in range(N - 1, -1, -1):
        X = robust_x(P[k + 1], H, eps_inv)
        if X is None:
            return None
        Xs[k + 1] = X
        Rbar = R + EuEu + G.T @ X @ G
        Rbar = 0.5 * (Rbar + Rbar.T)
        try:
            c = np.linalg.cholesky(Rbar)
        except np.linalg.LinAlgError:
            return None
        rhs = G.T @ X @ F + EuEx
        Kk = np.linalg.solve(c.T, np.linalg.solve(c, rhs))
        Pk = Q + ExEx + F.T @ X @ F - Kk.T @ Rbar @ Kk
        Pk = 0.5 * (Pk + Pk.T)
        if not np.all(np.isfinite(Pk)):
            return None
        K[k], Rb[k], P[k] = Kk, Rbar, Pk
    Xs[0] = P[0]
    return RiccatiResult(K=K, P=P, Rbar=Rb, X=Xs)


def _trace(sys, Q, R, S, N, eps: float) -> float:
    res = riccati_recursion(sys, Q, R, S, N, 1.0 / eps)
    return np.inf if res is None else float(np.trace(res.P[0]))


def choose_eps(
    sys: UncertainSystem, Q: np.ndarray, R: np.ndarray, S: np.ndarray, N: int,
    fraction: float = 0.95, grid: int = 60,
) -> tuple[float, str, float]:
    """Minimize tr(P_0) over eps in (0, eps_max); return (eps, how, eps_max).

    eps_max is the supremum of the eps for which the whole recursion is valid (found by a
    log-grid scan and bisection). ``how`` is "interior minimum" or "fraction of eps_max" (the
    trace kept decreasing up to eps_max, where Rbar blows up: take ``fraction * eps_max``).
    """
    HSH = sys.H.T @ S @ sys.H
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (HSH + HSH.T)))) if sys.q else 0.0
    # eps_max can never exceed 1 / lambda_max(H' S H) (the first step).
    upper = 1.0 / lam if lam > 0 else 1e12
    eps_grid = upper * np.logspace(-12, 0, grid + 1)[:-1]
    tr = np.array([_trace(sys, Q, R, S, N, e) for e in eps_grid])
    ok = np.isfinite(tr)
    if not np.any(ok):
        raise GCMPCError(
            "guaranteed-cost design infeasible: no eps in (0, 1/lambda_max(H'SH)) keeps "
            "eps*lambda_max(H'P_k H) < 1 along the horizon (the uncertainty gain ||Ex H||-like "
            "loop is too large for this horizon / weights)"
        )
    ibest = int(np.argmin(np.where(ok, tr, np.inf)))
    # largest feasible eps of the contiguous feasible run containing ibest
    j = ibest
    while j + 1 < len(eps_grid) and ok[j + 1]:
        j += 1
    lo = eps_grid[j]
    hi = eps_grid[j + 1] if j + 1 < len(eps_grid) else upper
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        if np.isfinite(_trace(sys, Q, R, S, N, mid)):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-10:
            break
    eps_max = lo
    if ibest == j:
        # the trace is still decreasing at the last feasible grid point: check up to eps_max
        t_max = _trace(sys, Q, R, S, N, fraction * eps_max)
        if t_max <= tr[ibest]:
            return fraction * eps_max, "fraction of eps_max", eps_max
    # golden-section refinement in log(eps) on the bracket around the grid minimum
    a = np.log(eps_grid[max(ibest - 1, 0)])
    b = np.log(min(eps_grid[ibest + 1] if ibest + 1 < len(eps_grid) else eps_max, eps_max))
    g = (np.sqrt(5.0) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = _trace(sys, Q, R, S, N, np.exp(c)), _trace(sys, Q, R, S, N, np.exp(d))
    for _ in range(60):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = _trace(sys, Q, R, S, N, np.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = _trace(sys, Q, R, S, N, np.exp(d))
        if b - a < 1e-6:
            break
    eps = float(np.exp(0.5 * (a + b)))
    if _trace(sys, Q, R, S, N, eps) > tr[ibest]:
        eps = float(eps_grid[ibest])
    if eps >= fraction * eps_max:
        return fraction * eps_max, "fraction of eps_max", eps_max
    return eps, "interior minimum", eps_max
