"""The offline guaranteed-cost design: gains, cost matrices, eps, error gain and margins.

A :class:`Design` is a plain picklable record (numpy arrays and floats): cache it on disk and
rebuild the online problem with ``GCMPC.from_design(design)`` without redoing the design.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .margins import MarginData, choose_theta, margin_data
from .riccati import choose_eps, riccati_recursion, robust_x
from .system import GCMPCError, UncertainSystem, as_matrix

__all__ = ["Design", "make_design", "verify_step_inequality"]


@dataclass(eq=False)
class Design:
    """Everything the online problem needs, computed once.

    K (N, m, n) gains (u_k = -K_k x_k + v_k), P (N+1, n, n) cost-to-go matrices with P[N] = S,
    Rbar (N, m, m) offset weights, Lbar their Cholesky factors, eps the S-procedure multiplier
    (inf for a nominal system), eps_how how it was chosen, theta the error-gain fraction
    (Kt_k = theta K_k), margins the coefficients of :mod:`.margins` (with the system's additive
    channel W: their constant part ``margins.const``), Mx/Mu/o the constraints. The gains, P and
    the cost bound are those of the multiplicative part (the guaranteed cost holds for d = 0;
    ``docs/gcmpc.md``).
    """

    system: UncertainSystem
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    N: int
    Mx: np.ndarray
    Mu: np.ndarray
    o: np.ndarray
    kind: str
    K: np.ndarray
    P: np.ndarray
    Rbar: np.ndarray
    Lbar: np.ndarray
    eps: float
    eps_how: str
    eps_max: float
    margins: MarginData
    check: dict = field(default_factory=dict)
    # (nr,) ints: row i is constrained at the prediction steps k < row_steps[i] only (a row
    # horizon chosen at design time, e.g. rows whose tube is wider than their bound at the far
    # steps); None: every step (a record pickled before the field: None)
    row_steps: np.ndarray | None = None

    @property
    def P0(self) -> np.ndarray:
        """The guaranteed-cost matrix of the initial state (J <= x0' P0 x0 + sum v'Rbar v)."""
        return self.P[0]

    @property
    def theta(self) -> float:
        return self.margins.theta

    @property
    def Kt(self) -> np.ndarray:
        """Error-feedback gains Kt_k (theta K_k unless the margins were given others), shape
        (N, m, n)."""
        kt = getattr(self.margins, "Kt", None)  # None on a record pickled before the field
        return self.margins.theta * self.K if kt is None else kt


def _psd_check(name: str, A: np.ndarray, strict: bool) -> None:
    if not np.allclose(A, A.T, atol=1e-10 * max(1.0, np.abs(A).max())):
        raise GCMPCError(f"{name} must be symmetric")
    lam = np.linalg.eigvalsh(0.5 * (A + A.T))
    tol = 1e-12 * max(1.0, np.abs(lam).max())
    if strict and lam.min() <= tol:
        raise GCMPCError(f"{name} must be positive definite (smallest eigenvalue {lam.min():.3g})")
    if not strict and lam.min() < -tol:
        raise GCMPCError(
            f"{name} must be positive semidefinite (smallest eigenvalue {lam.min():.3g})"
        )


def verify_step_inequality(
    sys: UncertainSystem, Q: np.ndarray, R: np.ndarray, K: np.ndarray, P_next: np.ndarray,
    P_k: np.ndarray, Rbar: np.ndarray, eps_inv: float,
) -> float:
    """Largest eigenvalue (relative) of the S-procedure certificate; <= ~0 means the bound holds.

    With u = -K x + v, y = F x + G u + H w, z = Ex x + Eu u, the quadratic form in (x, v, w)
        x'Qx + u'Ru + y'P_next y - x'P_k x - v'Rbar v - eps^-1 (w'w - z'z)
    must be negative semidefinite: then every w with ||w|| <= ||z|| gives
    x'Qx + u'Ru + y'P_next y <= x'P_k x + v'Rbar v.
    """
    n, m, q = sys.n, sys.m, sys.q
    Hm, Exm, Eum = sys.H, sys.Ex, sys.Eu
    if eps_inv == 0.0:  # nominal: ||w|| <= ||Ex x + Eu u|| = 0 forces w = 0
        q = 0
        Hm, Exm, Eum = np.zeros((n, 0)), np.zeros((0, n)), np.zeros((0, m))
    # maps from (x, v, w) to u, y, z
    Tu = np.hstack([-K, np.eye(m), np.zeros((m, q))])
    Tx = np.hstack([np.eye(n), np.zeros((n, m + q))])
    Tv = np.hstack([np.zeros((m, n)), np.eye(m), np.zeros((m, q))])
    Tw = np.hstack([np.zeros((q, n + m)), np.eye(q)])
    Ty = sys.F @ Tx + sys.G @ Tu + Hm @ Tw
    Tz = Exm @ Tx + Eum @ Tu
    M = (Tx.T @ Q @ Tx + Tu.T @ R @ Tu + Ty.T @ P_next @ Ty - Tx.T @ P_k @ Tx - Tv.T @ Rbar @ Tv
         - eps_inv * (Tw.T @ Tw - Tz.T @ Tz))
    M = 0.5 * (M + M.T)
    scale = max(1.0, np.abs(Tx.T @ P_k @ Tx).max(), np.abs(Tv.T @ Rbar @ Tv).max(),
                np.abs(Ty.T @ P_next @ Ty).max(),
                eps_inv * np.abs(Tz.T @ Tz).max() if q else 0.0)
    return float(np.linalg.eigvalsh(M).max() / scale)


def default_terminal(sys: UncertainSystem, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, str]:
    """The nominal DARE solution where it exists, else Q."""
    try:
        S = sla.solve_discrete_are(sys.F, sys.G, Q, R)
        if np.all(np.isfinite(S)) and np.linalg.eigvalsh(0.5 * (S + S.T)).min() > -1e-9:
            return 0.5 * (S + S.T), "nominal DARE"
    except (np.linalg.LinAlgError, ValueError):
        pass
    return Q.copy(), "Q (nominal DARE has no stabilizing solution)"


def make_design(
    system: UncertainSystem, Q: object, R: object, horizon: int, Mx: object, Mu: object,
    o: object, S: object | None = None, design: str = "riccati",
    error_gain: str | float = "auto", eps: float | None = None, eps_fraction: float = 0.95,
) -> Design:
    """Build and verify a design. ``error_gain``: "auto" (theta minimizing the margins) or theta."""
    if not isinstance(system, UncertainSystem):
        raise GCMPCError("system must be an UncertainSystem")
    n, m = system.n, system.m
    if not isinstance(horizon, int | np.integer) or horizon < 1:
        raise GCMPCError(f"horizon must be a positive integer, got {horizon!r}")
    N = int(horizon)
    Qm = as_matrix("Q", Q, (n, n))
    Rm = as_matrix("R", R, (m, m))
    _psd_check("Q", Qm, strict=False)
    _psd_check("R", Rm, strict=True)
    Mxm = as_matrix("Mx", Mx, (None, n))
    nr = Mxm.shape[0]
    Mum = as_matrix("Mu", Mu, (nr, m))
    om = np.asarray(o, dtype=float).reshape(-1)
    if om.shape != (nr,):
        raise GCMPCError(f"o has {om.size} entries, expected {nr} (one per row of Mx / Mu)")
    if np.any(np.isnan(om)):
        raise GCMPCError("o contains NaN")
    eps_given = eps
    check: dict = {}
    if design == "lmi":
        from .lmi import lmi_design, riccati_fixed_point

        P_sdp, eps_l = lmi_design(system, Qm, Rm)
        Pinf = riccati_fixed_point(system, Qm, Rm, 0.0 if system.is_nominal else 1.0 / eps_l,
                                   P_sdp)
        check["lmi_sdp_rel_diff"] = float(np.abs(Pinf - P_sdp).max() / np.abs(Pinf).max())
        if S is not None:
            Sm = as_matrix("S", S, (n, n))
            if np.linalg.eigvalsh(Pinf - Sm).min() < -1e-8 * max(1.0, np.abs(Pinf).max()):
                raise GCMPCError("design='lmi' needs S <= P (the LMI cost matrix); omit S to use P")
        eps_inv = 0.0 if system.is_nominal else 1.0 / eps_l
        X = robust_x(Pinf, system.H, eps_inv)
        if X is None:
            raise GCMPCError("LMI design returned eps outside the valid range (solver inaccuracy)")
        Rbar = Rm + eps_inv * system.Eu.T @ system.Eu + system.G.T @ X @ system.G
        Kc = np.linalg.solve(Rbar, system.G.T @ X @ system.F + eps_inv * system.Eu.T @ system.Ex)
        K = np.repeat(Kc[None], N, axis=0)
        P = np.repeat(Pinf[None], N + 1, axis=0)
        Rb = np.repeat(Rbar[None], N, axis=0)
        eps_v, how, eps_max = (np.inf if system.is_nominal else eps_l), "LMI", np.nan
        check["terminal"] = "P (LMI)"
    elif design == "riccati":
        if S is None:
            Sm, check["terminal"] = default_terminal(system, Qm, Rm)
        else:
            Sm = as_matrix("S", S, (n, n))
            _psd_check("S", Sm, strict=False)
            check["terminal"] = "user S"
        if system.is_nominal:
            eps_v, how, eps_max = np.inf, "nominal (no uncertainty)", np.inf
        elif eps_given is not None:
            eps_v, how, eps_max = float(eps_given), "user", np.nan
        else:
            eps_v, how, eps_max = choose_eps(system, Qm, Rm, Sm, N, fraction=eps_fraction)
        eps_inv = 0.0 if not np.isfinite(eps_v) else 1.0 / eps_v
        res = riccati_recursion(system, Qm, Rm, Sm, N, eps_inv)
        if res is None:
            raise GCMPCError(
                f"robust Riccati recursion invalid at eps={eps_v:.4g}: eps*lambda_max(H'P_k H) >= 1"
            )
        K, P, Rb = res.K, res.P, res.Rbar
    else:
        raise GCMPCError(f"design must be 'riccati' or 'lmi', got {design!r}")
    if design == "lmi":
        Sm = P[N]
    # a-posteriori verification of every step's guaranteed-cost inequality
    worst = -np.inf
    for k in range(N):
        worst = max(worst, verify_step_inequality(system, Qm, Rm, K[k], P[k + 1], P[k], Rb[k],
                                                  eps_inv))
    check["step_inequality_max_eig"] = worst
    if worst > 1e-7:
        raise GCMPCError(
            f"design verification failed: the guaranteed-cost inequality is violated "
            f"(relative eigenvalue {worst:.3g} > 1e-7)"
        )
    try:
        Lbar = np.stack([np.linalg.cholesky(Rb[k]) for k in range(N)])
    except np.linalg.LinAlgError as exc:
        raise GCMPCError("Rbar_k is not positive definite") from exc
    Wm = system.W if system.has_additive else None
    if system.is_nominal:
        md = margin_data(system.F, system.G, np.zeros((n, 0)), np.zeros((0, n)),
                         np.zeros((0, m)), K, Lbar, Mxm, Mum, 1.0, Wm)
    elif error_gain == "auto":
        md = choose_theta(system.F, system.G, system.H, system.Ex, system.Eu, K, Lbar, Mxm, Mum,
                          W=Wm)
    else:
        th = float(error_gain)
        if not 0.0 <= th <= 1.0:
            raise GCMPCError(f"error_gain theta must be in [0, 1], got {th}")
        md = margin_data(system.F, system.G, system.H, system.Ex, system.Eu, K, Lbar, Mxm, Mum, th,
                         Wm)
    return Design(system=system, Q=Qm, R=Rm, S=Sm, N=N, Mx=Mxm, Mu=Mum, o=om, kind=design, K=K,
                  P=P, Rbar=Rb, Lbar=Lbar, eps=float(eps_v), eps_how=how, eps_max=float(eps_max),
                  margins=md, check=check)
