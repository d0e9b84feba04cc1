"""The online problem of one design, built once; per solve only vectors change, in place.

Variables x = [w (nv), t (nt), s_du (nsd)]: the scaled offsets w (v = T w, so
sum_k v_k' Rbar_k v_k = ||w||^2), the scaled disturbance-bound epigraphs t_a >= ||sy_a y_a||
(:mod:`.condensed`), and, when soft, one slack for the first-input rate rows (+ one for the
planning rate rows, ``du_horizon``). The per-row slacks of the soft envelope rows are not
variables here: a backend adds them as variables (OSQP, Clarabel) or as the solver's native soft
constraints (DAQP); both give the same problem

    min  0.5 x'H x + f'x + sum_r (slack_lin s_r + slack_quad s_r^2)
    s.t. A_env x <= b_env + s  (s >= 0; s = 0 when hard)           envelope rows
         A_sig x <= b_sig                                   (qp)   1-norm epigraphs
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

import itertools
from dataclasses import dataclass

import numpy as np

from .condensed import O_CLIP, Condensed
from .settings import GCMPCSettings

__all__ = ["Formulation", "PathResult"]


@dataclass
class PathResult:
    """Raw outcome of one backend solve: status "solved", "infeasible" or "failed" (with the
    solver's own word in ``raw_status``); ``limit`` names the limit that stopped the solver
    ("iteration limit", "time limit"; "" otherwise).

    ``w``, ``t`` the variables; ``s`` the row slacks (normalized, None if hard), ``sd`` the
    first-input rate slack and ``sd_plan`` the planning rows' slack (normalized, None if hard).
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
            # ||sy y||_1 <= t as sigma' (Yw w + Yx x0) <= t for the 2^q sign vectors sigma
            q = cd.Yw.shape[1]
            sig = np.array(list(itertools.product((1.0, -1.0), repeat=q)))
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
        self.b_env = self.b[: self.nrows]
        self.b_sig = self.b[self.nrows: self.nrows + self.nsig]
        self.b_du = self.b[self.nrows + self.nsig:]
        self.du_on = False  # the rate rows bind this step
        self._o_rows = np.zeros(self.nrows)
        # the additive channel's constant tightening, normalized (None without one: no work)
        self._b_const = cd.rs * cd.const_rows if np.any(cd.const_rows) else None
        self._tmp_du = np.zeros(self.ndu)
        self.x0 = np.zeros(n)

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
        res.w, res.t = x[:nv], x[nv:nv + nt]
        if slack_from is not None:
            res.s = np.maximum(x[slack_from:], 0.0)
        if self.nsd:
            res.sd = max(float(x[nv + nt]), 0.0)
            if self.nsd == 2:
                res.sd_plan = max(float(x[nv + nt + 1]), 0.0)
        return res

    def update(self, x0: np.ndarray, o_ext: np.ndarray, u_prev: np.ndarray | None,
               du_max: np.ndarray | None) -> None:
        """Write f and b for measured state x0, bounds ``o_ext`` (the design's o, then the
        extra rows' bounds), previous input and rate bound (None: no rate bound)."""
        cd = self.cd
        self.x0 = x0
        b = self.b_env
        o_ext.take(cd.rows_i, out=self._o_rows)
        np.multiply(self._o_rows, cd.rs, out=b)
        if self._b_const is not None:  # rs (o - const): the additive channel's tightening
            b -= self._b_const
        b -= np.dot(cd.Cx, x0)
        np.minimum(b, O_CLIP, out=b)  # an infinite bound: "no constraint" (o is never NaN)
        if self.nsig:
            np.dot(self._neg_SX, x0, out=self.b_sig)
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
        np.minimum(bd, O_CLIP, out=bd)
