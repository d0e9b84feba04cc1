"""The guaranteed-cost robust MPC: design once, solve every step.

Receding-horizon law: u = -K_0 x0 + v_0 with the offsets v from the online problem

    min_v  sum_k v_k' Rbar_k v_k  [+ du_weight ||u_0 - u_prev||^2 + slack penalty]
    s.t.   z_{k+1} = (F - G K_k) z_k + G v_k,  z_0 = x0
           (Mx_i - Mu_i K_k) z_k + Mu_i v_k + sum_j coef[k, i, j] phi_j <= o_i   (kept rows)
           phi_j >= ||(Ex - Eu K_j) z_j + Eu v_j||
           |u_0 - u_prev| <= du_max   (componentwise, per solve; u_0 = -K_0 x0 + v_0)

The first input is deterministic (no error feedback acts at k = 0), so the rate rows need no
margin: the applied input satisfies them exactly.

Guarantee (hard constraints, status "optimal"): with the horizon policy
u_k = -K_k z_k + v_k - Kt_k (x_k - z_k) on the true system, every constraint row holds at every
step k = 0..N-1 for every admissible D sequence, and the realized cost
sum_{k<N} (x_k'Q x_k + u_k'R u_k) + x_N'S x_N [+ du_weight ||u_0 - u_prev||^2] <= sol.cost_bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .condensed import Condensed, condense
from .design import Design, make_design
from .paths import DaqpPath, PathResult, QpPath, SocpPath
from .system import GCMPCError, UncertainSystem

__all__ = ["GCMPC", "Solution"]


@dataclass
class Solution:
    """One solve. ``u`` first input (m,); ``status`` one of "optimal", "soft", "infeasible",
    "fallback"; ``cost_bound`` guaranteed upper bound on the worst-case (augmented) cost of the
    horizon policy; ``slack`` the largest slack (normalized row units, 0 for hard problems).

    ``v`` (N, m) offsets, ``x_pred`` (N+1, n) / ``u_pred`` (N, m) nominal predictions,
    ``margins`` (N, nr) tightening of row i at step k used by the solver (user units, NaN for
    the dropped state rows at k = 0), ``phi`` (N,) disturbance bounds at the solution,
    ``slacks`` (N, nr) slack per row in user units, ``solve_time`` [s], ``iterations``.
    ``du_slack`` the largest excess of |u_0 - u_prev| over ``du_max`` (user input units, 0 when
    the rate bound holds or was not given). ``extra["plan_slack"]``: the slack of the planning
    rate rows (``du_horizon``, soft; normalized; it does not make the status "soft": those rows
    are no constraint of the guarantee).
    """

    u: np.ndarray
    status: str
    cost_bound: float
    slack: float
    v: np.ndarray
    x_pred: np.ndarray
    u_pred: np.ndarray
    margins: np.ndarray
    phi: np.ndarray
    slacks: np.ndarray
    solve_time: float = 0.0
    iterations: int = 0
    path: str = ""
    info: str = ""
    extra: dict = field(default_factory=dict)
    du_slack: float = 0.0


class GCMPC:
    """Guaranteed-cost robust MPC for an :class:`UncertainSystem`.

    Parameters beyond the required API (keyword only): ``path`` "socp" (Clarabel, exact) or
    "qp" (OSQP, 1-norm bound); ``error_gain`` "auto" or theta in [0, 1]; ``eps`` to force the
    S-procedure multiplier; ``du_weight`` weight of ||u_0 - u_prev||^2 (added to the cost and to
    the cost bound); ``slack_weights`` (linear, quadratic) penalty in normalized row units;
    ``solver_options`` dict per path name, e.g. {"socp": {"max_iter": 50, "time_limit": 0.01},
    "qp": {"iter_limit": 1000}} (OSQP: {"max_iter": .., "time_limit": ..}); ``feas_tol``
    normalized tolerance of the a-posteriori feasibility check; ``qp_solver`` "daqp" (default
    when installed), "osqp" or "auto"; ``du_slack_weights`` (linear, quadratic) penalty of the
    single slack of the first-input rate rows (``solve(..., du_max=)``) when ``soft``, in the
    same normalized units (default: ``slack_weights``); ``du_horizon`` (True: N - 1, or a number
    of steps h) also bounds the nominal input changes u_k - u_{k-1}, k = 1..h, of the plan by
    the same ``du_max`` (planning rows, no margins: the true future inputs are not bounded by
    them; see :mod:`.paths`).
    """

    def __init__(
        self, system: UncertainSystem, Q: object, R: object, horizon: int = 10,
        Mx: object | None = None, Mu: object | None = None, o: object | None = None,
        soft: bool = False, S: object | None = None, design: str = "riccati", *,
        path: str = "socp", error_gain: str | float = "auto", eps: float | None = None,
        du_weight: float = 0.0, slack_weights: tuple[float, float] = (1e5, 1e3),
        solver_options: dict | None = None, feas_tol: float = 1e-6, qp_solver: str = "auto",
        du_slack_weights: tuple[float, float] | None = None, du_horizon: bool | int = False,
        backup_path: str | None = None,
    ) -> None:
        if not isinstance(system, UncertainSystem):
            raise GCMPCError("system must be an UncertainSystem")
        if Mx is None and Mu is None:
            Mx, Mu, o = np.zeros((0, system.n)), np.zeros((0, system.m)), np.zeros(0)
        elif Mx is None or Mu is None or o is None:
            raise GCMPCError("give Mx, Mu and o together (or none of them)")
        d = make_design(system, Q, R, horizon, Mx, Mu, o, S=S, design=design,
                        error_gain=error_gain, eps=eps)
        self._init_online(d, soft=soft, path=path, du_weight=du_weight,
                          slack_weights=slack_weights, solver_options=solver_options,
                          feas_tol=feas_tol, qp_solver=qp_solver,
                          du_slack_weights=du_slack_weights, du_horizon=du_horizon,
                          backup_path=backup_path)

    @classmethod
    def from_design(cls, design: Design, soft: bool = False, *, path: str = "socp",
                    du_weight: float = 0.0, slack_weights: tuple[float, float] = (1e5, 1e3),
                    solver_options: dict | None = None, feas_tol: float = 1e-6,
                    qp_solver: str = "auto",
                    du_slack_weights: tuple[float, float] | None = None,
                    du_horizon: bool | int = False, backup_path: str | None = None) -> GCMPC:
        """Rebuild the online problem from a stored (e.g. unpickled) design, without redesign."""
        if not isinstance(design, Design):
            raise GCMPCError("from_design needs a gcmpc Design")
        self = cls.__new__(cls)
        self._init_online(design, soft=soft, path=path, du_weight=du_weight,
                          slack_weights=slack_weights, solver_options=solver_options,
                          feas_tol=feas_tol, qp_solver=qp_solver,
                          du_slack_weights=du_slack_weights, du_horizon=du_horizon,
                          backup_path=backup_path)
        return self

    def _init_online(self, d: Design, soft: bool, path: str, du_weight: float,
                     slack_weights: tuple[float, float], solver_options: dict | None,
                     feas_tol: float, qp_solver: str = "auto",
                     du_slack_weights: tuple[float, float] | None = None,
                     du_horizon: bool | int = False, backup_path: str | None = None) -> None:
        if qp_solver == "auto":
            try:
                import daqp  # noqa: F401

                qp_solver = "daqp"
            except ImportError:
                qp_solver = "osqp"
        if qp_solver not in ("daqp", "osqp"):
            raise GCMPCError(f"qp_solver must be 'daqp', 'osqp' or 'auto', got {qp_solver!r}")
        self.qp_solver = qp_solver
        if path not in ("socp", "qp"):
            raise GCMPCError(f"path must be 'socp' or 'qp', got {path!r}")
        if backup_path not in (None, "socp", "qp"):
            raise GCMPCError(f"backup_path must be None, 'socp' or 'qp', got {backup_path!r}")
        # the path re-solving a step whose first solve failed (e.g. a QP solver that cycles),
        # before the saturated feedback is used
        self.backup_path = backup_path if backup_path != path else None
        if du_weight < 0 or not np.isfinite(du_weight):
            raise GCMPCError(f"du_weight must be a finite nonnegative number, got {du_weight}")
        self.design: Design = d
        self.soft = bool(soft)
        self.path = path
        self.du_weight = float(du_weight)
        self.slack_weights = (float(slack_weights[0]), float(slack_weights[1]))
        nh = d.N - 1 if du_horizon is True else int(du_horizon)
        if nh < 0:
            raise GCMPCError(f"du_horizon must be a bool or a number of steps >= 0, got "
                             f"{du_horizon!r}")
        self.du_horizon = min(nh, d.N - 1)  # planned steps k = 1..du_horizon
        dsw = self.slack_weights if du_slack_weights is None else du_slack_weights
        self.du_slack_weights = (float(dsw[0]), float(dsw[1]))
        if not all(np.isfinite(self.du_slack_weights)) or min(self.du_slack_weights) < 0:
            raise GCMPCError(f"du_slack_weights must be finite and >= 0, got {dsw}")
        self.solver_options = dict(solver_options or {})
        self.feas_tol = float(feas_tol)
        self.cd: Condensed = condense(d)
        self._paths: dict[str, SocpPath | QpPath] = {}
        self._input_rows = np.flatnonzero(~np.any(d.Mx != 0, axis=1) & np.any(d.Mu != 0, axis=1))
        self._get_path(path)  # the backup path is set up on its first use (rare, ~10 ms)

    def __getstate__(self) -> dict:
        st = self.__dict__.copy()
        st["_paths"] = {}
        return st

    @property
    def o(self) -> np.ndarray:
        """The default right-hand side of the constraints."""
        return self.design.o

    def _get_path(self, name: str) -> SocpPath | QpPath:
        if name not in self._paths:
            qp_cls = DaqpPath if self.qp_solver == "daqp" else QpPath
            cls = {"socp": SocpPath, "qp": qp_cls}.get(name)
            if cls is None:
                raise GCMPCError(f"path must be 'socp' or 'qp', got {name!r}")
            self._paths[name] = cls(self.cd, self.design.K[0], self.soft, self.du_weight,
                                    *self.slack_weights, options=self.solver_options.get(name),
                                    du_slack=self.du_slack_weights,
                                    K=(self.design.K[: self.du_horizon + 1]
                                       if self.du_horizon else None))
        return self._paths[name]

    # ------------------------------------------------------------------ helpers
    def _check_x0(self, x0: object) -> np.ndarray:
        x = np.asarray(x0, dtype=float).reshape(-1)
        if x.shape != (self.design.system.n,):
            raise GCMPCError(f"x0 has {x.size} entries, expected {self.design.system.n}")
        if not np.all(np.isfinite(x)):
            raise GCMPCError("x0 contains NaN or Inf")
        return x

    def _check_o(self, o: object | None) -> np.ndarray:
        if o is None:
            return self.design.o
        om = np.asarray(o, dtype=float).reshape(-1)
        if om.shape != self.design.o.shape:
            raise GCMPCError(f"o has {om.size} entries, expected {self.design.o.size}")
        if np.any(np.isnan(om)):
            raise GCMPCError("o contains NaN")
        return om

    def saturate(self, u: np.ndarray, o: np.ndarray,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Project u onto the input rows Mu_i u <= o_i (rows with a zero Mx part), and, with
        ``box = (lo, hi)`` (the rate interval u_prev -+ du_max), onto their intersection with
        the box where it is not empty; otherwise onto the input rows from the point of the box
        nearest to u (the input rows win: the box is the actuator's, the rows the model's)."""
        rows = self._input_rows
        A, b = self.design.Mu[rows], o[rows]
        if box is not None:
            lo_b, hi_b = box
            u = np.clip(u, lo_b, hi_b)
        if rows.size == 0:
            return u
        if u.size == 1:
            a = A[:, 0]
            hi = np.min(b[a > 0] / a[a > 0]) if np.any(a > 0) else np.inf
            lo = np.max(b[a < 0] / a[a < 0]) if np.any(a < 0) else -np.inf
            if lo > hi:
                return np.array([0.5 * (lo + hi)])
            # u already in the box: clipping to [lo, hi] = projection onto the intersection
            return np.clip(u, lo, hi)
        x = self._project(u, A, b)
        if box is not None and not (np.all(x >= lo_b - 1e-12) and np.all(x <= hi_b + 1e-12)):
            m = u.size
            Ab = np.vstack([A, np.eye(m), -np.eye(m)])
            bb = np.concatenate([b, hi_b, -lo_b])
            fin = np.isfinite(bb)
            y = self._project(u, Ab[fin], bb[fin])
            if np.all(Ab[fin] @ y - bb[fin] <= 1e-9 * (1 + np.abs(bb[fin]))):
                x = y
        return x

    @staticmethod
    def _project(u: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Alternating projections of u onto the half-spaces A x <= b (200 sweeps at most)."""
        x = u.copy()
        nrm = np.linalg.norm(A, axis=1)
        for _ in range(200):
            viol = A @ x - b
            if np.all(viol <= 1e-12 * (1 + np.abs(b))):
                break
            i = int(np.argmax(viol / nrm))
            x = x - viol[i] / (A[i] @ A[i]) * A[i]
        return x

    def _predict(self, x0: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, cd = self.design, self.cd
        z = np.einsum("kij,j->ki", cd.Zx, x0) + np.einsum("kij,j->ki", cd.Zv, v.reshape(-1))
        u = np.stack([-d.K[k] @ z[k] + v[k] for k in range(d.N)])
        return z, u

    def _phi(self, x0: np.ndarray, v: np.ndarray) -> np.ndarray:
        cd = self.cd
        if cd.Yx_raw.shape[1] == 0:
            return np.zeros(cd.N)
        y = np.einsum("kij,j->ki", cd.Yx_raw, x0) + np.einsum("kij,j->ki", cd.Yv_raw, v.reshape(-1))
        return np.linalg.norm(y, axis=1)

    def cost_bound_of(self, x0: np.ndarray, v: np.ndarray, u_prev: np.ndarray | None) -> float:
        """x0'P0x0 + sum_k (||Lbar_k' v_k|| + cost_coef[k] @ phi)^2 [+ du_weight ||du_0||^2]."""
        d = self.design
        phi = self._phi(x0, v)
        wn = np.array([np.linalg.norm(d.Lbar[k].T @ v[k]) for k in range(d.N)])
        extra = d.margins.cost_coef @ phi
        J = float(x0 @ d.P[0] @ x0 + np.sum((wn + extra) ** 2))
        if self.du_weight > 0 and u_prev is not None:
            du = -d.K[0] @ x0 + v[0] - u_prev
            J += self.du_weight * float(du @ du)
        return J

    def _fallback(self, x0, o, u_prev, status: str, info: str, t0: float, it: int,
                  pname: str, du_max: np.ndarray | None = None) -> Solution:
        d = self.design
        N, m, nr = d.N, d.system.m, d.Mx.shape[0]
        box = None
        if du_max is not None and u_prev is not None:
            box = (u_prev - du_max, u_prev + du_max)
        u = self.saturate(-d.K[0] @ x0, o, box)
        if not np.all(np.isfinite(u)):
            u = np.zeros(m) if u_prev is None else u_prev.copy()
        v = np.zeros((N, m))
        v[0] = u + d.K[0] @ x0
        z, up = self._predict(x0, v)
        return Solution(u=u, status=status, cost_bound=self.cost_bound_of(x0, v, u_prev),
                        slack=0.0, v=v, x_pred=z, u_pred=up, margins=np.full((N, nr), np.nan),
                        phi=self._phi(x0, v), slacks=np.zeros((N, nr)),
                        solve_time=time.perf_counter() - t0, iterations=it, path=pname,
                        info=info, du_slack=self._du_excess(u, u_prev, du_max))

    @staticmethod
    def _du_excess(u: np.ndarray, u_prev: np.ndarray | None,
                   du_max: np.ndarray | None) -> float:
        if u_prev is None or du_max is None:
            return 0.0
        with np.errstate(invalid="ignore"):
            ex = np.abs(u - u_prev) - du_max
        ex = ex[np.isfinite(ex)]
        return float(max(np.max(ex), 0.0)) if ex.size else 0.0

    def _check_du_max(self, du_max: object | None, up: np.ndarray | None) -> np.ndarray | None:
        if du_max is None:
            return None
        m = self.design.system.m
        dm = np.asarray(du_max, dtype=float).reshape(-1)
        if dm.size == 1:
            dm = np.full(m, dm[0])
        if dm.shape != (m,):
            raise GCMPCError(f"du_max has {dm.size} entries, expected 1 or {m}")
        if np.any(np.isnan(dm)) or np.any(dm < 0):
            raise GCMPCError(f"du_max must be >= 0 (inf: no bound), got {dm}")
        if np.all(np.isinf(dm)):
            return None
        if up is None:
            raise GCMPCError("du_max needs u_prev (the bound is on |u_0 - u_prev|)")
        return dm

    def reset(self) -> None:
        """Forget the solvers' warm starts: the next solves do not depend on earlier ones (a
        controller reused across runs stays reproducible run by run)."""
        for p in self._paths.values():
            p.reset()

    # ------------------------------------------------------------------ solve
    def solve(self, x0: object, o: object | None = None, u_prev: object | None = None,
              path: str | None = None, du_max: object | None = None) -> Solution:
        """Solve on ``path`` (default: the object's); if that ends in "fallback" (solver error,
        cycling, limit, failed check) and a ``backup_path`` is set, solve the same problem on it
        before settling for the saturated feedback. The returned ``solve_time`` covers both and
        ``info`` says that the backup answered."""
        sol = self._solve_on(x0, o, u_prev, path, du_max)
        backup = getattr(self, "backup_path", None)  # designs pickled before the option
        if sol.status != "fallback" or backup is None or backup == sol.path:
            return sol
        second = self._solve_on(x0, o, u_prev, backup, du_max)
        second.solve_time += sol.solve_time
        second.info = f"{sol.path} failed ({sol.info}); {backup}: {second.info}".rstrip(": ")
        return second

    def _solve_on(self, x0: object, o: object | None = None, u_prev: object | None = None,
                  path: str | None = None, du_max: object | None = None) -> Solution:
        """Solve from the measured state ``x0``; ``o`` overrides the constraint bounds for this
        solve, ``u_prev`` is the previously applied input (for ``du_weight`` and ``du_max``),
        ``path`` overrides the default path, ``du_max`` (scalar or (m,), >= 0, inf = none)
        bounds the first input's change: |u_0 - u_prev| <= du_max componentwise (hard, or with
        one slack when ``soft``; the fallback is saturated to the rate interval too where that
        is compatible with the input rows). Numerical trouble never raises: it yields status
        "fallback"."""
        t0 = time.perf_counter()
        x = self._check_x0(x0)
        om = self._check_o(o)
        up = None
        if u_prev is not None:
            up = np.asarray(u_prev, dtype=float).reshape(-1)
            if up.shape != (self.design.system.m,) or not np.all(np.isfinite(up)):
                raise GCMPCError(f"u_prev must be {self.design.system.m} finite numbers")
        dm = self._check_du_max(du_max, up)
        pname = path or self.path
        p = self._get_path(pname)
        try:
            res: PathResult = p.solve(x, om, up, dm) if dm is not None else p.solve(x, om, up)
        except Exception as exc:  # solver crash: never propagate numerical trouble
            return self._fallback(x, om, up, "fallback", f"solver error: {exc!r}", t0, 0, pname,
                                  dm)
        if res.status == "infeasible":
            return self._fallback(x, om, up, "infeasible", res.raw_status, t0, res.iterations,
                                  pname, dm)
        if res.status != "solved" or res.w is None or not np.all(np.isfinite(res.w)):
            return self._fallback(x, om, up, "fallback", f"solver: {res.raw_status}", t0,
                                  res.iterations, pname, dm)
        return self._finish(x, om, up, res, t0, pname, dm)

    def _finish(self, x, om, up, res: PathResult, t0: float, pname: str,
                dm: np.ndarray | None = None) -> Solution:
        d, cd = self.design, self.cd
        N, m, nr = d.N, d.system.m, d.Mx.shape[0]
        v = (cd.T @ res.w).reshape(N, m)
        z, upred = self._predict(x, v)
        phi = self._phi(x, v)
        t_used = np.zeros(N)
        if cd.nt:
            t_used[cd.t_steps] = np.maximum(res.t, 0.0) / cd.sy
        s = np.zeros(cd.nrows) if res.s is None else np.maximum(res.s, 0.0)
        # a-posteriori check with the TRUE phi (sound whatever bound the path used)
        nominal = cd.nom_x @ x + cd.nom_v @ v.reshape(-1)
        coef = d.margins.coef[cd.rows_k, cd.rows_i]  # (nrows, N)
        lhs = nominal + coef @ phi
        rhs = np.minimum(om[cd.rows_i], 1e300) + s / cd.rs
        viol = cd.rs * (lhs - rhs)
        if cd.nrows and np.max(viol) > self.feas_tol:
            return self._fallback(x, om, up, "fallback",
                                  f"solution fails the feasibility check by {np.max(viol):.3g}",
                                  t0, res.iterations, pname, dm)
        u = -d.K[0] @ x + v[0]
        sd = float(res.sd) if (res.sd is not None and dm is not None) else 0.0
        du_ex = self._du_excess(u, up, dm)
        if dm is not None:  # the rate rows, normalized as in the paths
            tn = self._paths[pname].tn[: d.system.m]  # the k = 0 rows (+ side)
            ex = np.abs(u - up) - dm
            fin = np.isfinite(ex)
            nviol = float(np.max(ex[fin] / tn[fin])) - sd if np.any(fin) else 0.0
            if nviol > self.feas_tol:
                return self._fallback(x, om, up, "fallback",
                                      f"solution fails the rate bound by {du_ex:.3g}", t0,
                                      res.iterations, pname, dm)
        margins = np.full((N, nr), np.nan)
        margins[cd.rows_k, cd.rows_i] = d.margins.coef[cd.rows_k, cd.rows_i] @ t_used
        slacks = np.zeros((N, nr))
        slacks[cd.rows_k, cd.rows_i] = s / cd.rs
        smax = float(np.max(s)) if s.size else 0.0
        smax = max(smax, sd)
        status = "soft" if smax > self.feas_tol else "optimal"
        return Solution(u=u, status=status, cost_bound=self.cost_bound_of(x, v, up), slack=smax,
                        v=v, x_pred=z, u_pred=upred, margins=margins, phi=phi, slacks=slacks,
                        solve_time=time.perf_counter() - t0, iterations=res.iterations,
                        path=pname, info=res.raw_status, du_slack=du_ex,
                        extra={} if res.sd_plan is None else {"plan_slack": res.sd_plan})
