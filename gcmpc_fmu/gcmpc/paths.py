"""The two online solve paths, each set up once per design.

* :class:`SocpPath` (exact): the disturbance bounds ||sy_k y_k|| <= t_k as second-order cones,
  solved by Clarabel through its own API, data updated in place (``solver.update(q=, b=)``).
* :class:`QpPath` (sound polyhedral): ||y||_2 <= ||y||_1, written as y = lam+ - lam-,
  lam >= 0, t = sum(lam) (the 1-norm ball is inscribed in the 2-norm ball, so any t it admits
  bounds the 2-norm too), solved by OSQP warm-started, ``update(q=, l=, u=)`` per solve.

Both minimize ||w||^2 + du_weight ||u_0 - u_prev||^2 + slack_lin sum(s) + slack_quad ||s||^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .condensed import O_CLIP, Condensed

__all__ = ["PathResult", "QpPath", "SocpPath"]


@dataclass
class PathResult:
    """Raw outcome: status "solved", "infeasible" or "failed" (with the solver's own word)."""

    status: str
    raw_status: str
    w: np.ndarray | None = None
    t: np.ndarray | None = None
    s: np.ndarray | None = None
    iterations: int = 0


class _Base:
    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float) -> None:
        self.cd = cd
        self.K0 = K0
        self.soft = bool(soft) and cd.nrows > 0
        self.ns = cd.nrows if self.soft else 0
        self.du_weight = float(du_weight)
        self.slack_lin = float(slack_lin)
        self.slack_quad = float(slack_quad)
        m = cd.m
        self.T0 = cd.T[:m, :m]
        Pw = 2.0 * np.eye(cd.nv)
        if self.du_weight > 0:
            Pw[:m, :m] += 2.0 * self.du_weight * self.T0.T @ self.T0
        self.Pw = Pw

    def q_w(self, x0: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        q = np.zeros(self.cd.nv)
        if self.du_weight > 0 and u_prev is not None:
            q[: self.cd.m] = -2.0 * self.du_weight * self.T0.T @ (u_prev + self.K0 @ x0)
        return q

    def b_rows(self, x0: np.ndarray, o: np.ndarray) -> np.ndarray:
        cd = self.cd
        b = cd.rs * o[cd.rows_i] - cd.Cx @ x0
        return np.clip(b, -O_CLIP, O_CLIP)


class SocpPath(_Base):
    """Exact path: Clarabel SOCP, set up once, data updated per solve."""

    name = "socp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None) -> None:
        import clarabel

        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad)
        self._clarabel = clarabel
        nv, nt, ns, nr = cd.nv, cd.nt, self.ns, cd.nrows
        q = cd.Yw.shape[1] if nt else 0
        self.nx = nv + nt + ns
        # objective
        blocks = [sp.csc_matrix(self.Pw), sp.csc_matrix((nt, nt))]
        if ns:
            blocks.append(2.0 * self.slack_quad * sp.identity(ns, format="csc"))
        self.P = sp.block_diag(blocks, format="csc")
        # constraints: nonneg rows, slack >= 0, then one SOC per epigraph variable
        A_rows = [sp.hstack([sp.csc_matrix(cd.Cw), sp.csc_matrix(cd.Ct),
                             -sp.identity(ns) if ns else sp.csc_matrix((nr, 0))])]
        if ns:
            A_rows.append(sp.hstack([sp.csc_matrix((ns, nv + nt)), -sp.identity(ns)]))
        cones = []
        nn = nr + ns
        if nn:
            cones.append(clarabel.NonnegativeConeT(nn))
        for a in range(nt):
            top = sp.csc_matrix(([-1.0], ([0], [nv + a])), shape=(1, self.nx))
            body = sp.hstack([sp.csc_matrix(-cd.Yw[a]), sp.csc_matrix((q, nt + ns))])
            A_rows += [top, body]
            cones.append(clarabel.SecondOrderConeT(1 + q))
        self.A = sp.vstack(A_rows, format="csc") if A_rows else sp.csc_matrix((0, self.nx))
        self.A.sort_indices()
        self.cones = cones
        # b = b0 + [rows part] + Bx x0 for the SOC rows
        self.nn = nn
        self.Bx = np.zeros((self.A.shape[0] - nn, cd.n))
        for a in range(nt):
            self.Bx[a * (1 + q) + 1:(a + 1) * (1 + q)] = cd.Yx[a]
        self.q_base = np.zeros(self.nx)
        if ns:
            self.q_base[nv + nt:] = self.slack_lin
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        for key, val in (options or {}).items():
            if not hasattr(st, key):
                raise ValueError(f"unknown Clarabel setting {key!r}")
            setattr(st, key, val)
        self.settings = st
        self.solver = None

    def _vectors(self, x0, o, u_prev):
        q = self.q_base.copy()
        q[: self.cd.nv] += self.q_w(x0, u_prev)
        b = np.zeros(self.A.shape[0])
        b[: self.cd.nrows] = self.b_rows(x0, o)
        b[self.nn:] = self.Bx @ x0
        return q, b

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None) -> PathResult:
        q, b = self._vectors(x0, o, u_prev)
        if self.solver is None:
            self.solver = self._clarabel.DefaultSolver(self.P, q, self.A, b, self.cones,
                                                       self.settings)
        else:
            self.solver.update(q=q, b=b)
        r = self.solver.solve()
        raw = str(r.status)
        cd = self.cd
        x = np.asarray(r.x)
        res = PathResult(status="failed", raw_status=raw, iterations=int(r.iterations))
        if raw in ("Solved", "AlmostSolved"):
            res.status = "solved"
        elif raw in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            res.status = "infeasible"
            return res
        else:
            return res
        res.w = x[: cd.nv].copy()
        res.t = x[cd.nv: cd.nv + cd.nt].copy()
        res.s = x[cd.nv + cd.nt:].copy() if self.ns else None
        return res


class QpPath(_Base):
    """Sound QP path with the 1-norm bound, solved by OSQP (set up once, warm-started).

    ||sy y||_1 <= t is written as sigma' (Yw w + Yx x0) <= t for the 2^q sign vectors sigma
    (no extra variables, no equality rows).
    """

    name = "qp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None) -> None:
        import itertools

        import osqp

        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad)
        nv, nt, ns, nr = cd.nv, cd.nt, self.ns, cd.nrows
        q = cd.Yw.shape[1] if nt else 0
        self.nx = nv + nt + ns
        blocks = [sp.csc_matrix(self.Pw), 1e-8 * sp.identity(nt, format="csc")]
        if ns:
            blocks.append(2.0 * self.slack_quad * sp.identity(ns, format="csc"))
        self.P = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        sig = np.array(list(itertools.product((1.0, -1.0), repeat=q))) if q else np.zeros((0, 0))
        nsg = sig.shape[0] if nt else 0
        rows = [sp.hstack([sp.csc_matrix(cd.Cw), sp.csc_matrix(cd.Ct),
                           -sp.identity(ns) if ns else sp.csc_matrix((nr, 0))])]
        if nt:
            # sigma' Yw_a w - t_a <= -sigma' Yx_a x0
            SW = np.concatenate([sig @ cd.Yw[a] for a in range(nt)])
            ST = sp.kron(sp.identity(nt), -np.ones((nsg, 1)))
            rows.append(sp.hstack([sp.csc_matrix(SW), ST, sp.csc_matrix((nt * nsg, ns))]))
            self.SX = np.concatenate([sig @ cd.Yx[a] for a in range(nt)])
        else:
            self.SX = np.zeros((0, cd.n))
        if ns:
            rows.append(sp.hstack([sp.csc_matrix((ns, nv + nt)), sp.identity(ns)]))
        self.A = sp.vstack(rows, format="csc")
        self.nr, self.nsig = nr, nt * nsg
        self.q_base = np.zeros(self.nx)
        if ns:
            self.q_base[nv + nt:] = self.slack_lin
        mrows = self.A.shape[0]
        self.l_base = np.full(mrows, -np.inf)
        self.l_base[nr + self.nsig:] = 0.0
        self.u_base = np.full(mrows, np.inf)
        settings = dict(verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=True,
                        max_iter=10000, warm_starting=True, scaling=10, adaptive_rho=True)
        settings.update(options or {})
        self.solver = osqp.OSQP()
        self.solver.setup(P=self.P, q=self.q_base.copy(), A=self.A, l=self.l_base.copy(),
                          u=self.u_base.copy(), **settings)

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None) -> PathResult:
        cd = self.cd
        q = self.q_base.copy()
        q[: cd.nv] += self.q_w(x0, u_prev)
        up = self.u_base.copy()
        up[: self.nr] = self.b_rows(x0, o)
        up[self.nr:self.nr + self.nsig] = -self.SX @ x0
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
        x = np.asarray(r.x)
        res.status = "solved"
        res.w = x[: cd.nv].copy()
        res.t = x[cd.nv: cd.nv + cd.nt].copy()
        res.s = np.maximum(x[cd.nv + cd.nt:], 0.0) if self.ns else None
        return res


class DaqpPath(QpPath):
    """The same sound QP as :class:`QpPath`, solved by DAQP (dense dual active set).

    Matrices are dense and built once; each solve passes only the new bounds and linear cost,
    warm-started from the previous active set. A tiny weight (1e-6) on t makes the Hessian
    definite (the constraints are unchanged, so soundness is not affected).
    """

    name = "qp"

    def __init__(self, cd: Condensed, K0: np.ndarray, soft: bool, du_weight: float,
                 slack_lin: float, slack_quad: float, options: dict | None = None) -> None:
        import daqp

        opts = dict(options or {})
        self._daqp_settings = {k: opts.pop(k) for k in list(opts)
                               if k in ("iter_limit", "primal_tol", "dual_tol", "eps_prox",
                                        "cycle_tol", "time_limit")}
        if opts:
            raise ValueError(f"unknown DAQP setting(s) {sorted(opts)}")
        super().__init__(cd, K0, soft, du_weight, slack_lin, slack_quad, options=None)
        self._daqp = daqp
        H = self.P.toarray()
        H = H + np.triu(H, 1).T
        nv, nt = cd.nv, cd.nt
        H[nv:nv + nt, nv:nv + nt] += 2e-6 * np.eye(nt)
        self.H = np.ascontiguousarray(H)
        nb = self.nx  # simple bounds on every variable first
        Afull = self.A.toarray()
        ns = self.ns
        self.Ad = np.ascontiguousarray(Afull[: Afull.shape[0] - ns])  # s >= 0 as a bound
        mr = self.Ad.shape[0]
        self.blo = np.concatenate([np.full(nb, -1e30), np.full(mr, -1e30)])
        self.bup = np.concatenate([np.full(nb, 1e30), np.zeros(mr)])
        if ns:
            self.blo[nv + nt: nb] = 0.0
        self.sense = np.zeros(nb + mr, dtype=np.int32)
        self._nb = nb
        self.model = None

    def solve(self, x0: np.ndarray, o: np.ndarray, u_prev: np.ndarray | None) -> PathResult:
        cd = self.cd
        f = self.q_base.copy()
        f[: cd.nv] += self.q_w(x0, u_prev)
        bup = self.bup.copy()
        nb = self._nb
        bup[nb: nb + self.nr] = self.b_rows(x0, o)
        bup[nb + self.nr: nb + self.nr + self.nsig] = -self.SX @ x0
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
        x = np.asarray(x)
        res.status = "solved"
        res.w = x[: cd.nv].copy()
        res.t = x[cd.nv: cd.nv + cd.nt].copy()
        res.s = np.maximum(x[cd.nv + cd.nt:], 0.0) if self.ns else None
        return res
