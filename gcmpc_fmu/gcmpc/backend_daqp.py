"""Backend "daqp": the sound QP (:mod:`.formulation`, kind "qp") by DAQP (dense dual active set).

Set up once per design (dense H and A, contiguous); each solve passes only the new linear cost
and upper bounds (``Model.update``), warm-started from the previous active set. The soft envelope
rows are DAQP's native soft constraints (sense 8) with per-row weights: DAQP adds a slack
s_r >= 0 to row r and the cost w_r s_r + s_r^2 / (2 rho_r), so w_r = slack_lin and
rho_r = 1 / (2 slack_quad) give exactly the problem with explicit slacks (same optimum, same
bound) without nrows extra variables. The rate slacks stay variables (one shared per group of
rows, a different penalty than per-row slacks). A tiny weight (~1e-6) on t makes the Hessian
definite (the constraints are unchanged, so soundness is not affected).
"""

from __future__ import annotations

import math

import numpy as np

from .formulation import Formulation, PathResult

__all__ = ["DaqpBackend"]

_INF = 1e30
_SOFT = 8  # DAQP sense flag of a soft constraint
_SETTINGS = ("iter_limit", "primal_tol", "dual_tol", "eps_prox", "cycle_tol", "time_limit",
             "zero_tol", "pivot_tol", "progress_tol", "refactor_tol")
# DAQP exit flags that are not "optimal" (1) / "soft optimal" (2)
_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
          -5: "nonconvex", -6: "overdetermined initial active set", -7: "time limit"}


class DaqpBackend:
    name = "daqp"

    def __init__(self, form: Formulation, options: dict | None = None,
                 time_limit: float | None = None, iter_limit: int | None = None) -> None:
        import daqp

        opts = dict(options or {})
        bad = sorted(set(opts) - set(_SETTINGS))
        if bad:
            raise ValueError(f"unknown DAQP setting(s) {bad}")
        if time_limit is not None:
            opts.setdefault("time_limit", float(time_limit))
        if iter_limit is not None:
            opts.setdefault("iter_limit", int(iter_limit))
        self._daqp, self._opts, self.form = daqp, opts, form
        cd = form.cd
        nv, nt, nx = cd.nv, cd.nt, form.nx
        H = form.H.copy()
        H[nv:nv + nt, nv:nv + nt] += 2.01e-6 * np.eye(nt)
        self.H = np.ascontiguousarray(H)
        self.A = np.ascontiguousarray(form.A_qp)
        mr = self.A.shape[0]
        self.bup = np.concatenate([np.full(nx, _INF), np.zeros(mr)])
        self.blo = np.concatenate([np.full(nx, -_INF), np.full(mr, -_INF)])
        self.blo[nv + nt: nx] = 0.0  # rate slacks >= 0 (simple bounds)
        self.sense = np.zeros(nx + mr, dtype=np.int32)
        self._soft = form.soft
        if self._soft:
            env = slice(nx, nx + form.nrows)
            self.sense[env] = _SOFT
            self._rho = np.full(nx + mr, 1e-6)  # DAQP's default rho_soft (rows not soft)
            self._w = np.zeros(nx + mr)
            q = form.row_quad
            self._rho[env] = 1.0 / (2.0 * q) if q > 0 else 1e12
            self._w[env] = form.row_lin
        self._b_rows = self.bup[nx:]
        self.model = None
        self.solver_time = math.nan

    def reset(self) -> None:
        """Forget the warm active set (the model is set up again on the next solve)."""
        self.model = None

    def _setup(self) -> None:
        m = self._daqp.Model()
        m.setup(self.H, self.form.f, self.A, self.bup, self.blo, self.sense)
        if self._soft:
            m.soft_weights(rho_u=self._rho, w_u=self._w)
        if self._opts:
            st = m.settings
            st.update(self._opts)
            m.settings = st
        self.model = m

    def solve(self) -> PathResult:
        form = self.form
        self._b_rows[:] = form.b
        if self.model is None:
            self._setup()
        else:
            self.model.update(f=form.f, bupper=self.bup)
        x, _fval, flag, info = self.model.solve()
        self.solver_time = float(info.get("solve_time", math.nan))
        it = int(info.get("iterations", 0))
        if flag not in (1, 2) or x is None or not np.all(np.isfinite(x)):
            word = _FLAGS.get(int(flag), "failed")
            res = PathResult(status="infeasible" if flag == -1 else "failed",
                             raw_status=f"daqp exitflag {flag} ({word})", iterations=it)
            res.limit = word if flag in (-4, -7) else ""
            return res
        cd = form.cd
        nv, nt = cd.nv, cd.nt
        res = PathResult(status="solved", raw_status=f"daqp exitflag {flag}", iterations=it,
                         w=x[:nv], t=x[nv:nv + nt])
        if form.soft:  # the native slacks: the rows' excess at the solution
            s = form.A_env @ x
            s -= form.b_env
            np.maximum(s, 0.0, out=s)
            res.s = s
        if form.nsd:
            res.sd = max(float(x[nv + nt]), 0.0)
            if form.nsd == 2:
                res.sd_plan = max(float(x[nv + nt + 1]), 0.0)
        return res
