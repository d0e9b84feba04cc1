"""Backend "osqp": the sound QP (:mod:`.formulation`, kind "qp") by OSQP (ADMM), warm-started.

The soft envelope rows get explicit slack variables s >= 0 (OSQP has no native soft
constraints). Row order: envelope rows, sign rows, rate rows, slacks >= 0. Set up once; each
solve updates q and the upper bounds in place.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .formulation import Formulation, PathResult

__all__ = ["OsqpBackend"]


class OsqpBackend:
    name = "osqp"

    def __init__(self, form: Formulation, options: dict | None = None,
                 time_limit: float | None = None, iter_limit: int | None = None) -> None:
        self.form = form
        cd = form.cd
        nv, nt, nx, nr = cd.nv, cd.nt, form.nx, form.nrows
        ns = nr if form.soft else 0
        self.ns, self.nxs = ns, nx + ns
        H = form.H.copy()
        H[nv:nv + nt, nv:nv + nt] += 1e-8 * np.eye(nt)
        blocks = [sp.csc_matrix(H)]
        if ns:
            blocks.append(2.0 * form.row_quad * sp.identity(ns, format="csc"))
        self.P = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        self.q = np.concatenate([form.f, np.full(ns, form.row_lin)])
        env_s = -sp.identity(ns, format="csc") if ns else sp.csc_matrix((nr, 0))
        rows = [sp.hstack([sp.csc_matrix(form.A_env), env_s]),
                sp.hstack([sp.csc_matrix(np.vstack([form.A_sig, form.A_du])),
                           sp.csc_matrix((form.nsig + form.ndu, ns))])]
        nsl = ns + form.nsd  # every slack >= 0
        if nsl:
            sel = np.zeros((nsl, self.nxs))
            sel[: form.nsd, nv + nt: nx] = np.eye(form.nsd)
            sel[form.nsd:, nx:] = np.eye(ns)
            rows.append(sp.csc_matrix(sel))
        self.A = sp.vstack(rows, format="csc")
        mrows = self.A.shape[0]
        nlin = form.b.size
        self.l = np.full(mrows, -np.inf)
        self.l[nlin:] = 0.0
        self.u = np.full(mrows, np.inf)
        self._u_lin = self.u[:nlin]
        settings = dict(verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=True,
                        max_iter=10000, warm_starting=True, scaling=10, adaptive_rho=True)
        if time_limit is not None:
            settings["time_limit"] = float(time_limit)
        if iter_limit is not None:
            settings["max_iter"] = int(iter_limit)
        settings.update(options or {})
        self._settings = settings
        self.solver_time = math.nan
        self._setup_solver()

    def _setup_solver(self) -> None:
        """(Re)create the OSQP solver: a fresh one has no warm start and its initial rho."""
        import osqp

        self.solver = osqp.OSQP()
        self.solver.setup(P=self.P, q=self.q.copy(), A=self.A, l=self.l, u=self.u.copy(),
                          **self._settings)

    def reset(self) -> None:
        """Forget the warm start, so that a solve sequence does not depend on earlier ones."""
        self._setup_solver()

    def solve(self) -> PathResult:
        form = self.form
        self.q[: form.nx] = form.f
        self._u_lin[:] = form.b
        self.solver.update(q=self.q, u=self.u)
        try:
            r = self.solver.solve(raise_error=False)
        except TypeError:  # OSQP < 1.0 has no raise_error
            r = self.solver.solve()
        raw = str(r.info.status)
        self.solver_time = float(getattr(r.info, "solve_time", math.nan))
        res = PathResult(status="failed", raw_status=raw, iterations=int(r.info.iter))
        low = raw.lower()
        if "infeasible" in low and "inaccurate" not in low and "dual" not in low:
            res.status = "infeasible"
            return res
        if not low.startswith("solved") or r.x is None or not np.all(np.isfinite(r.x)):
            res.limit = ("iteration limit" if "iteration" in low
                         else "time limit" if "time" in low else "")
            return res
        # a copy: the solver reuses its solution buffer
        return form.solved(np.array(r.x, dtype=float), res, form.nx if self.ns else None)
