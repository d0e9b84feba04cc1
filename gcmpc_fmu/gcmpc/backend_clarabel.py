"""Backend "clarabel": the exact SOCP (:mod:`.formulation`, kind "socp") by Clarabel.

The disturbance bounds ||sy_a y_a|| <= t_a are second-order cones; the soft envelope rows get
explicit slack variables. Set up once per design (at construction); each solve updates q and b
in place (``solver.update(q=, b=)``). The rate rows are always present so the structure never
changes; when they do not bind (no ``u_prev`` or an infinite bound), their coefficients are
switched to zero with b = 1 by a partial update of A, because an interior-point method is slowed
by a row at the "no constraint" clip (its cone slack ~1e9: 17 -> 34 iterations on the vehicle).
The sparsity and the equilibration of the setup, done with the real coefficients, are unchanged.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .formulation import Formulation, PathResult
from .time_limits import cut_limit

__all__ = ["ClarabelBackend"]


class ClarabelBackend:
    name = "clarabel"

    def __init__(self, form: Formulation, options: dict | None = None,
                 time_limit: float | None = None, iter_limit: int | None = None) -> None:
        import clarabel

        self._clarabel, self.form = clarabel, form
        cd = form.cd
        nv, nt, nx, nr, nsd = cd.nv, cd.nt, form.nx, form.nrows, form.nsd
        ns = nr if form.soft else 0
        self.ns, self.nxs = ns, nx + ns
        q_dim = cd.Yw.shape[1] if nt else 0
        blocks = [sp.csc_matrix(form.H)]
        if ns:
            blocks.append(2.0 * form.row_quad * sp.identity(ns, format="csc"))
        self.P = sp.triu(sp.block_diag(blocks, format="csc"), format="csc")
        self.q = np.concatenate([form.f, np.full(ns, form.row_lin)])
        env_s = -sp.identity(ns, format="csc") if ns else sp.csc_matrix((nr, 0))
        A_rows = [sp.hstack([sp.csc_matrix(form.A_env), env_s]),
                  sp.hstack([sp.csc_matrix(form.A_du), sp.csc_matrix((form.ndu, ns))])]
        nsl = ns + nsd
        if nsl:
            sel = np.zeros((nsl, self.nxs))
            sel[:nsd, nv + nt: nx] = -np.eye(nsd)
            sel[nsd:, nx:] = -np.eye(ns)
            A_rows.append(sp.csc_matrix(sel))
        nn = nr + form.ndu + nsl
        cones = [clarabel.NonnegativeConeT(nn)]
        for a in range(nt):
            top = sp.csc_matrix(([-1.0], ([0], [nv + a])), shape=(1, self.nxs))
            body = sp.hstack([sp.csc_matrix(-cd.Yw[a]), sp.csc_matrix((q_dim, self.nxs - nv))])
            A_rows += [top, body]
            cones.append(clarabel.SecondOrderConeT(1 + q_dim))
        self.A = sp.vstack(A_rows, format="csc")
        self.A.sort_indices()
        self.cones, self.nn = cones, nn
        self.b = np.zeros(self.A.shape[0])
        self.Bx = np.zeros((self.A.shape[0] - nn, cd.n))  # SOC rows: b = Bx x0
        for a in range(nt):
            self.Bx[a * (1 + q_dim) + 1:(a + 1) * (1 + q_dim)] = cd.Yx[a]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        if time_limit is not None:
            st.time_limit = float(time_limit)
        if iter_limit is not None:
            st.max_iter = int(iter_limit)
        if form.soft:
            # a soft problem is feasible by construction; with large forced slacks (a state far
            # outside its rows) the default infeasibility tolerances (1e-8) let Clarabel stop
            # after 2 iterations with a false "PrimalInfeasible"
            st.tol_infeas_abs = st.tol_infeas_rel = 1e-12
        for key, val in (options or {}).items():
            if not hasattr(st, key):
                raise ValueError(f"unknown Clarabel setting {key!r}")
            setattr(st, key, val)
        st.input_sparse_dropzeros = False
        self.settings = st
        self._time_limit = float(st.time_limit)  # the configured one (inf: none)
        # entries of A.data holding the rate rows' w coefficients (switched to 0 when off)
        rows_of = self.A.indices
        cols_of = np.repeat(np.arange(self.nxs), np.diff(self.A.indptr))
        self._du_idx = np.flatnonzero((rows_of >= nr) & (rows_of < nr + form.ndu)
                                      & (cols_of < nv)).astype(np.int64)
        self._du_val = self.A.data[self._du_idx].copy()
        self._du_zero = np.zeros_like(self._du_val)
        self._du_on = True  # the state of the rows in the solver
        self.solver_time = math.nan
        # set up now (the KKT structure and its symbolic factorization: ~10 ms), not on the
        # first solve, which may be a backup solve inside a deadline
        self.solver = clarabel.DefaultSolver(self.P, self.q, self.A, self.b, self.cones,
                                             self.settings)

    def cut_time_limit(self, seconds: float | None) -> None:
        """The next solves' time limit [s]: the configured one cut to ``seconds`` (> 0), or
        the configured one again (None). For a solve that must end before a step's deadline
        (``GCMPC.solve``'s ``solvers_end``); Clarabel reads its clock once per iteration,
        after its set-up of the solve (the KKT factorization, the initial point)."""
        lim = cut_limit(self._time_limit, seconds)
        if lim != self.settings.time_limit:
            self.settings.time_limit = lim
            self.solver.update(settings=self.settings)

    def reset(self) -> None:
        """Clarabel keeps no warm start between solves."""

    def solve(self) -> PathResult:
        form = self.form
        nr, ndu = form.nrows, form.ndu
        self.q[: form.nx] = form.f
        b = self.b
        b[:nr] = form.b_env
        on = form.du_on
        b[nr: nr + ndu] = form.b_du if on else 1.0
        if self.nn < b.size:
            np.dot(self.Bx, form.x0, out=b[self.nn:])
        if on != self._du_on:
            self.solver.update(A=(self._du_idx, self._du_val if on else self._du_zero),
                               q=self.q, b=b)
            self._du_on = on
        else:
            self.solver.update(q=self.q, b=b)
        r = self.solver.solve()
        raw = str(r.status)
        self.solver_time = float(getattr(r, "solve_time", math.nan))
        res = PathResult(status="failed", raw_status=raw, iterations=int(r.iterations))
        if raw in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            # never for a soft problem (feasible by construction): a numerical failure then
            res.status = "failed" if form.soft else "infeasible"
            return res
        if raw not in ("Solved", "AlmostSolved"):
            res.limit = ("iteration limit" if raw == "MaxIterations"
                         else "time limit" if raw == "MaxTime" else "")
            return res
        # a copy: the solver reuses its solution buffer
        return form.solved(np.array(r.x, dtype=float), res, form.nx if self.ns else None)
