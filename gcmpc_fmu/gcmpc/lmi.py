"""Infinite-horizon guaranteed-cost design by an LMI (cvxpy + Clarabel / SCS).

With Y = P^-1, L = K Y and the multiplier eps, the robust Riccati inequality
    Q + K'RK + eps^-1 (Ex - Eu K)'(Ex - Eu K) + (F - GK)' (P^-1 - eps H H')^-1 (F - GK) <= P
is, after a congruence with Y and Schur complements, the LMI (linear in Y, L, eps)

    [ Y            (FY - GL)'     (ExY - EuL)'   Y Q^{1/2}   L' R^{1/2} ]
    [ FY - GL      Y - eps HH'    0              0           0          ]
    [ ExY - EuL    0              eps I          0           0          ]  >= 0
    [ Q^{1/2} Y    0              0              I           0          ]
    [ R^{1/2} L    0              0              0           I          ]

and tr(P) is minimized through [[Z, I], [I, Y]] >= 0, min tr(Z). The result is only returned
after an a-posteriori check by the caller (``design.verify_step_inequality``): a solver's
"optimal" is never trusted (SCS reports "optimal" on infeasible instances).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

from .system import GCMPCError, UncertainSystem

__all__ = ["lmi_design", "pbh_uncontrollable"]


def pbh_uncontrollable(F: np.ndarray, G: np.ndarray, tol: float = 1e-8) -> list[complex]:
    """Eigenvalues of F with |lambda| >= 1 - 1e-9 failing the PBH test rank[F - lI, G] = n."""
    n = F.shape[0]
    bad = []
    for lam in np.linalg.eigvals(F):
        if abs(lam) < 1 - 1e-9:
            continue
        M = np.hstack([F - lam * np.eye(n), G])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= tol * max(1.0, s[0]):
            bad.append(complex(lam))
    return bad


def lmi_design(sys: UncertainSystem, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, float]:
    """Return (P_sdp, eps) of the infinite-horizon guaranteed-cost LMI; raise GCMPCError if none.

    P_sdp is the SDP solver's raw answer (often only accurate to a few percent); the caller
    polishes it with :func:`riccati_fixed_point` at the same eps and verifies the result.
    """
    import cvxpy as cp

    bad = pbh_uncontrollable(sys.F, sys.G)
    if bad:
        modes = ", ".join(f"{b.real:.4g}{b.imag:+.4g}j" for b in bad)
        raise GCMPCError(
            f"LMI design infeasible: uncontrollable mode(s) on or outside the unit circle "
            f"(PBH test) at eigenvalue(s) {modes}; use design='riccati' (finite horizon)"
        )
    n, m, q = sys.n, sys.m, sys.q
    nominal = sys.is_nominal
    Qh = np.real(sla.sqrtm(0.5 * (Q + Q.T)))
    Rh = np.real(sla.sqrtm(0.5 * (R + R.T)))
    Y = cp.Variable((n, n), symmetric=True)
    L = cp.Variable((m, n))
    Z = cp.Variable((n, n), symmetric=True)
    FY = sys.F @ Y - sys.G @ L
    In, Im = np.eye(n), np.eye(m)
    cons = [cp.bmat([[Z, In], [In, Y]]) >> 0, Y >> 1e-9 * In]
    if nominal:
        M = cp.bmat([
            [Y, FY.T, Y @ Qh, L.T @ Rh],
            [FY, Y, np.zeros((n, n)), np.zeros((n, m))],
            [Qh @ Y, np.zeros((n, n)), In, np.zeros((n, m))],
            [Rh @ L, np.zeros((m, n)), np.zeros((m, n)), Im],
        ])
        eps = None
    else:
        eps = cp.Variable(nonneg=True)
        EY = sys.Ex @ Y - sys.Eu @ L
        Iq = np.eye(q)
        M = cp.bmat([
            [Y, FY.T, EY.T, Y @ Qh, L.T @ Rh],
            [FY, Y - eps * (sys.H @ sys.H.T), np.zeros((n, q)), np.zeros((n, n)),
             np.zeros((n, m))],
            [EY, np.zeros((q, n)), eps * Iq, np.zeros((q, n)), np.zeros((q, m))],
            [Qh @ Y, np.zeros((n, n)), np.zeros((n, q)), In, np.zeros((n, m))],
            [Rh @ L, np.zeros((m, n)), np.zeros((m, q)), np.zeros((m, n)), Im],
        ])
        cons.append(eps >= 1e-9)
    cons.append(0.5 * (M + M.T) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(Z)), cons)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "inaccurate" is judged by the a-posteriori check
            prob.solve(solver=cp.CLARABEL)
    except (cp.SolverError, ValueError) as exc:
        raise GCMPCError(f"LMI design: the SDP solver failed ({exc})") from exc
    if Y.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        raise GCMPCError(f"LMI design infeasible (solver status {prob.status})")
    Yv = 0.5 * (Y.value + Y.value.T)
    lam = np.linalg.eigvalsh(Yv)
    if lam.min() <= 0:
        raise GCMPCError("LMI design returned a non-positive-definite Y (infeasible LMI)")
    P = np.linalg.inv(Yv)
    P = 0.5 * (P + P.T)
    return P, (np.inf if eps is None else float(eps.value))


def riccati_fixed_point(sys: UncertainSystem, Q: np.ndarray, R: np.ndarray, eps_inv: float,
                        P_start: np.ndarray, tol: float = 1e-11, max_iter: int = 100000
                        ) -> np.ndarray:
    """Iterate the robust Riccati map P <- T(P) at fixed eps until it converges."""
    from .riccati import riccati_recursion

    P = P_start
    for _ in range(max_iter // 50):
        res = riccati_recursion(sys, Q, R, P, 50, eps_inv)
        if res is None:
            raise GCMPCError("LMI design: the robust Riccati iteration leaves the valid eps range")
        Pn = res.P[0]
        if np.abs(Pn - res.P[1]).max() <= tol * max(1.0, np.abs(Pn).max()):
            return Pn
        P = Pn
    raise GCMPCError("LMI design: the robust Riccati fixed-point iteration did not converge")
