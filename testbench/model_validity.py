"""The bench's check of the one-step guarantee's precondition (issue #11 item 5).

The controller's guarantee for one step assumes that the plant's next state lies in the model's
one-step prediction set

    X+(x, u) = { F x + G u + H d : |d_i| <= |(Ex x + Eu u)_i| for every channel i }

(the diagonal uncertainty box of :mod:`gcmpc_fmu.afi`: three scalar channels with |delta_i| <= 1,
so d_i = delta_i (Ex x + Eu u)_i). The bench takes the model the controller used at step k (its
F, G, H, Ex, Eu, the state x and the input u it planned with: :meth:`one_step_model` of the
controller), and the plant's measured state at step k + 1, and computes

    r = x+ - F x - G u                     (residual, on the measured rows only)
    ratio = min { s : H d = r, |d_i| <= s |(Ex x + Eu u)_i| }

the smallest scaling of the box that explains the residual, in units of the set's bound. The
solutions of H d = r are d = d0 + N t (N a basis of the null space of H on the measured rows);
with one null direction (the vehicle: 3 channels in 2 rows) the ratio is the minimum over t of
the convex piecewise-linear max_i |d0_i + N_i t| / b_i, attained at one of its breakpoints
(a term's zero or two terms crossing), evaluated exactly; otherwise a small LP (scipy's HiGHS)
computes it. ratio <= 1 is inside the set. (H has more columns than measured rows
for the vehicle, 3 channels in the 2 rows vy and r, so H^+ r, the minimum-norm explanation, is
not the test: another d with H d = r may fit the box; the LP finds the best one.) A residual
outside range(H) (relative to ||r||, beyond ``RANGE_TOL``) is outside the set for any scaling:
ratio = inf. First of all, with two measured rows whose scaled channels g_i = b_i h_i span the
plane (the vehicle's usual case, always with an additive channel), the set is a zonotope in the
plane and the ratio its gauge at r, in closed form: its edges are parallel to the generators,
so ratio = max_i |n_i' r| / sum_j |n_i' g_j| with n_i perpendicular to g_i (exact; checked
against the LP in the tests).

With an additive channel (the box's per-row bounds, ``W_box``: columns w_j with |t_j| <= 1)
the set is X+(x, u) + {W_box t : |t_j| <= 1} and the ratio scales both parts:
min { s : H d + W_box t = r, |d_i| <= s |(Ex x + Eu u)_i|, |t_j| <= s }, the same LP with the
extra columns (the controller's library channel W d, ||d||_2 <= 1, contains this box:
:func:`gcmpc_fmu.afi.additive_matrices`; inside the box is therefore inside the controller's set).

Units: those of the design, i.e. the controller's: state SI (m/s, rad/s; the constant state 1),
input u = Fyf / force_scale (kN by default). The ratio does not depend on the units.

Summary (``summary.json["model_validity"]``): ``steps`` the checked steps (the controller ran
its model at step k and the run reached k + 1), ``steps_outside`` those with ratio > 1 + TOL,
``max_excess`` max(ratio - 1, 0) over the steps with a finite ratio (in units of the set's
bound), ``steps_unexplained`` the steps whose residual no scaling of the set explains (ratio inf:
outside range(H), or along a channel whose bound is 0 at that step, e.g. the front channel at
u = 0; counted in ``steps_outside`` too), ``max_ratio`` the largest finite ratio, ``rows`` the
state names checked. (All finite: the summary is strict JSON.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog

__all__ = ["TOL", "ModelValidity", "OneStepModel", "prediction_ratio"]

TOL = 1e-6  # ratio tolerance for "outside" (the LP's own accuracy is ~1e-9)
RANGE_TOL = 1e-9  # relative residual outside range(H) still counted as inside it


@dataclass(frozen=True)
class OneStepModel:
    """The model a controller used for one step: x+ in {F x + G u + H d : |d_i| <= |y_i|},
    y = Ex x + Eu u.

    ``rows``: indices of the state entries the plant measures (the others are controller
    internal, e.g. the reference states); ``names`` their names."""

    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    Ex: np.ndarray
    Eu: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rows: tuple[int, ...]
    names: tuple[str, ...] = ()
    W_box: np.ndarray | None = None  # (n, p) additive channel's box, |t_j| <= 1 (None: none)


def prediction_ratio(F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
                     x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                     rows: tuple[int, ...] | None = None,
                     W_box: np.ndarray | None = None) -> float:
    """The smallest s with x_next - F x - G u = H d + W_box t, |d_i| <= s |(Ex x + Eu u)_i|,
    |t_j| <= s on ``rows`` (``W_box`` None: no additive part).

    ``x_next`` has the entries of ``rows`` (all states when None). Returns 0 for an exact
    nominal prediction, inf when no d explains the residual (outside range(H), or a nonzero
    residual with a zero bound)."""
    idx = np.arange(F.shape[0]) if rows is None else np.asarray(rows, dtype=int)
    return _ratio(_structure(H, idx, W_box), F, G, Ex, Eu, x, u, x_next, idx)


@dataclass(frozen=True)
class _HStructure:
    """What the ratio needs of H (and the additive box W_box) on the measured rows, computed
    once per design: the columns Hr = [H, W_box] on the rows, the number of additive columns p
    (bound 1 each), and the null direction of Hr when the null space has dimension one (else
    None: the LP)."""

    Hr: np.ndarray
    p: int
    null: np.ndarray | None


def _structure(H: np.ndarray, idx: np.ndarray, W_box: np.ndarray | None = None) -> _HStructure:
    Hr = H[idx]
    p = 0
    if W_box is not None and W_box.size:  # the additive columns, each with the bound 1
        Hr = np.hstack([Hr, W_box[idx]])
        p = W_box.shape[1]
    q = Hr.shape[1]
    if q == 0:
        return _HStructure(Hr, p, None)
    _, sv, vt = np.linalg.svd(Hr)
    rank = int(np.sum(sv > sv[0] * 1e-12)) if sv.size else 0
    return _HStructure(Hr, p, vt[-1] if q - rank == 1 else None)


def _ratio(st: _HStructure, F: np.ndarray, G: np.ndarray, Ex: np.ndarray, Eu: np.ndarray,
           x: np.ndarray, u: np.ndarray, x_next: np.ndarray, idx: np.ndarray) -> float:
    """:func:`prediction_ratio` with the structure of [H, W_box] given."""
    r = np.asarray(x_next, dtype=float).reshape(-1) - (F @ x + G @ u)[idx]
    Hr = st.Hr
    b = np.abs(Ex @ x + Eu @ u)
    if st.p:
        b = np.concatenate([b, np.ones(st.p)])
    rn = float(np.linalg.norm(r))
    if rn == 0.0:
        return 0.0
    scale = max(rn, 1e-300)
    if Hr.shape[1] == 0:
        return math.inf
    # residual outside range(H): no d at all
    d_ls, *_ = np.linalg.lstsq(Hr, r, rcond=None)
    if np.linalg.norm(Hr @ d_ls - r) > RANGE_TOL * scale:
        return math.inf
    if Hr.shape[0] == 2:  # two measured rows: the closed form (None when it does not apply)
        z = _ratio_2d(Hr, r, b)
        if z is not None:
            return z
    if st.null is not None:
        return _ratio_on_a_line(d_ls, st.null, b)
    return _ratio_lp(Hr, r, b)


def _ratio_2d(Hr: np.ndarray, r: np.ndarray, b: np.ndarray) -> float | None:
    """Two measured rows, generators g_i = b_i h_i spanning the plane: the set is the zonotope
    Z = sum_i [-g_i, g_i] and the ratio its gauge at r. A 2-D zonotope's edges are parallel to
    its generators, so with n_i perpendicular to g_i (support h_Z(n) = sum_j |n'g_j|)

        ratio = max_i |n_i' r| / sum_j |n_i' g_j|

    (exact; None when the generators do not span the plane: the caller's other paths). A
    bound below ``RANGE_TOL`` of the largest counts as zero, as there. Computed on Python
    floats by :func:`_gauge_2d` (the one implementation, also the per-step :class:`_Plane`'s)."""
    h0, h1 = Hr[0].tolist(), Hr[1].tolist()
    nz = [a != 0.0 or c != 0.0 for a, c in zip(h0, h1, strict=True)]
    return _gauge_2d(h0, h1, nz, float(r[0]), float(r[1]), b.tolist())


def _gauge_2d(h0: list[float], h1: list[float], nz: list[bool], r0: float, r1: float,
              b: list[float]) -> float | None:
    """:func:`_ratio_2d` on floats: the rows (h0, h1) of [H, W_box], which of their columns
    are nonzero (``nz``), the residual (r0, r1) and every column's bound ``b``."""
    bmax = max(b) if b else 0.0
    if not bmax > 0.0 or math.isnan(sum(b)):  # (bounds >= 0: NaN iff one is NaN)
        return None
    cut = RANGE_TOL * bmax
    g0: list[float] = []
    g1: list[float] = []
    for i, bi in enumerate(b):
        if bi > cut and nz[i]:
            g0.append(h0[i] * bi)
            g1.append(h1[i] * bi)
    m = len(g0)
    if m < 2:
        return None
    nrm2 = max(a * a + c * c for a, c in zip(g0, g1, strict=True))
    den = [0.0] * m
    cmax = 0.0
    for i in range(m):
        ni0, ni1 = -g1[i], g0[i]  # n_i perpendicular to g_i
        s = 0.0
        for j in range(m):
            v = abs(ni0 * g0[j] + ni1 * g1[j])  # |n_i' g_j| = |g_i x g_j|
            s += v
            if v > cmax:
                cmax = v
        den[i] = s
    if cmax <= 1e-12 * nrm2:
        return None  # all generators parallel: a segment, not a polygon
    dcut = 1e-12 * max(den)
    best = -math.inf
    for i in range(m):
        if den[i] > dcut:
            v = abs(-g1[i] * r0 + g0[i] * r1) / den[i]
            if v > best:
                best = v
    return best


def _ratio_on_a_line(d0: np.ndarray, n: np.ndarray, b: np.ndarray) -> float:
    """min over t of max_i |d0_i + n_i t| / b_i, with d_i = 0 required where b_i = 0 (inf when
    that cannot be met); a bound below ``RANGE_TOL`` of the largest counts as zero (the LP's
    feasibility tolerance has the same effect).

    On Python floats, the operations of the array form (:func:`_ratio_on_a_line_arrays`, used
    when an entry is not finite) in the same order: the same result, bit for bit, at a fraction
    of the cost for three channels (``tests/test_model_validity.py`` checks the equality)."""
    dl, nl, bl = d0.tolist(), n.tolist(), b.tolist()
    if not all(-math.inf < v < math.inf for v in (*dl, *nl, *bl)):
        return _ratio_on_a_line_arrays(d0, n, b)
    scale = max(abs(v) for v in dl) + 1.0
    bmax = RANGE_TOL * max(bl)
    zero = [bi <= bmax for bi in bl]
    t_fixed: float | None = None
    for i, zi in enumerate(zero):  # a channel with a zero bound: d_i = 0 exactly
        if not zi:
            continue
        if abs(nl[i]) > 1e-12:
            ti = -dl[i] / nl[i]
            if t_fixed is not None and abs(ti - t_fixed) > RANGE_TOL * (1.0 + abs(t_fixed)):
                return math.inf
            t_fixed = ti
        elif abs(dl[i]) > RANGE_TOL * scale:
            return math.inf
    w = [0.0 if zi else 1.0 / bi for zi, bi in zip(zero, bl, strict=True)]
    terms = list(zip(w, dl, nl, strict=True))
    if t_fixed is not None:
        return _max_term(terms, t_fixed)
    live = [i for i in range(len(bl)) if not zero[i] and abs(nl[i]) > 0.0]
    if not live:  # the null direction moves no bounded channel
        return _max_term(terms, 0.0)
    a = [w[i] * dl[i] for i in live]  # the terms |a_i + c_i t|
    c = [w[i] * nl[i] for i in live]
    cand = [-a[i] / c[i] for i in range(len(live))]
    for i in range(len(live)):
        for j in range(i + 1, len(live)):
            for sgn in (1.0, -1.0):  # a_i + c_i t = +-(a_j + c_j t)
                den = c[i] - sgn * c[j]
                if den != 0.0:
                    cand.append((sgn * a[j] - a[i]) / den)
    best = math.inf
    for t in cand:  # min over the candidates of max over the terms, loops written out
        g = 0.0
        for wi, di, ni in terms:
            v = wi * abs(di + ni * t)
            if v > g:
                g = v
        if g < best:
            best = g
    return best


def _max_term(terms: list[tuple[float, float, float]], t: float) -> float:
    """max_i w_i |d0_i + n_i t| (terms (w_i, d0_i, n_i), all finite)."""
    return max(wi * abs(di + ni * t) for wi, di, ni in terms)


def _ratio_on_a_line_arrays(d0: np.ndarray, n: np.ndarray, b: np.ndarray) -> float:
    """:func:`_ratio_on_a_line` on arrays (any entries, NaN included)."""
    scale = float(np.max(np.abs(d0))) + 1.0
    zero = b <= RANGE_TOL * float(np.max(b))  # a bound that small is a zero bound
    t_fixed: float | None = None
    for i in np.flatnonzero(zero):  # a channel with a zero bound: d_i = 0 exactly
        if abs(n[i]) > 1e-12:
            ti = -d0[i] / n[i]
            if t_fixed is not None and abs(ti - t_fixed) > RANGE_TOL * (1.0 + abs(t_fixed)):
                return math.inf
            t_fixed = ti
        elif abs(d0[i]) > RANGE_TOL * scale:
            return math.inf
    w = np.where(zero, 0.0, 1.0 / np.where(zero, 1.0, b))

    def g(t: float) -> float:
        return float(np.max(w * np.abs(d0 + n * t)))

    if t_fixed is not None:
        return g(t_fixed)
    live = np.flatnonzero(~zero & (np.abs(n) > 0.0))
    if live.size == 0:  # the null direction moves no bounded channel
        return g(0.0)
    a, c = w[live] * d0[live], w[live] * n[live]  # the terms |a_i + c_i t|
    cand = [-a[i] / c[i] for i in range(live.size)]
    for i in range(live.size):
        for j in range(i + 1, live.size):
            for sgn in (1.0, -1.0):  # a_i + c_i t = +-(a_j + c_j t)
                den = c[i] - sgn * c[j]
                if den != 0.0:
                    cand.append((sgn * a[j] - a[i]) / den)
    return min(g(t) for t in cand)


def _ratio_lp(Hr: np.ndarray, r: np.ndarray, b: np.ndarray) -> float:
    """The ratio by the LP min s s.t. Hr d = r, |d_i| <= s b_i (any null-space dimension)."""
    q = Hr.shape[1]
    # variables [d (q), s]; min s s.t. Hr d = r, d_i - s b_i <= 0, -d_i - s b_i <= 0
    c = np.zeros(q + 1)
    c[-1] = 1.0
    A_ub = np.vstack([np.hstack([np.eye(q), -b[:, None]]), np.hstack([-np.eye(q), -b[:, None]])])
    # equality rows scaled to unit norm (the residuals are ~1e-3 m/s: keep the LP well scaled)
    rs = np.linalg.norm(Hr, axis=1)
    rs[rs == 0] = 1.0
    A_eq = np.hstack([Hr / rs[:, None], np.zeros((Hr.shape[0], 1))])
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * q), A_eq=A_eq, b_eq=r / rs,
                  bounds=[(None, None)] * q + [(0, None)], method="highs")
    if res.status == 2:  # infeasible: a channel needed with a zero bound
        return math.inf
    if res.status != 0:
        raise RuntimeError(f"model-validity LP failed: {res.message}")
    return float(res.x[-1])


class _Plane:
    """The per-design constants of the two-row closed form (:func:`_ratio_2d`): the rows of
    [H, W_box] as Python floats, which columns are nonzero, and the number of uncertainty
    channels (the rest are additive, bound 1). Only built when [H, W_box] on the two rows has
    full row rank with a condition number below 1e5, so that the least-squares range test of
    :func:`_ratio` always passes (its residual is below 1e-11 ||r||, against ``RANGE_TOL``)."""

    __slots__ = ("h0", "h1", "nz", "ones", "q")

    def __init__(self, Hr: np.ndarray, p: int) -> None:
        self.h0, self.h1 = Hr[0].tolist(), Hr[1].tolist()
        self.nz = [a != 0.0 or c != 0.0 for a, c in zip(self.h0, self.h1, strict=True)]
        self.q = Hr.shape[1] - p
        self.ones = [1.0] * p

    def ratio(self, r0: float, r1: float, bd: list[float]) -> float | None:
        """:func:`_ratio_2d` for the residual (r0, r1) and the uncertainty channels' bounds
        ``bd`` (|Ex x + Eu u|; the additive ones are 1): :func:`_gauge_2d` on this design's
        rows. None where :func:`_ratio_2d` gives None."""
        return _gauge_2d(self.h0, self.h1, self.nz, r0, r1, bd + self.ones if self.ones else bd)


# ids of (F, G, H, Ex, Eu, W_box), rows -> (those objects, row indices, structure, plane): the
# structure of [H, W_box] per design, once per process; the objects are kept so that their ids
# stay their own (an entry is used only while the very same objects come back)
_STRUCTURES: dict[tuple[Any, ...], tuple[tuple[Any, ...], np.ndarray, _HStructure,
                                         _Plane | None]] = {}
_STRUCTURES_MAX = 4096  # designs; cleared when full


class ModelValidity:
    """Accumulates the one-step checks of a run; :meth:`summary` gives the figures.

    Per design (its F, G, H, Ex, Eu, W_box objects and measured rows) the structure of
    [H, W_box] is computed once per process (shared by the runs of a campaign worker); on two
    measured rows of full rank (the vehicle) each step is then the two-row closed form on
    Python floats (:class:`_Plane`), else :func:`_ratio`."""

    def __init__(self) -> None:
        self.steps = 0
        self.outside = 0
        self.max_ratio = 0.0
        self.unexplained = 0
        self.names: tuple[str, ...] = ()
        self.ratios: list[float] = []
        # shared by every run of the process (a campaign worker's runs use the same designs)
        self._structures = _STRUCTURES
        # the last step's design objects and rows, and their entry of the table
        self._last: tuple[Any, ...] | None = None

    def _design(self, F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray,
                Eu: np.ndarray, W_box: np.ndarray | None, rows: tuple[int, ...]
                ) -> tuple[tuple[Any, ...], np.ndarray, _HStructure, _Plane | None]:
        """(objects, row indices, structure, plane) of a design, from the process's table
        (computed there once per design)."""
        objs = (F, G, H, Ex, Eu, W_box)
        key = (*map(id, objs), rows)
        hit = self._structures.get(key)
        if hit is None or any(a is not b for a, b in zip(hit[0], objs, strict=True)):
            idx = np.asarray(rows, dtype=int)  # the structure once per design
            st = _structure(H, idx, W_box)
            hit = (objs, idx, st, _plane(st))
            if len(self._structures) >= _STRUCTURES_MAX:  # a bound for long-lived processes
                self._structures.clear()
            self._structures[key] = hit
        return hit

    def check(self, model: OneStepModel, x_next_rows: Any) -> float:
        """Check one step: ``x_next_rows`` the plant's measured next state on ``model.rows``."""
        return self.check_parts(model.F, model.G, model.H, model.Ex, model.Eu, model.x,
                                model.u, model.rows, model.names, model.W_box, x_next_rows)

    def check_parts(self, F: np.ndarray, G: np.ndarray, H: np.ndarray, Ex: np.ndarray,
                    Eu: np.ndarray, x: np.ndarray, u: np.ndarray, rows: tuple[int, ...],
                    names: tuple[str, ...], W_box: np.ndarray | None, x_next_rows: Any
                    ) -> float:
        """:meth:`check` on the fields of a :class:`OneStepModel` (the mapping a controller's
        ``one_step_model`` returns, without building the dataclass); ``x_next_rows`` a
        sequence of floats or an array."""
        last = self._last  # the previous step's design: most steps keep it (no hashing)
        if (last is not None and last[0] is F and last[1] is G and last[2] is H
                and last[3] is Ex and last[4] is Eu and last[5] is W_box and last[6] == rows):
            hit = last[7]
        else:
            hit = self._design(F, G, H, Ex, Eu, W_box, rows)
            self._last = (F, G, H, Ex, Eu, W_box, rows, hit)
        plane = hit[3]
        ratio: float | None = None
        if plane is not None:
            y = (F @ x + G @ u).tolist()  # the same products as _ratio, so the same bits
            i0, i1 = rows
            r0, r1 = float(x_next_rows[0]) - y[i0], float(x_next_rows[1]) - y[i1]
            if r0 == 0.0 and r1 == 0.0:
                ratio = 0.0
            else:
                ratio = plane.ratio(r0, r1, np.abs(Ex @ x + Eu @ u).tolist())
        if ratio is None:
            ratio = _ratio(hit[2], F, G, Ex, Eu, x, u, np.asarray(x_next_rows, dtype=float),
                           hit[1])
        self.steps += 1
        self.names = names
        self.ratios.append(ratio)
        if ratio > 1.0 + TOL:
            self.outside += 1
        if math.isfinite(ratio):
            if ratio > self.max_ratio:
                self.max_ratio = ratio
        else:
            self.unexplained += 1
        return ratio

    def summary(self) -> dict[str, object]:
        return {"steps": self.steps, "steps_outside": self.outside,
                "max_excess": max(self.max_ratio - 1.0, 0.0), "max_ratio": self.max_ratio,
                "steps_unexplained": self.unexplained,
                "rows": list(self.names)}


def _plane(st: _HStructure) -> _Plane | None:
    """The closed form's constants when [H, W_box] has two rows of full, well-conditioned
    rank (see :class:`_Plane`), else None."""
    Hr = st.Hr
    if Hr.shape[0] != 2 or Hr.shape[1] < 2 or not np.all(np.isfinite(Hr)):
        return None
    sv = np.linalg.svd(Hr, compute_uv=False)
    if not (sv[0] > 0.0 and sv[1] > 1e-5 * sv[0]):
        return None
    return _Plane(Hr, st.p)
