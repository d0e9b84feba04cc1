"""The two online solve paths, each set up once per design.

* :class:`SocpPath` (exact): the disturbance bounds ||sy_k y_k|| <= t_k as second-order cones,
  solved by Clarabel through its own API, data updated in place (``solver.update(q=, b=)``).
* :class:`QpPath` (sound polyhedral): ||y||_2 <= ||y||_1, written as sigma' y <= t for the 2^q
  sign vectors sigma (the 1-norm ball is inscribed in the 2-norm ball, so any t it admits bounds
  the 2-norm too), solved by OSQP warm-started, ``update(q=, u=)`` per solve;
  :class:`DaqpPath` the same QP by DAQP.

Both minimize ||w||^2 + du_weight ||u_0 - u_prev||^2 + slack_lin sum(s) + slack_quad ||s||^2
[+ du_slack_lin s_du + du_slack_quad s_du^2].

First-input rate rows (always present, so the structure never changes): with
u_0 = -K_0 x0 + T0 w_0 and c = u_prev + K_0 x0, the bound |u_0 - u_prev| <= du_max reads, per
component j and normalized by ||T0_j||,

    +T0_j w_0 / ||T0_j|| <= (du_max_j + c_j) / ||T0_j|| [+ s_du]
    -T0_j w_0 / ||T0_j|| <= (du_max_j - c_j) / ||T0_j|| [+ s_du]

(one slack s_du >= 0 for all of them when soft). With ``du_horizon`` the same bound is also
put on the NOMINAL input changes u_k - u_{k-1} = (-K_k z_k + v_k) - (-K_{k-1} z_{k-1} + v_{k-1}),
k = 1..N-1 (affine in w and x0; no margins: these rows shape the plan, they do not bound the
true future inputs, which the error feedback changes; only the first input is applied); when
soft they have their own slack (row-slack weights), so they never loosen the first input's.
An infinite bound (or no ``u_prev``) puts the right-hand sides at the "no constraint" clip
``O_CLIP`` in the QPs (an active-set method and ADMM never touch an inactive row). Clarabel
(interior point) is slowed down by such a row (its cone slack ~1e9: 17 -> 34 iterations on the
vehicle; even 1e3 costs one), so the SOCP switches the rows off instead by a partial update of
their coefficients in A to zero with b = 1 (the sparsity and the equilibration of the setup, done
with the real coefficients, are unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .condensed import O_CLIP, Condensed

__all__ = ["DaqpPath", "PathResult", "QpPath", "SocpPath"]


@dataclass
class PathResult:
    """Raw outcome: status "solved", "infeasible" or "failed" (with the solver's own word).

    ``s`` the row slacks (normalized), ``sd`` the rate-row slack (normalized, None if hard)."""

    status: str
    raw_status: str
    w: np.ndarray | None = None
    t: np.ndarray | None = None
    s: np.ndarray | None = None
    iterations: int = 0
    sd: float | None = None
    sd_plan: float | None = None  # the planning rows' slack (du_horizon, soft)


class _Base:
    def reset(self) -> None:
        """Forget any warm start (no-op for paths that keep none, e.g. Clarabel's)."""

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float,
                 du_slack: tuple[float, float] | None = None,
                 K: np.ndarray | None = None) -> None:
        self.cd = cd
        self.K0 = K0
        self.soft = bool(soft) and cd.nrows > 0
        self.ns = cd.nrows if self.soft else 0
        # one slack for the first-input rate rows (+ one for the planning rows, du_horizon)
        self.nsd = (2 if K is not None else 1) if bool(soft) else 0
        self.du_weight = float(du_weight)
        self.slack_lin = float(slack_lin)
        self.slack_quad = float(slack_quad)
        dl, dq = du_slack if du_slack is not None else (slack_lin, slack_quad)
        self.du_slack_lin, self.du_slack_quad = float(dl), float(dq)
        m = cd.m
        self.T0 = cd.T[:m, :m]
        Pw = 2.0 * np.eye(cd.nv)
        if self.du_weight > 0:
            Pw[:m, :m] += 2.0 * self.du_weight * self.T0.T @ self.T0
        self.Pw = Pw
        # rate rows: sign (A w + G x0 - P u_prev) <= du_max_j, normalized by ||A||; first the
        # 2m rows of k = 0 (+, then -), then (with K: du_horizon) 2m per k = 1..N-1
        nv, n = cd.nv, cd.n
        A = [np.hstack([self.T0, np.zeros((m, nv - m))])]
        G = [-K0]
        Pm = [np.eye(m)]
        if K is not None:
            def unom(k):  # nominal u_k = Ux x0 + Uw w
                sel = np.zeros((m, nv))
                sel[:, k * m:(k + 1) * m] = np.eye(m)
                return -K[k] @ cd.Zx[k], (sel - K[k] @ cd.Zv[k]) @ cd.T
            for k in range(1, min(K.shape[0], cd.N)):  # the K given: the planned steps + 1
                gx1, aw1 = unom(k)
                gx0, aw0 = unom(k - 1)
                A.append(aw1 - aw0)
                G.append(gx1 - gx0)
                Pm.append(np.zeros((m, m)))
        Dw, Dg, Dp, tn = [], [], [], []
        for a, g, pm in zip(A, G, Pm, strict=True):
            nrm = np.maximum(np.linalg.norm(a, axis=1), 1e-12)
            for sgn in (1.0, -1.0):
                Dw.append(sgn * a / nrm[:, None])
                Dg.append(sgn * g)
                Dp.append(sgn * pm)
                tn.append(nrm)
        self.Dw, self.Dg, self.Dp = np.vstack(Dw), np.vstack(Dg), np.vstack(Dp)
        self.tn = np.concatenate(tn)
        self.Dj = np.tile(np.arange(m), len(Dw))  # input component of each row
        self.ndu = self.Dw.shape[0]
        del n

    def q_w(self, x0: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        q = np.zeros(self.cd.nv)
        if self.du_weight > 0 and u_prev is not None:
            q[: self.cd.m] = -2.0 * self.du_weight * self.T0.T @ (u_prev + self.K0 @ x0)
        return q

    def b_rows(self, x0: np.ndarray, o: np.ndarray) -> np.ndarray:
        cd = self.cd
        b = cd.rs * o[cd.rows_i] - cd.Cx @ x0
        return np.clip(b, -O_CLIP, O_CLIP)

    def b_du(self, x0: np.ndarray, u_prev: np.ndarray | None,
             du_max: np.ndarray | None) -> np.ndarray:
        """Right-hand sides of the 2m rate rows (O_CLIP: no bound)."""
        if u_prev is None or du_max is None:
            return np.full(self.ndu, O_CLIP)
        dmr = du_max[self.Dj]
        with np.errstate(invalid="ignore"):
            b = (dmr - self.Dg @ x0 + self.Dp @ u_prev) / self.tn
        b = np.where(np.isfinite(dmr), b, O_CLIP)
        return np.clip(b, -O_CLIP, O_CLIP)

    def _slack_cols(self, nrows: int, kind: str) -> sp.csc_matrix:
        """Columns (s, s_du) of a block of rows: "rows" -I on s, "du" -1 on s_du, "none" 0."""
        ns, nsd = self.ns, self.nsd
        if kind == "rows":
            blk = [-sp.identity(ns, format="csc") if ns else sp.csc_matrix((nrows, 0)),
                   sp.csc_matrix((nrows, nsd))]
        elif kind == "du":
            cols = np.zeros((nrows, nsd))
            if nsd:
                m2 = 2 * self.cd.m
                cols[:m2, 0] = -1.0  # first-input rows
                cols[m2:, nsd - 1] = -1.0  # planning rows
            blk = [sp.csc_matrix((nrows, ns)), sp.csc_matrix(cols)]
        else:
            blk = [sp.csc_matrix((nrows, ns)), sp.csc_matrix((nrows, nsd))]
        return sp.hstack(blk, format="csc")

    def _objective_blocks(self, t_reg: float) -> tuple[list, np.ndarray]:
        nv, nt, ns, nsd = self.cd.nv, self.cd.nt, self.ns, self.nsd
        blocks = [sp.csc_matrix(self.Pw), t_reg * sp.identity(nt, format="csc")]
        if ns:
            blocks.append(2.0 * self.slack_quad * sp.identity(ns, format="csc"))
        quad = [self.du_slack_quad, self.slack_quad][:nsd]
        if nsd:
            blocks.append(sp.diags(2.0 * np.array(quad), format="csc"))
        q = np.zeros(nv + nt + ns + nsd)
        q[nv + nt: nv + nt + ns] = self.slack_lin
        q[nv + nt + ns:] = [self.du_slack_lin, self.slack_lin][:nsd]
        return blocks, q

    def _split(self, x: np.ndarray, res: PathResult, clip: bool) -> PathResult:
        cd = self.cd
        nv, nt, ns = cd.nv, cd.nt, self.ns
        res.w = x[:nv].copy()
        res.t = x[nv: nv + nt].copy()
        if ns:
            s = x[nv + nt: nv + nt + ns]
            res.s = np.maximum(s, 0.0) if clip else s.copy()
        if self.nsd:
            res.sd = max(float(x[nv + nt + ns]), 0.0)
        if self.nsd == 2:
            res.sd_plan = max(float(x[nv + nt + ns + 1]), 0.0)
        return res


class SocpPath(_Base):
    """Exact path: Clarabel SOCP, set up once, data updated per solve."""

    name = "socp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None,
                 du_slack: tuple[float, float] | None = None,
                 K: np.ndarray | None = None) -> None:
        import clarabel

        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad, du_slack, K)
        self._clarabel = clarabel
        nv, nt, ns, nsd, nr = cd.nv, cd.nt, self.ns, self.nsd, cd.nrows
        q = cd.Yw.shape[1] if nt else 0
        self.nx = nv + nt + ns + nsd
        blocks, self.q_base = self._objective_blocks(0.0)
        self.P = sp.block_diag(blocks, format="csc")
        # constraints: nonneg rows (envelope, rate, slacks >= 0), then one SOC per epigraph
        A_rows = [sp.hstack([sp.csc_matrix(cd.Cw), sp.csc_matrix(cd.Ct),
                             self._slack_cols(nr, "rows")]),
                  sp.hstack([sp.csc_matrix(self.Dw), sp.csc_matrix((self.ndu, nt)),
                             self._slack_cols(self.ndu, "du")])]
        if ns + nsd:
            A_rows.append(sp.hstack([sp.csc_matrix((ns + nsd, nv + nt)),
                                     -sp.identity(ns + nsd)]))
        cones = []
        nn = nr + self.ndu + ns + nsd
        cones.append(clarabel.NonnegativeConeT(nn))
        for a in range(nt):
            top = sp.csc_matrix(([-1.0], ([0], [nv + a])), shape=(1, self.nx))
            body = sp.hstack([sp.csc_matrix(-cd.Yw[a]), sp.csc_matrix((q, nt + ns + nsd))])
            A_rows += [top, body]
            cones.append(clarabel.SecondOrderConeT(1 + q))
        self.A = sp.vstack(A_rows, format="csc")
        self.A.sort_indices()
        self.cones = cones
        # b = [rows part; rate part; 0; Bx x0 for the SOC rows]
        self.nn = nn
        self.Bx = np.zeros((self.A.shape[0] - nn, cd.n))
        for a in range(nt):
            self.Bx[a * (1 + q) + 1:(a + 1) * (1 + q)] = cd.Yx[a]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        for key, val in (options or {}).items():
            if not hasattr(st, key):
                raise ValueError(f"unknown Clarabel setting {key!r}")
            setattr(st, key, val)
        st.input_sparse_dropzeros = False
        self.settings = st
        self.solver = None
        # entries of A.data that hold the rate rows' w coefficients (switched to 0 when off)
        r0 = cd.nrows
        rows_of = self.A.indices
        cols_of = np.repeat(np.arange(self.nx), np.diff(self.A.indptr))
        self._du_idx = np.flatnonzero((rows_of >= r0) & (rows_of < r0 + self.ndu)
                                      & (cols_of < nv)).astype(np.int64)
        self._du_val = self.A.data[self._du_idx].copy()
        self._du_on = True  # the state of the rows in the solver

    def _vectors(self, x0, o, u_prev, du_max):
        cd = self.cd
        q = self.q_base.copy()
        q[: cd.nv] += self.q_w(x0, u_prev)
        b = np.zeros(self.A.shape[0])
        b[: cd.nrows] = self.b_rows(x0, o)
        on = u_prev is not None and du_max is not None
        b[cd.nrows: cd.nrows + self.ndu] = self.b_du(x0, u_prev, du_max) if on else 1.0
        b[self.nn:] = self.Bx @ x0
        return q, b, on

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None,
              du_max: np.ndarray | None = None) -> PathResult:
        q, b, on = self._vectors(x0, o, u_prev, du_max)
        if self.solver is None:
            self.solver = self._clarabel.DefaultSolver(self.P, q, self.A, b, self.cones,
                                                       self.settings)
        if on != self._du_on:
            vals = self._du_val if on else np.zeros_like(self._du_val)
            self.solver.update(A=(self._du_idx, vals), q=q, b=b)
            self._du_on = on
        else:
            self.solver.update(q=q, b=b)
        r = self.solver.solve()
        raw = str(r.status)
        res = PathResult(status="failed", raw_status=raw, iterations=int(r.iterations))
        if raw in ("Solved", "AlmostSolved"):
            res.status = "solved"
        elif raw in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            res.status = "infeasible"
            return res
        else:
            return res
        return self._split(np.asarray(r.x), res, clip=False)


class QpPath(_Base):
    """Sound QP path with the 1-norm bound, solved by OSQP (set up once, warm-started).

    ||sy y||_1 <= t is written as sigma' (Yw w + Yx x0) <= t for the 2^q sign vectors sigma
    (no extra variables, no equality rows). Row order: envelope rows, sign rows, rate rows,
    slacks >= 0.
    """

    name = "qp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None,
                 du_slack: tuple[float, float] | None = None,
                 K: np.ndarray | None = None) -> None:
        import itertools

        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad, du_slack, K)
        nv, nt, ns, nsd, nr = cd.nv, cd.nt, self.ns, self.nsd, cd.nrows
        q = cd.Yw.shape[1] if nt else 0
        self.nx = nv + nt + ns + nsd
        blocks, self.q_base = self._objective_blocks(1e-8)
        self.P = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        sig = np.array(list(itertools.product((1.0, -1.0), repeat=q))) if q else np.zeros((0, 0))
        nsg = sig.shape[0] if nt else 0
        rows = [sp.hstack([sp.csc_matrix(cd.Cw), sp.csc_matrix(cd.Ct),
                           self._slack_cols(nr, "rows")])]
        if nt:
            # sigma' Yw_a w - t_a <= -sigma' Yx_a x0
            SW = np.concatenate([sig @ cd.Yw[a] for a in range(nt)])
            ST = sp.kron(sp.identity(nt), -np.ones((nsg, 1)))
            rows.append(sp.hstack([sp.csc_matrix(SW), ST, self._slack_cols(nt * nsg, "none")]))
            self.SX = np.concatenate([sig @ cd.Yx[a] for a in range(nt)])
        else:
            self.SX = np.zeros((0, cd.n))
        rows.append(sp.hstack([sp.csc_matrix(self.Dw), sp.csc_matrix((self.ndu, nt)),
                               self._slack_cols(self.ndu, "du")]))
        if ns + nsd:
            rows.append(sp.hstack([sp.csc_matrix((ns + nsd, nv + nt)),
                                   sp.identity(ns + nsd)]))
        self.A = sp.vstack(rows, format="csc")
        self.nr, self.nsig = nr, nt * nsg
        self.i_du = nr + self.nsig  # first rate row
        mrows = self.A.shape[0]
        self.l_base = np.full(mrows, -np.inf)
        self.l_base[self.i_du + self.ndu:] = 0.0
        self.u_base = np.full(mrows, np.inf)
        settings = dict(verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=True,
                        max_iter=10000, warm_starting=True, scaling=10, adaptive_rho=True)
        settings.update(options or {})
        self._settings = settings
        self._setup_solver()

    def _setup_solver(self) -> None:
        """(Re)create the OSQP solver: a fresh one has no warm start and its initial rho."""
        import osqp

        self.solver = osqp.OSQP()
        self.solver.setup(P=self.P, q=self.q_base.copy(), A=self.A, l=self.l_base.copy(),
                          u=self.u_base.copy(), **self._settings)

    def reset(self) -> None:
        """Forget the warm start, so that a solve sequence does not depend on earlier ones."""
        self._setup_solver()

    def _upper(self, x0, o, u_prev, du_max, base: np.ndarray, off: int) -> np.ndarray:
        up = base.copy()
        up[off: off + self.nr] = self.b_rows(x0, o)
        up[off + self.nr: off + self.i_du] = -self.SX @ x0
        up[off + self.i_du: off + self.i_du + self.ndu] = self.b_du(x0, u_prev, du_max)
        return up

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None,
              du_max: np.ndarray | None = None) -> PathResult:
        cd = self.cd
        q = self.q_base.copy()
        q[: cd.nv] += self.q_w(x0, u_prev)
        up = self._upper(x0, o, u_prev, du_max, self.u_base, 0)
        self.solver.update(q=q, u=up)
        try:
            r = self.solver.solve(raise_error=False)
        except TypeError:  # OSQP < 1.0 has no raise_error
            r = self.solver.solve()
        raw = str(r.info.status)
        res = PathResult(status="failed", raw_status=raw, iterations=int(r.info.iter))
        low = raw.lower()
        if "infeasible" in low and "inaccurate" not in low and "dual" not in low:
            res.status = "infeasible"
            return res
        if not low.startswith("solved") or r.x is None or not np.all(np.isfinite(r.x)):
            return res
        res.status = "solved"
        return self._split(np.asarray(r.x), res, clip=True)


class DaqpPath(QpPath):
    """The same sound QP as :class:`QpPath`, solved by DAQP (dense dual active set).

    Matrices are dense and built once; each solve passes only the new bounds and linear cost,
    warm-started from the previous active set. A tiny weight (1e-6) on t makes the Hessian
    definite (the constraints are unchanged, so soundness is not affected). Slacks >= 0 are
    simple bounds.
    """

    name = "qp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None,
                 du_slack: tuple[float, float] | None = None,
                 K: np.ndarray | None = None) -> None:
        import daqp

        opts = dict(options or {})
        self._daqp_settings = {k: opts.pop(k) for k in list(opts)
                               if k in ("iter_limit", "primal_tol", "dual_tol", "eps_prox",
                                        "cycle_tol", "time_limit")}
        if opts:
            raise ValueError(f"unknown DAQP setting(s) {sorted(opts)}")
        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad, options=None,
                         du_slack=du_slack, K=K)
        self._daqp = daqp
        H = self.P.toarray()
        H = H + np.triu(H, 1).T
        nv, nt = cd.nv, cd.nt
        H[nv:nv + nt, nv:nv + nt] += 2e-6 * np.eye(nt)
        self.H = np.ascontiguousarray(H)
        nb = self.nx  # simple bounds on every variable first
        Afull = self.A.toarray()
        self.Ad = np.ascontiguousarray(Afull[: self.i_du + self.ndu])
        mr = self.Ad.shape[0]
        self.blo = np.concatenate([np.full(nb, -1e30), np.full(mr, -1e30)])
        self.bup = np.concatenate([np.full(nb, 1e30), np.zeros(mr)])
        self.blo[nv + nt: nb] = 0.0  # slacks (rows and rate) >= 0
        self.sense = np.zeros(nb + mr, dtype=np.int32)
        self._nb = nb
        self.model = None

    def _setup_solver(self) -> None:
        """DAQP sets its model up on the first solve; no OSQP solver here."""
        self.solver = None

    def reset(self) -> None:
        """Forget the warm active set (the model is set up again on the next solve)."""
        self.model = None

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None,
              du_max: np.ndarray | None = None) -> PathResult:
        cd = self.cd
        f = self.q_base.copy()
        f[: cd.nv] += self.q_w(x0, u_prev)
        bup = self._upper(x0, o, u_prev, du_max, self.bup, self._nb)
        if self.model is None:
            self.model = self._daqp.Model()
            self.model.setup(self.H, f, self.Ad, bup, self.blo, self.sense)
            st = self.model.settings
            st.update(self._daqp_settings)
            self.model.settings = st
        else:
            self.model.update(f=f, bupper=bup)
        x, _fval, flag, info = self.model.solve()
        it = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        res = PathResult(status="failed", raw_status=f"daqp exitflag {flag}", iterations=it)
        if flag == -1:
            res.status = "infeasible"
            return res
        if flag not in (1, 2) or x is None or not np.all(np.isfinite(x)):
            return res
        res.status = "solved"
        return self._split(np.asarray(x), res, clip=True)
