"""The online problem of one design, built once; per solve only vectors change, in place.

Variables x = [w (nv), t (nt), s_du (nsd)]: the scaled offsets w (v = T w, so
sum_k v_k' Rbar_k v_k = ||w||^2), the scaled disturbance-bound epigraphs t_a >= ||sy_a y_a||
(:mod:`.condensed`), and, when soft, one slack for the first-input rate rows (+ one for the
planning rate rows, ``du_horizon``). The per-row slacks of the soft envelope rows are not
variables here: a backend adds them as variables (OSQP, Clarabel) or as the solver's native soft
constraints (DAQP); both give the same problem

    min  0.5 x'H x + f'x + sum_r (slack_lin s_r + slack_quad s_r^2)
    s.t. A_env x <= b_env + s  (s >= 0; s = 0 when hard)           envelope rows
         A_sig x <= b_sig                                   (qp)   polyhedral epigraphs
         ||Yw_a w + Yx_a x0|| <= t_a                        (socp) exact epigraphs
         A_du x <= b_du                                            rate rows (with s_du)

H, the A blocks and every scaling are computed here once per design; ``update(x0, o, u_prev,
du_max)`` writes f and the b vectors (views of one array ``b`` = [b_env; b_sig; b_du]) in place.

Rate rows: with u_0 = -K_0 x0 + T0 w_0 and c = u_prev + K_0 x0, |u_0 - u_prev| <= du_max reads,
per component j and normalized by ||T0_j||,

    +T0_j w_0 / ||T0_j|| <= (du_max_j + c_j) / ||T0_j|| [+ s_du]
    -T0_j w_0 / ||T0_j|| <= (du_max_j - c_j) / ||T0_j|| [+ s_du]

With ``du_horizon`` the same bound is also put on the NOMINAL input changes u_k - u_{k-1},
k = 1..h (affine in w and x0; no margins: these rows shape the plan, they do not bound the true
future inputs; only the first input is applied), with their own slack. An infinite bound (or no
``u_prev``) puts the right-hand side at the clip ``O_CLIP`` ("no constraint"); the SOCP backend
switches the rows off instead (see :mod:`.backend_clarabel`).

Extra rows (e.g. a terminal set on z_N) enter through :class:`.condensed.ExtraRows` at
``condense`` time: they become envelope rows like the design's, with their own margin
coefficients and bounds, and every backend sees them without change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .condensed import O_CLIP, Condensed
from .normbound import norm_bound_rows
from .settings import GCMPCSettings

__all__ = ["Formulation", "PathResult", "all_finite"]


def all_finite(a: np.ndarray) -> bool:
    """Every entry of the float vector ``a`` finite: a'a is finite then (NaN and inf propagate;
    only entries beyond ~1e154 overflow it, and those get the exact test)."""
    return math.isfinite(a.dot(a)) or bool(np.isfinite(a).all())


@dataclass
class PathResult:
    """Raw outcome of one backend solve: status "solved", "infeasible" or "failed" (with the
    solver's own word in ``raw_status``); ``limit`` names the limit that stopped the solver
    ("iteration limit", "time limit"; "" otherwise).

    ``w``, ``t`` the variables (views of ``x`` = [w, t, rate slacks]); ``s`` the row slacks
    (normalized, None if hard or ``native_soft``: the solver's own soft rows, whose slacks are
    the rows' excess at the solution, computed by the caller), ``sd`` the first-input rate
    slack and ``sd_plan`` the planning rows' slack (normalized, None if hard).
    """

    status: str
    raw_status: str
    w: np.ndarray | None = None
    t: np.ndarray | None = None
    s: np.ndarray | None = None
    iterations: int = 0
    sd: float | None = None
    sd_plan: float | None = None
    limit: str = ""
    x: np.ndarray | None = None
    native_soft: bool = False


class Formulation:
    """The online problem of one condensed design, for the ``kind`` "qp" or "socp"."""

    def __init__(self, cd: Condensed, K: np.ndarray, settings: GCMPCSettings, kind: str) -> None:
        self.cd, self.kind = cd, kind
        m, nv, nt, n = cd.m, cd.nv, cd.nt, cd.n
        self.K0 = K[0]
        h = settings.horizon_steps(cd.N)
        self.soft = settings.soft and cd.nrows > 0
        self.nsd = (2 if h else 1) if settings.soft else 0
        self.nx = nv + nt + self.nsd
        self.row_lin, self.row_quad = settings.slack_weights
        self.du_lin, self.du_quad = settings.du_slack_weights  # type: ignore[misc]
        self.du_weight = settings.du_weight
        self.T0 = cd.T[:m, :m]
        # objective
        H = np.zeros((self.nx, self.nx))
        H[:nv, :nv] = 2.0 * np.eye(nv)
        if self.du_weight > 0:
            H[:m, :m] += 2.0 * self.du_weight * self.T0.T @ self.T0
        f0 = np.zeros(self.nx)
        sd = slice(nv + nt, self.nx)
        H[sd, sd] = np.diag(2.0 * np.array([self.du_quad, self.row_quad][: self.nsd]))
        f0[sd] = [self.du_lin, self.row_lin][: self.nsd]
        self.H, self.f0 = H, f0
        self._du_lin_coef = -2.0 * self.du_weight * self.T0.T  # f[:m] = coef @ (u_prev + K0 x0)
        # rate rows: sign (A w + G x0 - P u_prev) <= du_max_j, normalized by ||A||: the 2m rows
        # of k = 0 (+, then -), then 2m per planned step k = 1..h
        Aw = [np.hstack([self.T0, np.zeros((m, nv - m))])]
        Gx = [-self.K0]
        Pm = [np.eye(m)]

        def unom(k: int) -> tuple[np.ndarray, np.ndarray]:  # nominal u_k = Ux x0 + Uw w
            sel = np.zeros((m, nv))
            sel[:, k * m:(k + 1) * m] = np.eye(m)
            return -K[k] @ cd.Zx[k], (sel - K[k] @ cd.Zv[k]) @ cd.T

        for k in range(1, h + 1):
            gx1, aw1 = unom(k)
            gx0, aw0 = unom(k - 1)
            Aw.append(aw1 - aw0)
            Gx.append(gx1 - gx0)
            Pm.append(np.zeros((m, m)))
        Dw, Dg, Dp, tn = [], [], [], []
        for a, g, pm in zip(Aw, Gx, Pm, strict=True):
            nrm = np.maximum(np.linalg.norm(a, axis=1), 1e-12)
            for sgn in (1.0, -1.0):
                Dw.append(sgn * a / nrm[:, None])
                Dg.append(sgn * g / nrm[:, None])
                Dp.append(sgn * pm / nrm[:, None])
                tn.append(nrm)
        self.Dw, self.Dg, self.Dp = np.vstack(Dw), np.vstack(Dg), np.vstack(Dp)
        self.tn = np.concatenate(tn)
        self.tn0 = float(self.tn[0])  # the first rate row's norm, as a float (_finish, m = 1)
        self._inv_tn = 1.0 / self.tn
        self.Dj = np.tile(np.arange(m), len(Dw))  # input component of each rate row
        self.ndu = self.Dw.shape[0]
        # constraint blocks (dense, columns = x)
        self.A_env = np.hstack([cd.Cw, cd.Ct, np.zeros((cd.nrows, self.nsd))])
        du_cols = np.zeros((self.ndu, self.nsd))
        if self.nsd:
            du_cols[: 2 * m, 0] = -1.0  # first-input rows
            du_cols[2 * m:, self.nsd - 1] = -1.0  # planning rows
        self.A_du = np.hstack([self.Dw, np.zeros((self.ndu, nt)), du_cols])
        if kind == "qp" and nt:
            # ||sy y||_2 <= t as S_i (Yw w + Yx x0) <= t for the rows S of the norm bound
            # (settings.qp_norm; "1-norm": the 2^q sign vectors sigma, ||y||_1 = max sigma'y)
            q = cd.Yw.shape[1]
            sig = norm_bound_rows(q, settings.qp_norm)
            nsg = sig.shape[0]
            SW = np.concatenate([sig @ cd.Yw[a] for a in range(nt)])
            ST = np.kron(np.eye(nt), -np.ones((nsg, 1)))
            self.A_sig = np.hstack([SW, ST, np.zeros((nt * nsg, self.nsd))])
            self._neg_SX = -np.concatenate([sig @ cd.Yx[a] for a in range(nt)])
        else:
            self.A_sig = np.zeros((0, self.nx))
            self._neg_SX = np.zeros((0, n))
        self.nrows, self.nsig = cd.nrows, self.A_sig.shape[0]
        # per-step vectors, updated in place
        self.f = f0.copy()
        self.b = np.zeros(self.nrows + self.nsig + self.ndu)
        # constant part of the right-hand sides (normalized), set at construction (the input
        # map reads it at the first update), the same on both update paths
        self.b0 = np.zeros(self.b.size)
        # rs (o - const): the additive channel's constant tightening of the envelope rows
        self.b0[: self.nrows] = -cd.rs * cd.const_rows
        self.b_env = self.b[: self.nrows]
        self.b_sig = self.b[self.nrows: self.nrows + self.nsig]
        self.b_du = self.b[self.nrows + self.nsig:]
        self.du_on = False  # the rate rows bind this step
        self._o_rows = np.zeros(self.nrows)
        self._tmp_du = np.zeros(self.ndu)
        self.x0 = np.zeros(n)
        self.n_o = -1  # the length of o_ext the input map is built for (at the first update)
        self._output_map()

    def _input_map(self, no: int) -> None:
        """The per-step maps as two matrices, so that a step is two matrix-vector products.

        Input map ``Z`` on z = [x0 (n), o_ext (no), u_prev (m), du_max (m), 1]:
        ``Z @ z = [b_env; b_sig; b_du; f[:m]]`` (the last column is ``b0``; b_du and f[:m]
        only valid when u_prev / du_max are given: :meth:`update` fills them otherwise).
        Output map ``Post`` on [x (nx), x0 (n)]:
        ``Post @ [x; x0] = [Cw w; A_env x; y (N q); u_0 (m)]`` with y_k = (Ex - Eu K_k) z_k +
        Eu v_k the disturbance-bound arguments (phi_k = ||y_k||) and u_0 = -K_0 x0 + T0 w_0
        the first input."""
        cd = self.cd
        n, m = cd.n, cd.m
        self.n_o = no
        nb = self.b.size
        nz = n + no + 2 * m + 1  # z = [x0, o_ext, u_prev, du_max, 1]
        Z = np.zeros((nb + m, nz))
        r0, r1, r2 = self.nrows, self.nrows + self.nsig, nb
        Z[:r0, :n] = -cd.Cx
        Z[np.arange(r0), n + cd.rows_i] = cd.rs
        Z[r0:r1, :n] = self._neg_SX
        Z[r1:r2, :n] = -self.Dg
        Z[r1:r2, n + no:n + no + m] = self.Dp
        Z[r1 + np.arange(self.ndu), n + no + m + self.Dj] = self._inv_tn
        if self.du_weight > 0:
            Z[r2:, :n] = self._du_lin_coef @ self.K0
            Z[r2:, n + no:n + no + m] = self._du_lin_coef
        Z[:nb, -1] = self.b0
        self.Z = np.ascontiguousarray(Z)
        self._z = np.zeros(nz)
        self._z[-1] = 1.0  # z's constant entry (nothing else writes it)
        self._zb = np.zeros(nb + m)
        # update()'s views of z and Z z, made once: x0, o_ext, u_prev, du_max; the b and f parts
        self._z_x, self._z_o = self._z[:n], self._z[n:n + no]
        self._z_u, self._z_d = self._z[n + no:n + no + m], self._z[n + no + m:n + no + 2 * m]
        self._zb_b, self._zb_f = self._zb[:nb], self._zb[nb:]
        self._f_m = self.f[:m]

    def _output_map(self) -> None:
        """See :meth:`_input_map`."""
        cd = self.cd
        n, m, nv = cd.n, cd.m, cd.nv
        r0 = self.nrows
        q = cd.Yv_raw.shape[1]
        self.q = q
        Post = np.zeros((2 * self.nrows + cd.N * q + m, self.nx + n))
        Post[:r0, :nv] = cd.Cw
        Post[r0:2 * r0, :self.nx] = self.A_env
        y0 = 2 * r0
        Post[y0:y0 + cd.N * q, :nv] = cd.Yv_raw.reshape(cd.N * q, nv) @ cd.T
        Post[y0:y0 + cd.N * q, self.nx:] = cd.Yx_raw.reshape(cd.N * q, n)
        Post[y0 + cd.N * q:, :m] = self.T0
        Post[y0 + cd.N * q:, self.nx:] = -self.K0
        self.Post = np.ascontiguousarray(Post)
        self._xz = np.zeros(self.nx + n)
        self._post = np.zeros(Post.shape[0])
        self.Cw_w = self._post[:r0]
        self.Aenv_x = self._post[r0:2 * r0]
        self.y = self._post[y0:y0 + cd.N * q]
        self.u0 = self._post[y0 + cd.N * q:]

    def post(self, x: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``Post @ [x; x0]`` into the views ``Cw_w``, ``Aenv_x``, ``y``, ``u0`` (one product)."""
        xz = self._xz
        xz[: self.nx] = x
        xz[self.nx:] = x0
        return np.dot(self.Post, xz, out=self._post)

    @property
    def A_qp(self) -> np.ndarray:
        """All linear rows [A_env; A_sig; A_du] in the order of ``b``."""
        return np.vstack([self.A_env, self.A_sig, self.A_du])

    def solved(self, x: np.ndarray, res: PathResult, slack_from: int | None) -> PathResult:
        """``res`` filled from a backend's solution ``x = [w, t, rate slacks, row slacks]``
        (views of ``x``): status "solved", the variables, the rate slacks and, where the backend
        carries explicit row slacks from index ``slack_from`` on, those."""
        nv, nt = self.cd.nv, self.cd.nt
        res.status = "solved"
        res.x = x[:self.nx]
        res.w, res.t = x[:nv], x[nv:nv + nt]
        if slack_from is not None:
            res.s = np.maximum(x[slack_from:], 0.0)
        if self.nsd:
            res.sd = max(x.item(nv + nt), 0.0)
            if self.nsd == 2:
                res.sd_plan = max(x.item(nv + nt + 1), 0.0)
        return res

    def update(self, x0: np.ndarray, o_ext: np.ndarray, u_prev: np.ndarray | None,
               du_max: np.ndarray | None) -> None:
        """Write f and b for measured state x0, bounds ``o_ext`` (the design's o, then the
        extra rows' bounds), previous input and rate bound (None: no rate bound).

        One product ``Z @ z`` (:meth:`_input_map`) when every entry is finite; otherwise (an
        infinite bound: "no constraint") block by block, :meth:`update_blocks` (the same
        vectors; ``tests/test_gcmpc_online.py`` checks that they agree)."""
        if self.load(x0, o_ext, u_prev, du_max):
            self.update_loaded(x0, u_prev, du_max)
        else:
            self.update_blocks(x0, o_ext, u_prev, du_max)

    def load(self, x0: np.ndarray, o_ext: np.ndarray, u_prev: np.ndarray | None,
             du_max: np.ndarray | None) -> bool:
        """Write the input vector z of :meth:`_input_map` (0 for a missing u_prev / du_max);
        True when every entry is finite (z'z finite; the exact test is the caller's when not),
        so that :meth:`update_loaded` applies."""
        if o_ext.size != self.n_o:
            self._input_map(o_ext.size)
        self._z_x[...] = x0
        self._z_o[...] = o_ext
        self._z_u[...] = u_prev if u_prev is not None else 0.0
        self._z_d[...] = du_max if du_max is not None else 0.0
        z = self._z
        return math.isfinite(z.dot(z)) and (du_max is None or u_prev is not None)

    def update_loaded(self, x0: np.ndarray, u_prev: np.ndarray | None,
                      du_max: np.ndarray | None) -> None:
        """:meth:`update` from the input vector :meth:`load` wrote (and found finite)."""
        self.x0 = x0
        self.Z.dot(self._z, out=self._zb)
        np.minimum(self._zb_b, O_CLIP, out=self.b)  # a huge bound: "no constraint"
        has_u = u_prev is not None
        if not has_u:
            self._f_m[...] = 0.0
        elif self.du_weight > 0:
            self._f_m[...] = self._zb_f
        self.du_on = has_u and du_max is not None
        if not self.du_on:
            self.b_du.fill(O_CLIP)

    def update_blocks(self, x0: np.ndarray, o_ext: np.ndarray, u_prev: np.ndarray | None,
                      du_max: np.ndarray | None) -> None:
        """:meth:`update` block by block (any bounds, infinite ones included)."""
        cd = self.cd
        self.x0 = x0
        b = self.b_env
        o_ext.take(cd.rows_i, out=self._o_rows)
        np.multiply(self._o_rows, cd.rs, out=b)
        b -= np.dot(cd.Cx, x0)
        b += self.b0[: self.nrows]
        np.minimum(b, O_CLIP, out=b)  # an infinite bound: "no constraint" (o is never NaN)
        if self.nsig:
            np.dot(self._neg_SX, x0, out=self.b_sig)
            self.b_sig += self.b0[self.nrows:self.nrows + self.nsig]
        f = self.f
        m = cd.m
        if u_prev is None:
            f[:m] = 0.0
        elif self.du_weight > 0:  # -2 du_weight T0' (u_prev + K0 x0)
            np.dot(self._du_lin_coef, u_prev + np.dot(self.K0, x0), out=f[:m])
        self.du_on = u_prev is not None and du_max is not None
        bd = self.b_du
        if not self.du_on:
            bd.fill(O_CLIP)
            return
        # (du_max_j - Dg x0 + Dp u_prev) / ||A||, O_CLIP where du_max_j is infinite
        du_max.take(self.Dj, out=self._tmp_du)
        np.multiply(self._tmp_du, self._inv_tn, out=bd)
        bd -= np.dot(self.Dg, x0)
        bd += np.dot(self.Dp, u_prev)
        bd += self.b0[self.nrows + self.nsig:]
        np.minimum(bd, O_CLIP, out=bd)
