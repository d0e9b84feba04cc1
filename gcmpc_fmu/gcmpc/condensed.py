"""Condensed, normalized data of the online problem, built once per design.

Decision variables: w = blockdiag(Lbar_k') v (so sum v_k' Rbar_k v_k = ||w||^2), one epigraph
variable t_k >= ||sy_k y_k|| per disturbance bound that matters (y_k = (Ex - Eu K_k) z_k + Eu v_k,
phi_k = ||y_k||, sy_k a fixed scale), and optionally one slack per kept constraint row and step.

Kept rows: every (k, i) for k = 0..N-1, except the pure state rows (Mu_i = 0) at k = 0, which
involve only the measured state, and the steps k >= ``design.row_steps[i]`` of a row with a
row horizon (:class:`.design.Design`: not constrained there). Each kept row r = (k, i) reads,
normalized by rs_r > 0,

    rs_r [cw_r w + sum_j (coef[k, i, j] / sy_j) t_j] <= rs_r (o_i - const_r - cx_r x0) + s_r,

const_r = margins.const[k, i] the constant tightening of the additive channel (0 without one),
subtracted from the bound per solve (:meth:`.formulation.Formulation.update`).

Extra rows (:class:`ExtraRows`, e.g. a terminal set on z_N) are appended after the design's
rows: each with its nominal coefficients on x0 and v, its own margin coefficients on phi and its
bound; ``rows_i`` of an extra row indexes the extended bound vector [o; extra.o].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import Design
from .system import GCMPCError

__all__ = ["Condensed", "ExtraRows", "condense"]

O_CLIP = 1e9  # |o_i| larger than this (in normalized row units) is clipped: "no constraint"
ROW_FLOOR = 1e-2  # smallest row normalizer, relative to the row's physical norm ||[Mx_i, Mu_i]||


@dataclass(frozen=True)
class ExtraRows:
    """Constraint rows beyond the design's Mx/Mu rows, added to the online problem at setup.

    Row r reads  nom_x[r] @ x0 + nom_v[r] @ v + coef[r] @ phi <= o[r]  (user units), where
    v = (v_0, ..., v_{N-1}) stacked (N m,), phi the disturbance bounds (N,) and ``coef`` >= 0
    the row's margin coefficients (its worst-case error term, e.g. from the error propagation
    to step N for a terminal row on z_N = Zx[N] x0 + Zv[N] v). ``step`` (r,) the step of each
    row (for reports only). With soft constraints the rows get slacks like the design's rows.
    """

    nom_x: np.ndarray  # (r, n)
    nom_v: np.ndarray  # (r, N m)
    coef: np.ndarray  # (r, N)
    o: np.ndarray  # (r,)
    step: np.ndarray  # (r,)
    const: np.ndarray | None = None  # (r,) constant tightening (additive channel), None: 0

    def stack(self, other: ExtraRows | None) -> ExtraRows:
        """These rows followed by ``other``'s."""
        if other is None:
            return self

        def cst(e: ExtraRows) -> np.ndarray:
            return np.zeros(e.o.size) if e.const is None else np.asarray(e.const, float)

        return ExtraRows(*(np.concatenate([getattr(self, f), getattr(other, f)])
                           for f in ("nom_x", "nom_v", "coef", "o", "step")),
                         const=np.concatenate([cst(self), cst(other)]))


@dataclass
class Condensed:
    N: int
    n: int
    m: int
    nv: int  # N m offsets
    T: np.ndarray  # (nv, nv): v = T w
    Zx: np.ndarray  # (N+1, n, n): z_k = Zx[k] x0 + Zv[k] v
    Zv: np.ndarray  # (N+1, n, nv)
    rows_k: np.ndarray  # (nrows,) step of each kept row
    rows_i: np.ndarray  # (nrows,) constraint index of each kept row
    rs: np.ndarray  # (nrows,) row scale
    Cw: np.ndarray  # (nrows, nv) normalized coefficient of w
    Cx: np.ndarray  # (nrows, n) normalized coefficient of x0 (moved to the right side)
    Ct: np.ndarray  # (nrows, nt) normalized coefficient of the scaled epigraph variables
    t_steps: np.ndarray  # (nt,) the step k of each epigraph variable
    sy: np.ndarray  # (nt,) scale of y_k
    Yw: np.ndarray  # (nt, q, nv) scaled: sy_k y_k = Yw w + Yx x0
    Yx: np.ndarray  # (nt, q, n)
    Yv_raw: np.ndarray  # (N, q, nv): y_k = Yx_raw x0 + Yv_raw v (unscaled, all steps)
    Yx_raw: np.ndarray  # (N, q, n)
    nom_x: np.ndarray  # (nrows, n): unnormalized nominal row value = nom_x x0 + nom_v v
    nom_v: np.ndarray  # (nrows, nv)
    coef_rows: np.ndarray  # (nrows, N): margin of each kept row = coef_rows @ phi + const_rows
    const_rows: np.ndarray  # (nrows,) constant margin of each kept row (additive channel)
    n_design_rows: int  # kept rows from the design's Mx/Mu (the extra rows follow)
    o_extra: np.ndarray  # (r,) bounds of the extra rows (appended to o: rows_i indexes both)

    @property
    def nrows(self) -> int:
        return self.rows_k.size

    @property
    def nt(self) -> int:
        return self.t_steps.size


def condense(d: Design, extra: ExtraRows | None = None) -> Condensed:
    """Build the condensed data of ``d`` (dense; small for N m up to a few hundred), with the
    ``extra`` rows appended after the design's rows."""
    sysm = d.system
    F, G, Ex, Eu = sysm.F, sysm.G, sysm.Ex, sysm.Eu
    N, n, m, q = d.N, sysm.n, sysm.m, sysm.q
    pure = ~np.any(d.Mu != 0, axis=1) & np.any(d.Mx != 0, axis=1)
    if N == 1 and pure.any():
        raise GCMPCError("horizon=1 constrains no state: the state rows act from k = 1 on (at "
                         "k = 0 they involve only the measured state); use horizon >= 2")
    nv = N * m
    T = np.zeros((nv, nv))
    for k in range(N):
        T[k * m:(k + 1) * m, k * m:(k + 1) * m] = np.linalg.inv(d.Lbar[k].T)
    Zx = np.zeros((N + 1, n, n))
    Zv = np.zeros((N + 1, n, nv))
    Zx[0] = np.eye(n)
    for k in range(N):
        A = F - G @ d.K[k]
        Zx[k + 1] = A @ Zx[k]
        Zv[k + 1] = A @ Zv[k]
        Zv[k + 1][:, k * m:(k + 1) * m] += G
    sel = [np.zeros((m, nv)) for _ in range(N)]
    for k in range(N):
        sel[k][:, k * m:(k + 1) * m] = np.eye(m)
    # disturbance-bound arguments y_k
    Yx_raw = np.zeros((N, q, n))
    Yv_raw = np.zeros((N, q, nv))
    for k in range(N):
        Ak = Ex - Eu @ d.K[k]
        Yx_raw[k] = Ak @ Zx[k]
        Yv_raw[k] = Ak @ Zv[k] + Eu @ sel[k]
    coef = d.margins.coef  # (N, nr, N)
    const = d.margins.const_or_zero()  # (N, nr)
    ex_coef = extra.coef if extra is not None else np.zeros((0, N))
    used = [j for j in range(N) if (np.any(coef[:, :, j] > 0) or np.any(ex_coef[:, j] > 0))
            and (np.any(Yx_raw[j]) or np.any(Yv_raw[j]))] if q else []
    t_steps = np.array(used, dtype=int)
    sy = np.ones(len(used))
    Yw = np.zeros((len(used), q, nv))
    Yx = np.zeros((len(used), q, n))
    for a, j in enumerate(used):
        yw = Yv_raw[j] @ T
        s = np.linalg.norm(yw)
        if s == 0:
            s = np.linalg.norm(Yx_raw[j])
        sy[a] = 1.0 / s
        Yw[a] = sy[a] * yw
        Yx[a] = sy[a] * Yx_raw[j]
    # constraint rows
    Mx, Mu = d.Mx, d.Mu
    nr = Mx.shape[0]
    pure_state = ~np.any(Mu != 0, axis=1)
    steps = getattr(d, "row_steps", None)
    steps = np.full(nr, N) if steps is None else np.asarray(steps, dtype=int)
    rk, ri = [], []
    for k in range(N):
        for i in range(nr):
            if (k == 0 and pure_state[i]) or k >= steps[i]:
                continue
            if not (np.any(Mx[i]) or np.any(Mu[i])):
                continue
            rk.append(k)
            ri.append(i)
    n_design = len(rk)
    nom_x = np.zeros((n_design, n))
    nom_v = np.zeros((n_design, nv))
    coef_rows = np.zeros((n_design, N))
    const_rows = np.zeros(n_design)
    for r, (k, i) in enumerate(zip(rk, ri, strict=True)):
        a = Mx[i] - Mu[i] @ d.K[k]
        nom_x[r] = a @ Zx[k]
        nom_v[r] = a @ Zv[k] + Mu[i] @ sel[k]
        coef_rows[r] = coef[k, i]
        const_rows[r] = const[k, i]
    phys = np.linalg.norm(np.hstack([Mx, Mu]), axis=1)[np.array(ri, dtype=int)]
    o_extra = np.zeros(0)
    if extra is not None:
        r_ex = extra.o.size
        shapes = [(extra.nom_x.shape, (r_ex, n)), (extra.nom_v.shape, (r_ex, nv)),
                  (extra.coef.shape, (r_ex, N)), (np.shape(extra.step), (r_ex,))]
        if any(a != b for a, b in shapes) or np.any(extra.coef < 0):
            raise ValueError(f"extra rows: shapes {[a for a, _ in shapes]} expected "
                             f"{[b for _, b in shapes]}, coef >= 0")
        nom_x = np.vstack([nom_x, extra.nom_x])
        nom_v = np.vstack([nom_v, extra.nom_v])
        coef_rows = np.vstack([coef_rows, extra.coef])
        ex_const = np.zeros(r_ex) if extra.const is None else \
            np.asarray(extra.const, dtype=float).reshape(-1)
        if ex_const.shape != (r_ex,) or np.any(ex_const < 0):
            raise ValueError(f"extra rows: const has shape {ex_const.shape}, expected "
                             f"({r_ex},), const >= 0")
        const_rows = np.concatenate([const_rows, ex_const])
        rk += [int(k) for k in extra.step]
        ri += list(range(nr, nr + r_ex))
        phys = np.concatenate([phys, np.linalg.norm(np.hstack([extra.nom_x, extra.nom_v]),
                                                    axis=1)])
        o_extra = np.asarray(extra.o, dtype=float).copy()
    nrows = len(rk)
    Ct_raw = coef_rows[:, t_steps] / sy if len(used) else np.zeros((nrows, 0))
    Cw_raw = nom_v @ T
    rs = np.linalg.norm(np.hstack([Cw_raw, Ct_raw]), axis=1)
    if not nrows:
        phys = rs
    # a row that barely depends on (w, t) is normalized by ROW_FLOOR x its physical norm at
    # least: dividing by its tiny (w, t) norm would blow its bound and slack up (scales of 1e4 and
    # more made a soft problem, feasible by construction, look infeasible to the SOCP solver)
    rs = np.maximum(rs, ROW_FLOOR * phys)
    rs = np.where(rs > 0, rs, 1.0)
    rs = 1.0 / rs
    return Condensed(N=N, n=n, m=m, nv=nv, T=T, Zx=Zx, Zv=Zv, rows_k=np.array(rk, dtype=int),
                     rows_i=np.array(ri, dtype=int), rs=rs, Cw=rs[:, None] * Cw_raw,
                     Cx=rs[:, None] * nom_x, Ct=rs[:, None] * Ct_raw, t_steps=t_steps, sy=sy,
                     Yw=Yw, Yx=Yx, Yv_raw=Yv_raw, Yx_raw=Yx_raw, nom_x=nom_x, nom_v=nom_v,
                     coef_rows=coef_rows, const_rows=const_rows, n_design_rows=n_design,
                     o_extra=o_extra)
