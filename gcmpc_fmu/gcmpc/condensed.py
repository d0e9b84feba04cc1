"""Condensed, normalized data of the online problem, built once per design.

Decision variables: w = blockdiag(Lbar_k') v (so sum v_k' Rbar_k v_k = ||w||^2), one epigraph
variable t_k >= ||sy_k y_k|| per disturbance bound that matters (y_k = (Ex - Eu K_k) z_k + Eu v_k,
phi_k = ||y_k||, sy_k a fixed scale), and optionally one slack per kept constraint row and step.

Kept rows: every (k, i) for k = 0..N-1, except the pure state rows (Mu_i = 0) at k = 0, which
involve only the measured state. Each kept row r = (k, i) reads, normalized by rs_r > 0,

    rs_r [cw_r w + sum_j (coef[k, i, j] / sy_j) t_j] <= rs_r (o_i - cx_r x0) + s_r.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import Design

__all__ = ["Condensed", "condense"]

O_CLIP = 1e9  # |o_i| larger than this (in normalized row units) is clipped: "no constraint"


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

    @property
    def nrows(self) -> int:
        return self.rows_k.size

    @property
    def nt(self) -> int:
        return self.t_steps.size


def condense(d: Design) -> Condensed:
    """Build the condensed data of ``d`` (dense; small for N m up to a few hundred)."""
    sysm = d.system
    F, G, Ex, Eu = sysm.F, sysm.G, sysm.Ex, sysm.Eu
    N, n, m, q = d.N, sysm.n, sysm.m, sysm.q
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
    used = [j for j in range(N) if np.any(coef[:, :, j] > 0)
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
    pure_state = ~np.any(Mu != 0, axis=1)
    rk, ri = [], []
    for k in range(N):
        for i in range(Mx.shape[0]):
            if k == 0 and pure_state[i]:
                continue
            if not (np.any(Mx[i]) or np.any(Mu[i])):
                continue
            rk.append(k)
            ri.append(i)
    nrows = len(rk)
    nom_x = np.zeros((nrows, n))
    nom_v = np.zeros((nrows, nv))
    Ct_raw = np.zeros((nrows, len(used)))
    for r, (k, i) in enumerate(zip(rk, ri, strict=True)):
        a = Mx[i] - Mu[i] @ d.K[k]
        nom_x[r] = a @ Zx[k]
        nom_v[r] = a @ Zv[k] + Mu[i] @ sel[k]
        Ct_raw[r] = coef[k, i, t_steps] / sy if len(used) else 0.0
    Cw_raw = nom_v @ T
    rs = np.linalg.norm(np.hstack([Cw_raw, Ct_raw]), axis=1)
    phys = np.linalg.norm(np.hstack([Mx, Mu]), axis=1)[np.array(ri, dtype=int)] if nrows else rs
    rs = np.where(rs > 1e-12 * np.maximum(phys, 1e-300), rs, phys)
    rs = 1.0 / rs
    return Condensed(N=N, n=n, m=m, nv=nv, T=T, Zx=Zx, Zv=Zv, rows_k=np.array(rk, dtype=int),
                     rows_i=np.array(ri, dtype=int), rs=rs, Cw=rs[:, None] * Cw_raw,
                     Cx=rs[:, None] * nom_x, Ct=rs[:, None] * Ct_raw, t_steps=t_steps, sy=sy,
                     Yw=Yw, Yx=Yx, Yv_raw=Yv_raw, Yx_raw=Yx_raw, nom_x=nom_x, nom_v=nom_v)
