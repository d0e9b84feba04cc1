"""Robust positively invariant (RPI) terminal polytope and the terminal rows on z_N.

Two uncertainty descriptions (``uncertainty=``):

* "block" (the library's model): x+ = F x + G u + H D (Ex x + Eu u), ||D||_2 <= 1. Under
  u = -Kf x the step is x+ = Acl x + H w with ||w|| <= ||E x||, E = Ex - Eu Kf, so a row
  h'x <= b holds at x+ for every admissible D iff h'Acl x + ||H'h||_2 ||E x||_2 <= b. Since
  ||E x||_2 <= ||E x||_1 = max over the 2^q sign vectors sigma of sigma'E x, the 2^q rows
  (h'Acl + ||H'h||_2 sigma'E) x <= b are a sound polyhedral inner approximation of that
  (convex, not polyhedral) pre-set: a set invariant for them is invariant for every D.
* "box": the diagonal box of the vehicle model, x+ = F x + G u + sum_i H_i delta_i
(Ex_i x + Eu_i u) with |delta_i| <= 1 independently per step (a subset of the library's
full-block ||D||_2 <= 1: diag(delta) has norm max |delta_i|). Under a fixed terminal feedback
u = -Kf x the closed loop x+ = A(delta) x, A(delta) = Acl + sum_i delta_i H_i (Ex_i - Eu_i Kf),
Acl = F - G Kf, is affine in delta, so it is polytopic with the 2^q vertex matrices A_v
(delta in {-1, 1}^q). For a convex set O, A(delta) x in O for all delta in the box iff
A_v x in O for every vertex v. (For a genuinely full-block D the set of A's is not a polytope;
"box" covers the diagonal box only: say so where it is used.)

Both give, per row h, a few mapped rows (``mapped_rows``); the iteration and the check below
are the same for both. Maximal RPI set inside the constraints X = {x : (Mx - Mu Kf) x <= o}
(and an optional bounding box): the pre-set iteration

    O_0 = X,   O_{k+1} = O_k  intersected with  {x : A_v x in O_k for every v}

adding only the rows of pre(O_k) that are not redundant in O_k (one LP each: max h'x over O_k
<= b + tol means redundant), and mapping only the rows added at the previous iteration (older
rows were mapped already). It stops when an iteration adds no row: then O_k is contained in
pre(O_k), i.e. robustly positively invariant, and it is the maximal one up to the tolerance.
Redundant rows are removed at the end. The result is verified a posteriori: for every facet
h_i' x <= b_i and every vertex matrix A_v, max over O of h_i' A_v x <= b_i (one LP each; the
maximum of a linear function over a polytope is attained at one of its vertices, so this is the
vertex condition for every vertex of O), and O inside X. An empty set raises
:class:`TerminalSetEmpty`; a set not found within the deterministic budget (``max_iter``
iterations, ``max_rows`` rows, ``max_lps`` redundancy LPs: counts, not a clock, so that the
answer does not depend on the machine or its load) :class:`TerminalSetBudgetExceeded`.

Terminal rows for the online problem (:func:`terminal_rows`), in the conventions of
:mod:`.condensed` / :mod:`.margins`: with the true x_N = z_N + e_N and
e_N = sum_{j<N} Phi_e(N, j+1) H w_j, ||w_j|| <= phibar_j = (Cphi phi)_j, the row T_i x_N <= t_i
holds for every admissible D sequence if

    T_i z_N + sum_j ||T_i Phi_e(N, j+1) H||_2 (Cphi phi)_j <= t_i,

i.e. nom_x x0 + nom_v v + coef_N @ phi <= t (z_N = Zx[N] x0 + Zv[N] v). These are the
envelope rows' form at k = N (coef[k, i, :] of :mod:`.margins` extended by one step).

Rate-aware set (``du_max``; ``GCMPCSettings.terminal_du_max``). A set invariant under the law
says nothing about the first input's hard rate bound |u_0 - u_prev| <= du_max of the next
solve: the shifted plan's first input is the old plan's u_1, and after the horizon the law's
-Kf x, which may be anywhere relative to the input before. The state is augmented by the
previous input p (:func:`rate_augmented`): xi = (x, p), x+ = F x + G u + H D (Ex x + Eu u),
p+ = u, the rows of X plus -du_max <= u - p <= du_max, the law [Kf, 0]. The same iteration and
a-posteriori check (every facet x every mapped row, and the rate rows inside, by LP) give
O_r in (x, p): for xi in O_r the law keeps the rows AND its own rate, for every admissible D,
forever. Online rows (:func:`affine_rows`, the margin formula for any sum of true states and
inputs): (x_N, u_{N-1}) in O_r with the true u_{N-1} = -K_{N-1} z_{N-1} + v_{N-1} -
Kt_{N-1} e_{N-1} (coefficient of phibar_j: ||(A_x Phi_e(N, j+1) - A_p Kt_{N-1}
Phi_e(N-1, j+1)) H||), and the robust rate rows -du_max <= u_k - u_{k-1} <= du_max of the true
inputs, k = 1..N-1 (:func:`rate_extra_rows`). With them the shifted candidate's first input
keeps the next solve's rate bound whenever that bound is >= du_max; its other rows need the
same margin shift as the state rows (not proven, measured: ``docs/gcmpc.md``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from .condensed import ExtraRows
from .system import GCMPCError

__all__ = ["DEFAULT_MAX_LPS", "UNCERTAINTIES", "TerminalRows", "TerminalSet",
           "TerminalSetBudgetExceeded", "TerminalSetEmpty", "TerminalSetError",
           "box_vertices", "constrained_states", "design_terminal_set", "mapped_rows",
           "rate_augmented", "rate_extra_rows", "rpi_polytope", "terminal_extra_rows",
           "terminal_rows", "verify_invariance"]

UNCERTAINTIES = ("block", "box")
# the pre-set iteration's budget of redundancy LPs (one per mapped candidate row): a count, so
# that whether a set is found does not depend on the machine's speed or load (it replaced a
# 60 s CPU-time limit; the largest count of a set that finished here: docs/guarantee.md)
DEFAULT_MAX_LPS = 100_000


class TerminalSetError(GCMPCError):
    """The robust invariant terminal set could not be computed (the message says why)."""


class TerminalSetEmpty(TerminalSetError):  # noqa: N818 (the name says what happened)
    """The maximal robust positively invariant set inside the constraints is empty."""


class TerminalSetBudgetExceeded(TerminalSetError):  # noqa: N818 (the name says what happened)
    """The pre-set iteration did not finish within its deterministic budget (``max_iter``
    iterations, ``max_rows`` rows or ``max_lps`` LPs): no set is claimed (it may not be
    finitely determined, or only after more work than the budget allows)."""


@dataclass
class TerminalSet:
    """O = {x : A x <= b} (rows normalized to unit norm), robustly invariant under u = -Kf x.

    ``iterations`` of the pre-set iteration, ``check`` the a-posteriori figures:
    ``invariance_max`` = max over facets i and vertices v of (max_O h_i'A_v x - b_i) (<= tol),
    ``inside_constraints_max`` the same for the constraint rows, ``chebyshev_radius``.
    ``vertices``: the box's vertex matrices ("box"); ``uncertainty`` "box" or "block";
    ``fixed`` the parameter states and their values (the set is that slice)."""

    A: np.ndarray
    b: np.ndarray
    Kf: np.ndarray
    vertices: list[np.ndarray]
    iterations: int
    lps: int = 0  # redundancy LPs the pre-set iteration solved (its deterministic work)
    check: dict = field(default_factory=dict)
    uncertainty: str = "box"
    fixed: dict = field(default_factory=dict)
    rate: np.ndarray | None = None  # (m,) du_max of a rate-aware set (None: a set in x only)
    Kp: np.ndarray | None = None  # (m, m) a rate-aware law's feedback of u_prev (None: 0)

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        """x in O; for a rate-aware set x = (state, previous input)."""
        return bool(np.all(self.A @ x <= self.b + tol))


def box_vertices(F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
                 Kf: np.ndarray) -> list[np.ndarray]:
    """The 2^q closed-loop vertex matrices F - G Kf + sum_i s_i H_i (Ex_i - Eu_i Kf)."""
    Acl = F - G @ Kf
    E = Ex - Eu @ Kf
    q = H.shape[1]
    if q == 0:
        return [Acl]
    return [Acl + H @ np.diag(np.array(s)) @ E for s in itertools.product((-1.0, 1.0), repeat=q)]


def mapped_rows(F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
                Kf: np.ndarray, uncertainty: str = "box"):
    """The map h -> (2^q, n) rows whose half-spaces (with h's bound) make the pre-set of
    h'x <= b (module docstring): h A_v ("box") or h'Acl + ||H'h|| sigma'E ("block")."""
    if uncertainty not in UNCERTAINTIES:
        raise TerminalSetError(f"uncertainty must be one of {UNCERTAINTIES}, got "
                               f"{uncertainty!r}")
    if uncertainty == "box":
        V = np.stack(box_vertices(F, G, H, Ex, Eu, Kf))  # (2^q, n, n)
        return lambda h: h @ V
    Acl = F - G @ Kf
    E = Ex - Eu @ Kf
    q = H.shape[1]
    if q == 0 or not np.any(H) or not np.any(E):
        return lambda h: (h @ Acl)[None]
    SE = _norm_bound_rows(q) @ E
    return lambda h: (h @ Acl)[None] + np.linalg.norm(H.T @ h) * SE


BLOCK_DIRECTIONS = 8  # directions of the polygon bounding the 2-norm for two channels


def _norm_bound_rows(q: int) -> np.ndarray:
    """Rows S with ||y||_2 <= max_i S_i y for every y in R^q: the sign vectors (the 1-norm,
    exact for q = 1) or, for q = 2, BLOCK_DIRECTIONS directions c_i on the circle scaled by
    1 / cos(pi / BLOCK_DIRECTIONS) (the circumscribed polygon: within 8 % of the norm instead
    of the 1-norm's 41 %)."""
    if q == 2:
        M = BLOCK_DIRECTIONS
        ang = 2.0 * np.pi * np.arange(M) / M
        return np.stack([np.cos(ang), np.sin(ang)], axis=1) / np.cos(np.pi / M)
    return np.array(list(itertools.product((-1.0, 1.0), repeat=q)))


def _w_shift(W: np.ndarray | None, h: np.ndarray) -> float:
    """max over ||d||_2 <= 1 of h'W d = ||W'h||_2 (0 without an additive channel)."""
    return 0.0 if W is None or W.size == 0 else float(np.linalg.norm(W.T @ h))


class _LP:
    """max h'x s.t. A x <= b on one HiGHS model (rows added in place, objectives changed):
    much cheaper than a fresh LP per objective."""

    def __init__(self, n: int, A: np.ndarray, b: np.ndarray,
                 fixed: dict[int, float] | None = None) -> None:
        import highspy

        self._hp = highspy
        self.n = n
        self.h = highspy.Highs()
        self.h.setOptionValue("output_flag", False)
        inf = highspy.kHighsInf
        lo, hi = np.full(n, -inf), np.full(n, inf)
        for j, val in (fixed or {}).items():  # parameters held at their value
            lo[j] = hi[j] = val
        self.h.addVars(n, lo, hi)
        self.h.changeObjectiveSense(highspy.ObjSense.kMaximize)
        self.idx = np.arange(n, dtype=np.int32)
        self.nrows = 0
        self.b: list[float] = []
        self.add(A, b)

    def add(self, A: np.ndarray, b: np.ndarray) -> None:
        inf = self._hp.kHighsInf
        for row, bi in zip(np.atleast_2d(A), np.atleast_1d(b), strict=True):
            self.h.addRow(-inf, float(bi), self.n, self.idx, row.astype(float))
            self.b.append(float(bi))
            self.nrows += 1

    def relax(self, i: int, on: bool) -> None:
        """Switch row i off (upper bound +inf) or back on."""
        self.h.changeRowBounds(i, -self._hp.kHighsInf, self._hp.kHighsInf if on else self.b[i])

    def max(self, c: np.ndarray) -> tuple[int, float]:
        """(status, value): 0 solved, 2 infeasible, 3 unbounded."""
        self.h.changeColsCost(self.n, self.idx, c.astype(float))
        self.h.run()
        st = self.h.getModelStatus()
        M = self._hp.HighsModelStatus
        if st not in (M.kOptimal, M.kInfeasible, M.kUnbounded, M.kUnboundedOrInfeasible):
            # the warm-started simplex can stop without a verdict ("Unknown": seen after many
            # rows were added in place); once more from a cold start before giving up
            self.h.clearSolver()
            self.h.run()
            st = self.h.getModelStatus()
        if st == M.kOptimal:
            return 0, float(self.h.getInfo().objective_function_value)
        if st == M.kInfeasible:
            return 2, np.nan
        if st in (M.kUnbounded, M.kUnboundedOrInfeasible):
            return 3, np.inf
        raise TerminalSetError(f"LP failed: {self.h.modelStatusToString(st)}")


def _normalize(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nrm = np.linalg.norm(A, axis=1)
    keep = nrm > 1e-12
    if np.any(~keep & (b[: len(nrm)] < -1e-12)):
        raise TerminalSetEmpty("a constraint row 0 x <= b with b < 0: the constraint set is empty")
    return A[keep] / nrm[keep, None], b[keep] / nrm[keep]


def _chebyshev(A: np.ndarray, b: np.ndarray, fixed: dict[int, float] | None = None) -> float:
    """Radius of the largest ball in {A x <= b} (in the coordinates not ``fixed``, the fixed
    ones at their values); -inf if empty."""
    if fixed:
        idx = np.array(sorted(fixed))
        b = b - A[:, idx] @ np.array([fixed[j] for j in idx])
        A = np.delete(A, idx, axis=1)
    n = A.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    Aub = np.hstack([A, np.linalg.norm(A, axis=1, keepdims=True)])
    res = linprog(c, A_ub=Aub, b_ub=b, bounds=[(None, None)] * n + [(0, None)], method="highs")
    if res.status == 2:
        return -np.inf
    if res.status == 3:
        return np.inf
    return float(res.x[-1]) if res.status == 0 else -np.inf


def remove_redundant(A: np.ndarray, b: np.ndarray, tol: float,
                     fixed: dict[int, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drop the rows implied by the others (one LP per row)."""
    keep = np.ones(A.shape[0], dtype=bool)
    lp = _LP(A.shape[1], A, b, fixed)
    for i in range(A.shape[0]):
        lp.relax(i, True)
        st, val = lp.max(A[i])
        if st == 0 and val <= b[i] + tol:
            keep[i] = False  # implied by the others: leave it off
        else:
            lp.relax(i, False)
    return A[keep], b[keep]


def verify_invariance(A: np.ndarray, b: np.ndarray, vertices, Cx: np.ndarray,
                      c: np.ndarray, fixed: dict[int, float] | None = None,
                      W: np.ndarray | None = None) -> dict[str, float]:
    """The a-posteriori figures of a candidate set (see the module docstring). ``vertices``:
    the vertex matrices, or a :func:`mapped_rows` map; ``fixed`` parameters at their value."""
    mapped = vertices if callable(vertices) else (lambda h: [h @ Av for Av in vertices])
    worst = -np.inf
    lp = _LP(A.shape[1], A, b, fixed)
    for i in range(A.shape[0]):
        for row in mapped(A[i]):
            st, val = lp.max(row)
            if st != 0:
                return {"invariance_max": np.inf, "inside_constraints_max": np.nan,
                        "chebyshev_radius": _chebyshev(A, b, fixed)}
            worst = max(worst, val - (b[i] - _w_shift(W, A[i])))
    inside = -np.inf
    for i in range(Cx.shape[0]):
        st, val = lp.max(Cx[i])
        inside = max(inside, (val - c[i]) if st == 0 else np.inf)
    return {"invariance_max": float(worst), "inside_constraints_max": float(inside),
            "chebyshev_radius": _chebyshev(A, b, fixed)}


def rpi_polytope(F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
                 Kf: np.ndarray, Mx: np.ndarray, Mu: np.ndarray, o: np.ndarray,
                 extra_A: np.ndarray | None = None, extra_b: np.ndarray | None = None,
                 max_iter: int = 60, tol: float = 1e-9, uncertainty: str = "box",
                 max_rows: int = 2000, fixed: dict[int, float] | None = None,
                 max_lps: int = DEFAULT_MAX_LPS, W: np.ndarray | None = None) -> TerminalSet:
    """Maximal robust positively invariant polytope of x+ = A(delta) x, u = -Kf x, inside
    {(Mx - Mu Kf) x <= o} (and ``extra_A x <= extra_b``, e.g. a bounding box or the constant
    state's x_n = 1 as two rows). Rows of o beyond 1e9 are no constraint. ``uncertainty``:
    "box" (diagonal delta) or "block" (||D||_2 <= 1), see the module docstring. More than
    ``max_iter`` iterations, ``max_rows`` rows or ``max_lps`` redundancy LPs (one per mapped
    candidate row): :class:`TerminalSetBudgetExceeded` (not finitely determined in practice,
    or too slowly for a design-time computation). Counts, not a clock: the same answer on any
    machine under any load.
    ``fixed`` {state index: value}: states that are parameters (the closed loop keeps them,
    e.g. a constant state 1): the set is the slice at those values, its LPs hold them there
    and its interior is that of the slice (a set per parameter value). ``W`` (n, p): the
    additive channel W d, ||d||_2 <= 1: the pre-set of h'x <= b is that of
    h'x <= b - ||W'h||_2."""
    Kf = np.atleast_2d(np.asarray(Kf, dtype=float))
    o = np.asarray(o, dtype=float).reshape(-1)
    fin = o < 1e9
    Cx = (Mx - Mu @ Kf)[fin]
    c = o[fin]
    if extra_A is not None:
        assert extra_b is not None
        Cx = np.vstack([Cx, extra_A])
        c = np.concatenate([c, np.asarray(extra_b, dtype=float).reshape(-1)])
    Cx, c = _normalize(Cx, c)
    vertices = box_vertices(F, G, H, Ex, Eu, Kf) if uncertainty == "box" else []
    mapped = mapped_rows(F, G, H, Ex, Eu, Kf, uncertainty)
    fixed = dict(fixed or {})
    for j in fixed:  # a parameter must be kept by every vertex of the loop
        ej = np.zeros(F.shape[0])
        ej[j] = 1.0
        if any(np.abs(row - ej).max() > 1e-12 for row in mapped(ej)):
            raise TerminalSetError(f"state {j} is not kept by the closed loop: it cannot be a "
                                   "fixed parameter")
    if _chebyshev(Cx, c, fixed) < 0:
        raise TerminalSetEmpty("the constraint set under the terminal feedback is empty")
    A, b = Cx.copy(), c.copy()
    new_A, new_b = A.copy(), b.copy()
    lp = _LP(A.shape[1], A, b, fixed)
    lps = 0
    for it in range(1, max_iter + 1):
        add_A, add_b = [], []
        for h, bh in zip(new_A, new_b, strict=True):
            bw = bh - _w_shift(W, h)
            for row in mapped(h):
                nr = np.linalg.norm(row)
                if nr <= 1e-12:
                    if bw < -tol:
                        raise TerminalSetEmpty("a mapped row 0 x <= b with b < 0")
                    continue
                row, rb = row / nr, bw / nr
                if lps >= max_lps:
                    raise TerminalSetBudgetExceeded(
                        f"the pre-set iteration needs more than max_lps={max_lps} LPs "
                        f"(iteration {it}, {A.shape[0] + len(add_A)} rows)")
                lps += 1
                st, val = lp.max(row)
                if st == 2:
                    raise TerminalSetEmpty(f"the pre-set iteration emptied the set at "
                                           f"iteration {it}")
                if st == 0 and val <= rb + tol * max(1.0, abs(rb)):
                    continue  # redundant
                add_A.append(row[None])
                add_b.append(rb)
                lp.add(row[None], np.array([rb]))  # later candidates are checked against it
        if not add_A:
            A, b = remove_redundant(A, b, tol, fixed)
            chk = verify_invariance(A, b, mapped, Cx, c, fixed, W)
            r = chk["chebyshev_radius"]
            if not r > 0:
                raise TerminalSetEmpty(f"the invariant set has no interior (Chebyshev radius "
                                       f"{r:.3g})")
            if not (chk["invariance_max"] <= 1e3 * tol * max(1.0, float(np.abs(b).max()))
                    and chk["inside_constraints_max"] <= 1e3 * tol * max(1.0,
                                                                         float(np.abs(c).max()))):
                raise TerminalSetError(f"a-posteriori check failed: {chk}")
            return TerminalSet(A=A, b=b, Kf=Kf, vertices=vertices, iterations=it, lps=lps,
                               check=chk, uncertainty=uncertainty, fixed=fixed)
        new_A = np.vstack(add_A)
        new_b = np.array(add_b)
        A = np.vstack([A, new_A])
        b = np.concatenate([b, new_b])
        if _chebyshev(A, b, fixed) < 0:
            raise TerminalSetEmpty(f"the pre-set iteration emptied the set at iteration {it}")
        if A.shape[0] > 400:  # keep the LPs small
            A, b = remove_redundant(A, b, tol, fixed)
            lp = _LP(A.shape[1], A, b, fixed)
        if A.shape[0] > max_rows:
            raise TerminalSetBudgetExceeded(f"the pre-set iteration has {A.shape[0]} rows after "
                                            f"{it} iterations (more than max_rows={max_rows})")
    raise TerminalSetBudgetExceeded(
        f"the pre-set iteration did not converge in {max_iter} iterations ({A.shape[0]} rows): "
        "the closed loop under the terminal feedback is not robustly contractive enough for a "
        "finitely determined set")


@dataclass
class TerminalRows:
    """Rows nom_x x0 + nom_v v + coef @ phi <= t of a terminal constraint T x_N <= t.

    nom_x (nT, n), nom_v (nT, N m) (v stacked by step as in :mod:`.condensed`), coef (nT, N)
    the tightening per disturbance bound phi_j (j = 0..N-1, user units of the rows), t (nT,),
    const (nT,) the additive channel's constant tightening (0 without one)."""

    nom_x: np.ndarray
    nom_v: np.ndarray
    coef: np.ndarray
    t: np.ndarray
    const: np.ndarray | None = None


def terminal_rows(design, T: np.ndarray, t: np.ndarray) -> TerminalRows:
    """The rows of T x_N <= t on the nominal z_N with their margins (module docstring), for a
    :class:`gcmpc_fmu.gcmpc.Design` (its K, theta, Cphi and system)."""
    s = design.system
    F, G, H, Ex, Eu = s.F, s.G, s.H, s.Ex, s.Eu
    N, n, m = design.N, s.n, s.m
    K, Kt = design.K, design.Kt
    # nominal z_N = Zx x0 + Zv v
    Zx = np.eye(n)
    Zv = np.zeros((n, N * m))
    for k in range(N):
        Acl = F - G @ K[k]
        Zx = Acl @ Zx
        Zv = Acl @ Zv
        Zv[:, k * m:(k + 1) * m] += G
    # Gamma[i, j] = ||T_i Phi_e(N, j+1) H||_2, Phi_e(N, j+1) = Ae_{N-1} ... Ae_{j+1}
    T = np.atleast_2d(np.asarray(T, dtype=float))
    gam = np.zeros((T.shape[0], N))
    if H.shape[1] and np.any(H) and (np.any(Ex) or np.any(Eu)):
        for j in range(N):
            PH = H.copy()
            for k in range(j + 1, N):
                PH = (F - G @ Kt[k]) @ PH
            gam[:, j] = np.linalg.norm(T @ PH, axis=1)
    coef = gam @ design.margins.Cphi
    # the additive channel (as in margins.py at k = N): its own part of T e_N plus the H
    # channel's, whose bounds grow by w_const
    const = np.zeros(T.shape[0])
    W = _additive(s)
    if W is not None:
        for j in range(N):
            PW = W.copy()
            for k in range(j + 1, N):
                PW = (F - G @ Kt[k]) @ PW
            const += np.linalg.norm(T @ PW, axis=1)
        wc = getattr(design.margins, "w_const", None)
        if wc is not None:
            const += gam @ (design.margins.Cphi @ wc)
    return TerminalRows(nom_x=T @ Zx, nom_v=T @ Zv, coef=coef, t=np.asarray(t, float).copy(),
                        const=const)


def constrained_states(design) -> np.ndarray:
    """The states that the constraint rows see, directly or through the open-loop dynamics
    (F, and the uncertainty H (Ex x)): the smallest set S containing the states of the rows'
    Mx columns with every state whose F or H Ex column reaches S. The others (e.g. the
    vehicle's driver-reference states) never move a constrained state."""
    s = design.system
    dep = (np.abs(s.F) + np.abs(s.H) @ np.abs(s.Ex)) > 0  # dep[i, j]: x_j moves x_i+
    inside = np.any(design.Mx != 0, axis=0)
    while True:
        grown = inside | np.any(dep[inside], axis=0)
        if np.array_equal(grown, inside):
            return np.flatnonzero(inside)
        inside = grown


def rate_augmented(F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray,
                   Eu: np.ndarray, Kf: np.ndarray, Mx: np.ndarray, Mu: np.ndarray,
                   o: np.ndarray, du_max: np.ndarray, W: np.ndarray | None = None,
                   Kp: np.ndarray | None = None):
    """The system and rows in the state xi = (x, p), p the previous input (module docstring,
    "Rate-aware set"): x+ = F x + G u + H D (Ex x + Eu u), p+ = u, the rows of (Mx, Mu, o)
    plus -du_max <= u - p <= du_max, and the terminal law [Kf, Kp] (u = -Kf x - Kp p; Kp
    None: 0, the law does not see the previous input). Returns
    (F, G, H, Ex, Eu, Kf, Mx, Mu, o, W) of the augmented system."""
    n, m = G.shape
    du = np.broadcast_to(np.asarray(du_max, dtype=float).reshape(-1), (m,)).copy()
    if not np.all(du >= 0) or not np.all(np.isfinite(du)):
        raise TerminalSetError(f"the rate bound of a rate-aware set must be finite and >= 0, "
                               f"got {du}")
    Fa = np.block([[F, np.zeros((n, m))], [np.zeros((m, n + m))]])
    Ga = np.vstack([G, np.eye(m)])
    Ha = np.vstack([H, np.zeros((m, H.shape[1]))])
    Exa = np.hstack([Ex, np.zeros((Ex.shape[0], m))])
    Kfa = np.hstack([np.atleast_2d(Kf), np.zeros((m, m)) if Kp is None
                     else np.atleast_2d(np.asarray(Kp, dtype=float))])
    Mxa = np.block([[Mx, np.zeros((Mx.shape[0], m))],
                    [np.zeros((m, n)), -np.eye(m)], [np.zeros((m, n)), np.eye(m)]])
    Mua = np.vstack([Mu, np.eye(m), -np.eye(m)])
    oa = np.concatenate([np.asarray(o, dtype=float).reshape(-1), du, du])
    Wa = None if W is None else np.vstack([W, np.zeros((m, W.shape[1]))])
    return Fa, Ga, Ha, Exa, Eu, Kfa, Mxa, Mua, oa, Wa


def design_terminal_set(design, uncertainty: str = "block", Kf: np.ndarray | None = None,
                        fixed: dict[int, float] | None = None, max_iter: int = 60,
                        max_lps: int = DEFAULT_MAX_LPS, du_max: object | None = None,
                        o: np.ndarray | None = None,
                        Kp: np.ndarray | None = None) -> TerminalSet:
    """The maximal RPI polytope of a :class:`gcmpc_fmu.gcmpc.Design` inside its constraints
    (its Mx, Mu, o) under the terminal feedback ``Kf``. Default: the design's last gain
    K_{N-1} (the constant gain of ``design="lmi"``) with its columns of the states outside
    :func:`constrained_states` set to 0, so that the set is a cylinder over those states
    (whatever their value: e.g. the driver-reference states and the held driver input of the
    vehicle, which the terminal law then does not track). ``fixed`` {state: value}: parameter
    states (e.g. a constant state 1), see :func:`rpi_polytope`. ``du_max`` (scalar or (m,)):
    a rate-aware set in (x, u_prev) that also keeps |u - u_prev| <= du_max under the law
    (:func:`rate_augmented`; ``ts.rate`` holds it; ``ts.Kf`` stays the (m, n) law). ``o``:
    bounds instead of the design's (e.g. the smallest over the speeds a design serves).
    ``Kp`` (m, m): with ``du_max``, the law's feedback of the previous input
    (u = -Kf x - Kp u_prev; ``ts.Kp``).
    ``max_iter`` / ``max_lps``: the deterministic budget of :func:`rpi_polytope`.
    Raises :class:`TerminalSetEmpty` / :class:`TerminalSetBudgetExceeded` /
    :class:`TerminalSetError` naming why there is none."""
    s = design.system
    if Kf is None:
        Kf = design.K[-1].copy()
        outside = np.setdiff1d(np.arange(s.n), constrained_states(design))
        Kf[:, outside] = 0.0
    Kf = np.atleast_2d(np.asarray(Kf, dtype=float))
    o = design.o if o is None else np.asarray(o, dtype=float)
    if du_max is None:
        return rpi_polytope(s.F, s.G, s.H, s.Ex, s.Eu, Kf, design.Mx, design.Mu, o,
                            max_iter=max_iter, uncertainty=uncertainty, fixed=fixed,
                            max_lps=max_lps, W=_additive(s))
    Fa, Ga, Ha, Exa, Eua, Kfa, Mxa, Mua, oa, Wa = rate_augmented(
        s.F, s.G, s.H, s.Ex, s.Eu, Kf, design.Mx, design.Mu, o, np.asarray(du_max, float),
        _additive(s), Kp)
    ts = rpi_polytope(Fa, Ga, Ha, Exa, Eua, Kfa, Mxa, Mua, oa, max_iter=max_iter,
                      uncertainty=uncertainty, fixed=fixed, max_lps=max_lps, W=Wa)
    ts.Kf = Kf
    ts.Kp = None if Kp is None else np.atleast_2d(np.asarray(Kp, dtype=float))
    ts.rate = oa[-s.m:].copy()
    return ts


def _additive(s) -> np.ndarray | None:
    """The system's additive channel W, None when it has none."""
    W = getattr(s, "W", None)
    return W if W is not None and W.size and np.any(W) else None


def terminal_extra_rows(design, ts: TerminalSet) -> ExtraRows:
    """The rows of x_N in ``ts`` on the nominal z_N with their margins, as the online
    problem's :class:`~gcmpc_fmu.gcmpc.condensed.ExtraRows` (step N). A rate-aware set
    (``ts.rate``): the rows of (x_N, u_{N-1}) in it (the true u_{N-1} with its error
    feedback -Kt_{N-1} e_{N-1}), followed by the robust rate rows of :func:`rate_extra_rows`
    on the plan's steps 1..N-1."""
    n, N = design.system.n, design.N
    if ts.rate is None:
        rows = terminal_rows(design, ts.A, ts.b)
        return ExtraRows(nom_x=rows.nom_x, nom_v=rows.nom_v, coef=rows.coef, o=rows.t,
                         step=np.full(rows.t.size, N, dtype=int), const=rows.const)
    rows = affine_rows(design, [("x", N, ts.A[:, :n]), ("u", N - 1, ts.A[:, n:])], ts.b)
    term = ExtraRows(nom_x=rows.nom_x, nom_v=rows.nom_v, coef=rows.coef, o=rows.t,
                     step=np.full(rows.t.size, N, dtype=int), const=rows.const)
    rate = rate_extra_rows(design, ts.rate)
    return term if rate is None else term.stack(rate)


def rate_extra_rows(design, du_max: object) -> ExtraRows | None:
    """Robust rate rows -du_max <= u_k - u_{k-1} <= du_max on the TRUE inputs of steps
    k = 1..N-1 (u_k = -K_k z_k + v_k - Kt_k e_k: nominal part plus the margins of the error
    feedback), as :class:`ExtraRows` (step k). With them (and a rate-aware terminal set) the
    shifted plan's first input keeps the next solve's rate bound |u_0 - u_prev| <= du_max
    (module docstring, "Rate-aware set"). None for N = 1."""
    N, m = design.N, design.system.m
    du = np.broadcast_to(np.asarray(du_max, dtype=float).reshape(-1), (m,))
    parts = []
    eye = np.eye(m)
    for k in range(1, N):
        for sgn in (1.0, -1.0):
            r = affine_rows(design, [("u", k, sgn * eye), ("u", k - 1, -sgn * eye)], du)
            parts.append(ExtraRows(nom_x=r.nom_x, nom_v=r.nom_v, coef=r.coef, o=r.t,
                                   step=np.full(m, k, dtype=int), const=r.const))
    if not parts:
        return None
    out = parts[0]
    for p in parts[1:]:
        out = out.stack(p)
    return out


def affine_rows(design, terms, t: np.ndarray) -> TerminalRows:
    """Rows sum over ``terms`` of M x_k (kind "x", k = 0..N) or M u_k (kind "u",
    k = 0..N-1) <= t on the TRUE trajectory, as nominal rows plus margins: terms
    [(kind, k, M (r, n) or (r, m))]. The true x_k = z_k + e_k, u_k = -K_k z_k + v_k - Kt_k e_k,
    e_k = sum_{j<k} Phi_e(k, j+1) H w_j (+ the additive channel), so the coefficient of the
    bound phibar_j is ||sum_terms M P_term(j) H||_2 with P = Phi_e(k, j+1) (x) or
    -Kt_k Phi_e(k, j+1) (u), j < k: the form of :func:`terminal_rows` (which is the single
    term ("x", N, T))."""
    s = design.system
    F, G, H = s.F, s.G, s.H
    N, n, m = design.N, s.n, s.m
    K, Kt = design.K, design.Kt
    Zx = [np.eye(n)]
    Zv = [np.zeros((n, N * m))]
    for k in range(N):
        Acl = F - G @ K[k]
        zv = Acl @ Zv[k]
        zv[:, k * m:(k + 1) * m] += G
        Zx.append(Acl @ Zx[k])
        Zv.append(zv)
    t = np.asarray(t, dtype=float).reshape(-1)
    r = t.size
    nom_x = np.zeros((r, n))
    nom_v = np.zeros((r, N * m))
    for kind, k, M in terms:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        if kind == "x":
            nom_x += M @ Zx[k]
            nom_v += M @ Zv[k]
        else:
            nom_x += -M @ K[k] @ Zx[k]
            nom_v += -M @ K[k] @ Zv[k]
            nom_v[:, k * m:(k + 1) * m] += M

    def phi_e(k: int, j: int, B: np.ndarray) -> np.ndarray:
        P = B.copy()
        for i in range(j + 1, k):
            P = (F - G @ Kt[i]) @ P
        return P

    def through(j: int, B: np.ndarray) -> np.ndarray:
        acc = np.zeros((r, B.shape[1]))
        for kind, k, M in terms:
            if j >= k:
                continue
            P = phi_e(k, j, B)
            acc += np.atleast_2d(M) @ (P if kind == "x" else -Kt[k] @ P)
        return acc

    gam = np.zeros((r, N))
    if H.shape[1] and np.any(H) and (np.any(s.Ex) or np.any(s.Eu)):
        for j in range(N):
            gam[:, j] = np.linalg.norm(through(j, H), axis=1)
    coef = gam @ design.margins.Cphi
    const = np.zeros(r)
    W = _additive(s)
    if W is not None:
        for j in range(N):
            const += np.linalg.norm(through(j, W), axis=1)
        wc = getattr(design.margins, "w_const", None)
        if wc is not None:
            const += gam @ (design.margins.Cphi @ wc)
    return TerminalRows(nom_x=nom_x, nom_v=nom_v, coef=coef, t=t.copy(), const=const)
