"""Robust invariant terminal sets of the vehicle's scheduled designs (issue #11 item 3).

State x = (vy_ref, r_ref, delta_ref, vy, r, 1) (:mod:`gcmpc_fmu.afi`). The driver-reference
states and the held driver input delta_ref never move the vehicle states (vy, r) the envelope
rows constrain, and the constant state is 1: the pre-set iteration in all six states does not
terminate (delta_ref and the constant are modes at eigenvalue 1). Here each design's set is
computed on the controllable subsystem (:func:`gcmpc_fmu.gcmpc.terminal.design_terminal_set`):
the terminal law is ``GAIN_SCALE`` times the design's last gain on (vy, r), its constant
column kept and its reference columns 0 (it stabilizes (vy, r) and does not track the driver),
the constant state is a parameter held at 1, so the set is a polytope in (vy, r) (with the
constant's affine terms) times every reference value. The full gain makes the set small (the
input rows bind first: |r| <= 0.12 rad/s at 10 m/s against the envelope's 0.88) and leaves 27
of the 63 designs with a set; 0.1 of it gives 41 designs with a set and |r| up to 0.6-0.78
rad/s; 0 (no feedback) 37 designs (``python -m gcmpc_fmu.terminal_sets`` prints them).
Each set is verified a posteriori (every facet x every vertex matrix, by LP).

A design without a set (empty for its model: e.g. an uncertain affine term of the rear axle
larger than the envelope leaves room for) is reported by name, with the error, in the result;
the controller then runs that grid point without a terminal constraint and says so
(``GCMPCController.terminal_missing``).

Rate-aware sets (``du_max``, :func:`design_set`): the same law and slice in (x, u_prev), which
also keep |u - u_prev| <= du_max under the law (:func:`gcmpc_fmu.gcmpc.terminal.rate_augmented`);
``lazy=True`` computes a grid point's set when it is first asked for (:class:`LazyTerminalSets`).

Cache: next to the schedule's (``$GCMPC_FMU_CACHE`` or ``~/.cache/gcmpc-fmu``), keyed by the
schedule's key (everything entering the designs), the uncertainty form and the source of
this module and of :mod:`gcmpc_fmu.gcmpc.terminal`.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import pickle
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from gcmpc_fmu.gcmpc import terminal as _terminal
from gcmpc_fmu.gcmpc.terminal import (
    TerminalSet,
    TerminalSetEmpty,
    TerminalSetError,
    design_terminal_set,
)
from gcmpc_fmu.schedule import GainSchedule, cache_dir

__all__ = ["CONSTANT_STATE", "DEFAULT_LAW_LPS", "GAIN_SCALE", "SLICE_LAW_LPS",
           "ControlInvariantSlice", "LazyTerminalSets", "control_invariant_slice",
           "design_set", "invariant_law", "schedule_terminal_sets", "terminal_gain"]

CONSTANT_STATE = 5  # index of the constant state x_6 = 1 of the AFI model
GAIN_SCALE = 0.1  # terminal law: this fraction of K_{N-1} on (vy, r)
# [redundancy LPs] the pre-set iteration under GAIN_SCALE K_{N-1} gets this many before the
# control invariant slice's law is used instead (the default law's sets at +-2 deg were empty
# or did not finish): a count, not a clock, so that which law a design gets does not depend on
# the machine's load. It replaced a 3 s CPU limit and keeps its outcome on the slalom's designs
# (``python -m testbench.perf.terminal_budget``, docs/guarantee.md)
DEFAULT_LAW_LPS = 20_000
# [redundancy LPs] the same under the slice's law (replaced a 10 s CPU limit)
SLICE_LAW_LPS = 5_000
VEHICLE_STATES = (3, 4)  # vy, r


def terminal_gain(design) -> np.ndarray:
    """GAIN_SCALE K_{N-1} on (vy, r), K_{N-1}'s constant column, 0 on the references."""
    K = design.K[-1]
    Kf = np.zeros_like(K)
    Kf[:, list(VEHICLE_STATES)] = GAIN_SCALE * K[:, list(VEHICLE_STATES)]
    Kf[:, CONSTANT_STATE] = K[:, CONSTANT_STATE]
    return Kf


# ---- the maximal robust CONTROL invariant set of a design's (vy, r) slice -------------------
# Whatever the terminal law: C_inf = the largest set of (vy, r) (references free, constant 1)
# from which SOME input sequence keeps the design's rows for every admissible uncertainty
# sequence forever; with a rate bound du (``du_max``) the set of (vy, r, p), p the previous
# input, p+ = u, with |u - p| <= du among the rows. The pre-set iteration
# C_{k+1} = proj_s {(s, u) : rows(s, u), s+ in C_k for every vertex / direction of the
# uncertainty} on z = (s, u) (3 or 4 dimensions: the polytope's vertices by half-space
# intersection, the projection as the hull of their state coordinates). Empty C_inf: no
# terminal law of any form (linear or not, nor any controller using this model forever) keeps
# the rows, so the design cannot have a terminal set.
# The additive channel: the vehicle's is the box W_box t, |t_j| <= 1 (``W_box``, the grid
# point's ``system.W_box``), whose support in a direction c is ||W_box' c||_1 (attained at the
# vertex t = sign(W_box' c)); without W_box the library's ball W d, ||d||_2 <= 1, support
# ||W' c||_2. The ball contains the box (W = sqrt(p) W_box), so a slice computed with the ball
# is an inner bound of the vehicle's only: neither exact nor an outer bound for it.
CI_MAX_ITER = 300  # pre-set passes before giving up (the slices converge in 2-40)
CI_TOL = 1e-9  # [row units] an old vertex this far outside the new set: not converged
FACET_MERGE_TOL = 1e-6  # hull facets (unit normal, offset) equal on this grid are one facet


@dataclass
class ControlInvariantSlice:
    """C = {s : P s <= p} with the vertices V, s = (vy, r) or (vy, r, u_prev) (``du``: the
    rate bound, None without), after ``iterations`` passes; ``converged`` False when
    ``CI_MAX_ITER`` passes did not reach the fixed point (then C is an outer bound of C_inf
    only); ``volume`` of C in s (scaled units); ``W_box`` the additive box it was computed
    with (None: the system's ball W, or no additive channel)."""

    P: np.ndarray
    p: np.ndarray
    V: np.ndarray
    iterations: int
    converged: bool
    volume: float
    du: float | None = None
    W_box: np.ndarray | None = None


def _slice_system(design, du_max: float | None = None, W_box: np.ndarray | None = None):
    """(A, a, H, E, e, W, Z_A, Z_b, w_is_box) of the slice: s+ = A z + a + H w, z = (s, u),
    s = (vy, r) (or (vy, r, p) with ``du_max``: p+ = u), w the uncertainty on E z + e, W the
    additive channel on s (or None): the box ``W_box`` (n, p) t, |t_j| <= 1, when given
    (``w_is_box`` True), else the system's ball W d, ||d||_2 <= 1; rows Z_A z <= Z_b (with the
    rate rows |u - p| <= du_max)."""
    sy = design.system
    idx = list(VEHICLE_STATES)
    c = CONSTANT_STATE
    refs = [i for i in range(sy.n) if i not in idx and i != c]
    if np.any(sy.F[np.ix_(idx, refs)]) or np.any(sy.Ex[:, refs]) or np.any(design.Mx[:, refs]):
        raise TerminalSetError("the reference states move (vy, r) or the rows: the (vy, r) "
                               "slice is not the whole problem")
    if sy.m != 1:
        raise TerminalSetError(f"the slice is built for one input, got m = {sy.m}")
    A = np.hstack([sy.F[np.ix_(idx, idx)], sy.G[idx]])
    a = sy.F[idx, c]
    H = sy.H[idx]
    E = np.hstack([sy.Ex[:, idx], sy.Eu])
    e = sy.Ex[:, c]
    w_is_box = W_box is not None and bool(np.any(W_box))
    W = np.asarray(W_box, dtype=float) if w_is_box else _terminal._additive(sy)
    if W is not None and np.any(np.delete(W, idx, axis=0)):
        raise TerminalSetError("the additive channel moves states outside (vy, r): the (vy, r) "
                               "slice is not the whole problem")
    W = None if W is None else W[idx]
    fin = design.o < 1e9
    Z_A = np.hstack([design.Mx[:, idx], design.Mu])[fin]
    Z_b = (design.o - design.Mx[:, c])[fin]
    if du_max is not None:  # s = (vy, r, p): p+ = u, |u - p| <= du
        A = np.block([[A[:, :2], np.zeros((2, 1)), A[:, 2:]], [np.zeros((1, 3)), np.ones((1, 1))]])
        a = np.r_[a, 0.0]
        H = np.vstack([H, np.zeros((1, H.shape[1]))])
        E = np.hstack([E[:, :2], np.zeros((E.shape[0], 1)), E[:, 2:]])
        W = None if W is None else np.vstack([W, np.zeros((1, W.shape[1]))])
        Z_A = np.vstack([np.hstack([Z_A[:, :2], np.zeros((Z_A.shape[0], 1)), Z_A[:, 2:]]),
                         [[0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 1.0, -1.0]]])
        Z_b = np.r_[Z_b, du_max, du_max]
    keep = np.linalg.norm(Z_A, axis=1) > 1e-12
    return A, a, H, E, e, W, Z_A[keep], Z_b[keep], w_is_box


def _directions(q: int, uncertainty: str, outer: bool) -> list[np.ndarray]:
    """"box": the 2^q sign vectors of diag(delta) (exact for |delta_i| <= 1 per channel: the
    step is affine in delta, so its worst case over the box is at a vertex). "block": rows c
    bounding ||E z + e|| from below (``outer``: unit vectors, a necessary condition) or from
    above (the library's polyhedral bound ``_norm_bound_rows``: sound)."""
    if uncertainty == "box":
        return [np.array(sg) for sg in itertools.product((-1.0, 1.0), repeat=q)]
    if outer:
        C = [sg * np.eye(q)[i] for i in range(q) for sg in (1.0, -1.0)]
        return C + [np.array(sg) / np.sqrt(q) for sg in itertools.product((-1.0, 1.0),
                                                                           repeat=q)]
    return list(_terminal._norm_bound_rows(q))


def _additive_support(W: np.ndarray | None, c: np.ndarray, w_is_box: bool) -> float:
    """max of c'w over the additive channel: ||W'c||_1 for the box W t, |t_j| <= 1 (exact,
    at t_j = sign((W'c)_j)), ||W'c||_2 for the ball W d, ||d||_2 <= 1; 0 without one."""
    if W is None:
        return 0.0
    return float(np.abs(W.T @ c).sum() if w_is_box else np.linalg.norm(W.T @ c))


def _pre_rows(P: np.ndarray, p: np.ndarray, sysd, uncertainty: str,
              outer: bool) -> tuple[np.ndarray, np.ndarray]:
    """Rows R z <= r of {z : s+ in {P s <= p} for every admissible uncertainty}: the tire
    channels by :func:`_directions`, the additive channel by its support (each row shifted by
    :func:`_additive_support`; the two are independent, so the worst case of their sum is the
    sum of their worst cases)."""
    A, a, H, E, e, W, _, _, w_is_box = sysd
    dirs = _directions(H.shape[1], uncertainty, outer)
    R, r = [], []
    for Pi, pi in zip(P, p, strict=True):
        sh = _additive_support(W, Pi, w_is_box)
        nh = float(np.linalg.norm(H.T @ Pi))
        for cc in dirs:
            if uncertainty == "box":  # P_i (A + H diag(s) E) z + P_i (a + H diag(s) e)
                R.append(Pi @ A + (Pi @ H * cc) @ E)
                r.append(pi - Pi @ a - float((Pi @ H * cc) @ e) - sh)
            else:  # P_i (A z + a) + ||H' P_i|| c'(E z + e)
                R.append(Pi @ A + nh * cc @ E)
                r.append(pi - Pi @ a - nh * float(cc @ e) - sh)
    return np.array(R), np.array(r)


def _hull(V: np.ndarray, what: str):
    """scipy's ConvexHull of the points V; a Qhull failure (flat or degenerate points) as a
    :class:`TerminalSetError` that names it (not a proof of emptiness)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(V)
    except QhullError as exc:
        raise TerminalSetError(f"Qhull failed on the hull of {what} ({len(V)} points, flat or "
                               f"degenerate): {_first_line(exc)}") from exc


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _project(A: np.ndarray, b: np.ndarray):
    """(P, p, V, radius) of the projection of {z : A z <= b} on all coordinates but the last
    (the input), or None when the polytope has no interior (Chebyshev radius < 1e-9). One
    with a radius above that but too flat for Qhull: :class:`TerminalSetError` naming the
    Qhull failure (no claim that it is empty)."""
    from scipy.spatial import HalfspaceIntersection, QhullError

    nr = np.linalg.norm(A, axis=1)
    res = linprog(np.r_[np.zeros(A.shape[1]), -1.0], A_ub=np.hstack([A, nr[:, None]]), b_ub=b,
                  bounds=[(None, None)] * A.shape[1] + [(0.0, 1e3)], method="highs")
    if res.status != 0 or res.x[-1] < 1e-9:
        return None
    what = (f"(Chebyshev radius {res.x[-1]:.3g}: a nearly flat or badly scaled polytope)")
    try:
        # a half-space through the interior point divides by its zero distance: not a warning
        # here, the result is checked below
        with np.errstate(divide="ignore", invalid="ignore"):
            hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), res.x[:-1])
    except QhullError as exc:
        raise TerminalSetError(f"Qhull failed on the half-space intersection {what}: "
                               f"{_first_line(exc)}") from exc
    if not np.all(np.isfinite(hs.intersections)):
        raise TerminalSetError(f"the half-space intersection has non-finite vertices {what}")
    V = hs.intersections[:, :-1]
    hull = _hull(V, "the projected vertices")
    eq = hull.equations
    # merge the hull's coplanar facets (triangulated in 3-D: normals equal to round-off)
    _, first = np.unique(np.round(eq / FACET_MERGE_TOL), axis=0, return_index=True)
    eq = eq[np.sort(first)]
    return eq[:, :-1], -eq[:, -1], V[hull.vertices], float(res.x[-1])


def control_invariant_slice(design, uncertainty: str = "box", outer: bool = False,
                            du_max: float | None = None,
                            W_box: np.ndarray | None = None) -> ControlInvariantSlice:
    """The maximal robust control invariant set of the design's (vy, r) slice, or of
    (vy, r, u_prev) with the rate bound ``du_max`` (see above). "box": exact pre-sets;
    "block": ``outer=True`` a superset of C_inf (to prove emptiness), else a subset (sound).
    ``W_box`` (n, p): the additive channel as the box W_box t, |t_j| <= 1 (the vehicle's:
    ``gp.system.W_box``); None: the system's ball W (the library's model). "Exact" and
    "superset" hold for the model given: with the ball for a system whose additive channel is
    the box, every form is an inner bound of that box model's C_inf only.
    Raises :class:`TerminalSetEmpty` naming the pass that emptied it, :class:`TerminalSetError`
    naming a Qhull failure on a nearly flat polytope (no claim that the slice is empty)."""
    sysd = _slice_system(design, du_max, W_box)
    Z_A, Z_b = sysd[6], sysd[7]
    W_box = np.asarray(W_box, dtype=float) if sysd[8] else None
    pr = _project(Z_A, Z_b)
    if pr is None:
        raise TerminalSetEmpty("the design's rows leave no interior")
    P, p, V, _ = pr
    vol = float(_hull(V, "the slice's vertices").volume)
    add = ("the additive box" if W_box is not None else
           "the additive ball" if sysd[5] is not None else "no additive channel")
    for it in range(1, CI_MAX_ITER + 1):
        R, r = _pre_rows(P, p, sysd, uncertainty, outer)
        pr = _project(np.vstack([Z_A, R]), np.r_[Z_b, r])
        if pr is None:
            what = "(vy, r)" if du_max is None else f"(vy, r, u_prev) at du {du_max:g}"
            form = ("" if uncertainty == "box" or outer else
                    " under the full block's 1-norm inner bound (the form design_terminal_set "
                    "uses; no proof for the full block itself)")
            raise TerminalSetEmpty(f"no robust control invariant {what} set for ANY terminal "
                                   f"law{form}: pass {it} of the pre-set iteration emptied it "
                                   f"(volume before {vol:.3g}; {add})")
        P2, p2, V2, _ = pr
        exc = float(np.max(V @ P2.T - p2[None, :]))
        P, p, V = P2, p2, V2
        vol = float(_hull(V, "the slice's vertices").volume)
        if exc <= CI_TOL:
            return ControlInvariantSlice(P, p, V, it, True, vol, du_max, W_box)
    return ControlInvariantSlice(P, p, V, CI_MAX_ITER, False, vol, du_max, W_box)


def invariant_law(design, ci: ControlInvariantSlice,
                  uncertainty: str = "box") -> tuple[np.ndarray, np.ndarray | None]:
    """(Kf (m, n), Kp (m, m) or None): a terminal law u = -Kf x - Kp u_prev (on (vy, r) and the
    constant, 0 on the references; Kp only for a rate slice) that maps every vertex of ``ci``
    robustly into ``ci`` with the largest common margin (one LP in (k, c), u = k s + c): if
    that margin is >= 0, ``ci`` is invariant under the linear law (the pre-set under a fixed
    law is convex, so its vertices suffice). The law is a candidate either way; the set is
    then computed and verified by :func:`gcmpc_fmu.gcmpc.terminal.design_terminal_set`."""
    sysd = _slice_system(design, ci.du, ci.W_box)
    Z_A, Z_b = sysd[6], sysd[7]
    R, r = _pre_rows(ci.P, ci.p, sysd, uncertainty, outer=False)
    RA, rb = np.vstack([Z_A, R]), np.r_[Z_b, r]
    ns = ci.V.shape[1]
    nr = np.linalg.norm(RA, axis=1)
    rows, rhs = [], []
    for sv in ci.V:  # R_s sv + R_u (k sv + c) + t |R| <= r
        rows.append(np.column_stack([RA[:, ns:ns + 1] * sv[None, :], RA[:, ns], nr]))
        rhs.append(rb - RA[:, :ns] @ sv)
    cost = np.zeros(ns + 2)
    cost[-1] = -1.0
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(None, None)] * (ns + 1) + [(None, 1.0)], method="highs")
    if res.status != 0:
        raise TerminalSetError(f"the law LP failed: {res.message}")
    k, c = res.x[:ns], res.x[ns]
    Kf = np.zeros_like(design.K[-1])
    Kf[0, VEHICLE_STATES[0]], Kf[0, VEHICLE_STATES[1]], Kf[0, CONSTANT_STATE] = -k[0], -k[1], -c
    return Kf, (None if ns == 2 else np.array([[-k[2]]]))


def _key(schedule: GainSchedule, uncertainty: str, du_max: float | None = None) -> str:
    h = hashlib.sha256()
    h.update(schedule.spec.key().encode())
    h.update(uncertainty.encode())
    if du_max is not None:
        h.update(repr(float(du_max)).encode())
    for mod in (_terminal.__file__, __file__):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()


def design_set(gp, uncertainty: str, du_max: float | None = None) -> TerminalSet | str:
    """The terminal set of one grid point's design, or the named reason why it has none.
    ``du_max`` [scaled force per step]: the rate-aware set in (x, u_prev)
    (:func:`gcmpc_fmu.gcmpc.terminal.design_terminal_set`).

    First the design's maximal robust control invariant (vy, r) slice
    (:func:`control_invariant_slice`, with the grid point's additive box ``gp.system.W_box``
    where it has one): where it is empty no law of any form has a set (nor a
    rate-aware one), and the reason says so. Then the law :func:`terminal_gain`
    (``DEFAULT_LAW_LPS``); where its set is empty or not found within that budget, the slice's
    linear law (:func:`invariant_law`, ``SLICE_LAW_LPS``). Budgets are LP counts: the same
    answer on any machine under any load. The sets themselves (``design_terminal_set``) keep
    the system's ball W, which contains the box: sound for the vehicle, and inside the slice."""
    d = gp.design
    try:  # cheap (about 1 s): an empty slice is a proof, no law is tried. The (vy, r) slice
        # also for a rate-aware set: the (vy, r, u_prev) slice has ~1000 facets and its law LP
        # is too large for a design-time step (the slice's law is then a candidate only)
        ci = control_invariant_slice(d, uncertainty, W_box=getattr(gp.system, "W_box", None))
    except TerminalSetError as exc:
        return f"{type(exc).__name__}: {exc}"
    try:
        return design_terminal_set(d, uncertainty, Kf=terminal_gain(d),
                                   fixed={CONSTANT_STATE: 1.0}, max_lps=DEFAULT_LAW_LPS,
                                   du_max=du_max)
    except TerminalSetError as exc:
        first = f"{type(exc).__name__}: {exc}"
    try:
        Kf, Kp = invariant_law(d, ci, uncertainty)
        return design_terminal_set(d, uncertainty, Kf=Kf, fixed={CONSTANT_STATE: 1.0},
                                   max_lps=SLICE_LAW_LPS, du_max=du_max, Kp=Kp)
    except TerminalSetError as exc:
        return (f"{type(exc).__name__}: {exc} (under the control invariant slice's law; law "
                f"{GAIN_SCALE} K_(N-1): {first})")


def _compute(schedule: GainSchedule, uncertainty: str,
             du_max: float | None = None) -> dict[tuple[int, int], object]:
    out: dict[tuple[int, int], object] = {}
    for i, row in enumerate(schedule.points):
        for j, gp in enumerate(row):
            if gp.design is None:
                continue
            out[(i, j)] = design_set(gp, uncertainty, du_max)
    return out


class LazyTerminalSets(dict):
    """{(i, j): set or reason} computed on first ``get`` of a grid point (the designs a run
    visits, not all of a refined schedule's); ``items()`` lists the points computed so far.
    In memory only."""

    def __init__(self, schedule: GainSchedule, uncertainty: str,
                 du_max: float | None = None) -> None:
        super().__init__()
        self._schedule, self._unc, self._du = schedule, uncertainty, du_max

    def get(self, key, default=None):  # type: ignore[override]
        if key not in self:
            i, j = key
            pts = self._schedule.points
            if not (0 <= i < len(pts) and 0 <= j < len(pts[i])) or pts[i][j].design is None:
                return default
            self[key] = design_set(pts[i][j], self._unc, self._du)
        return self[key]


def schedule_terminal_sets(schedule: GainSchedule, uncertainty: str = "block",
                           directory: Path | None = None, use_cache: bool = True,
                           du_max: float | None = None,
                           lazy: bool = False) -> dict[tuple[int, int], TerminalSet | str]:
    """{(i, j): the terminal set of ``schedule.points[i][j]``, or the named reason why it has
    none}, from the disk cache or computed (and stored). ``du_max``: rate-aware sets
    (:func:`design_set`); ``lazy``: a :class:`LazyTerminalSets` (no cache)."""
    if lazy:
        return LazyTerminalSets(schedule, uncertainty, du_max)
    if not use_cache:
        return _compute(schedule, uncertainty, du_max)  # type: ignore[return-value]
    d = Path(directory) if directory is not None else cache_dir()
    path = d / f"terminal-{_key(schedule, uncertainty, du_max)[:32]}.pkl"
    if path.exists():
        try:
            with path.open("rb") as fh:
                return pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            pass
    sets = _compute(schedule, uncertainty, du_max)
    d.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            pickle.dump(sets, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)  # atomic: concurrent writers leave one complete file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return sets  # type: ignore[return-value]


def main() -> None:
    """Print, per grid design, its terminal set (facets, the largest |r| in it) or why none."""
    from scipy.optimize import linprog

    from gcmpc_fmu.schedule import DesignSpec, load_schedule

    sched = load_schedule(DesignSpec())
    for unc in ("box", "block"):
        sets = schedule_terminal_sets(sched, unc)
        have = [k for k, v in sets.items() if not isinstance(v, str)]
        print(f"{unc}: {len(have)} of {len(sets)} designs have a set")
        for (i, j), ts in sorted(sets.items()):
            gp = sched.points[i][j]
            where = f"  vx {gp.vx:5.1f} m/s, alpha_hat_r {np.degrees(gp.alpha_hat_r):+.0f} deg:"
            if isinstance(ts, str):
                print(where, ts)
                continue
            c = np.zeros(ts.A.shape[1])
            c[VEHICLE_STATES[1]] = -1.0
            bounds = [(None, None)] * ts.A.shape[1]
            bounds[CONSTANT_STATE] = (1.0, 1.0)
            for k in range(3):
                bounds[k] = (0.0, 0.0)
            res = linprog(c, A_ub=ts.A, b_ub=ts.b, bounds=bounds, method="highs")
            print(where, f"{ts.A.shape[0]} facets, max r {-res.fun:.3f} rad/s, invariance "
                  f"check {ts.check['invariance_max']:.1e}")


if __name__ == "__main__":
    main()
