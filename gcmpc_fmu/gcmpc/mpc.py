"""The guaranteed-cost robust MPC: design once, set the online problem up once, solve every step.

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
The same holds for the saturated fallback's input (status "fallback"), whose cost bound is
computed for it, but not its constraint rows beyond the input rows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .backend_daqp import QK_CHECK_RATE, QK_CHECK_ROWS, QK_FAILED, QK_NOT_FINITE, QK_OK, QK_SCREENED
from .backends import backend_kind, load_backend
from .condensed import O_CLIP, Condensed, ExtraRows, condense
from .design import Design, make_design
from .formulation import Formulation, PathResult, all_finite
from .settings import GCMPCSettings
from .system import GCMPCError, UncertainSystem
from .terminal import TerminalSet, design_terminal_set, terminal_extra_rows

__all__ = ["GCMPC", "REASONS", "Solution"]

# why a solve did not give an in-time solver solution (Solution.reason; "" when it did)
REASONS = ("infeasible", "iteration-limit", "time-limit", "solver-failed", "check-failed")
_LIMIT_REASON = {"iteration limit": "iteration-limit", "time limit": "time-limit"}
_PYTHON_PATH = object()  # _solve_kernel: the solve takes the Python path
_DAQP_INFO = {1: "daqp exitflag 1", 2: "daqp exitflag 2"}  # (the kernel's Solution.info)
_F64 = np.dtype(np.float64)
_ND, _INF = np.ndarray, math.inf


class Solution:
    """One solve. ``u`` first input (m,); ``status`` one of "optimal", "soft", "infeasible",
    "fallback"; ``cost_bound`` guaranteed upper bound on the worst-case (augmented) cost of the
    horizon policy; ``slack`` the largest slack as a fraction of the bound it loosens (row
    slack / |o_i|, rate excess / du_max; 0 unless "soft").

    ``v`` (N, m) offsets, ``phi`` (N,) disturbance bounds at the solution; computed on first
    access: ``x_pred`` (N+1, n) / ``u_pred`` (N, m) nominal predictions, ``margins`` (N, nr)
    tightening coef @ phi of row i at step k (user units, NaN for the dropped state rows at
    k = 0 and for row i at k >= ``design.row_steps[i]``, where it is not constrained;
    ``solver_margins`` those of the solver's epigraph variables), ``slacks`` (N, nr)
    slack per row in user units. ``solve_time`` [s] the
    library's whole solve, ``solver_time`` [s] the backend solver's own reported time (NaN if
    it reports none), ``iterations``, ``path`` the backend that answered, ``info`` its words,
    ``reason`` why the answer is not an in-time solver solution ("" when it is; one of
    :data:`REASONS`). ``du_slack`` the largest excess of |u_0 - u_prev| over ``du_max`` (user
    input units, 0 when the rate bound holds or was not given). ``extra["plan_slack"]``: the
    slack of the planning rate rows (``du_horizon``, soft; normalized; it does not make the
    status "soft": those rows are no constraint of the guarantee).
    """

    def __init__(self, mpc: GCMPC, x0: np.ndarray, u: np.ndarray, status: str,
                 cost_bound: float, slack: float, v: np.ndarray, phi: np.ndarray,
                 s: np.ndarray | None, t: np.ndarray | None, *, solve_time: float,
                 iterations: int, path: str, info: str, du_slack: float, reason: str = "",
                 solver_time: float = np.nan, extra: dict | None = None,
                 w: np.ndarray | None = None) -> None:
        self.u, self.status, self.cost_bound, self.slack = u, status, cost_bound, slack
        # v: given, or T w computed on first access from the scaled offsets ``w`` (the
        # solver's variables; read by no step of the controller)
        self._v, self._w, self.phi = v, w, phi
        self.solve_time, self.solver_time, self.iterations = solve_time, solver_time, iterations
        self.path, self.info, self.reason, self.du_slack = path, info, reason, du_slack
        self.extra = {} if extra is None else extra
        self._mpc, self._x0, self._s, self._t = mpc, x0, s, t  # t: the scaled epigraphs
        self._pred: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def v(self) -> np.ndarray:
        """(N, m) offsets: T w (the same product as before it was deferred)."""
        if self._v is None:
            cd = self._mpc.cd
            self._v = np.dot(cd.T, self._w).reshape(cd.N, cd.m)
        return self._v

    @v.setter
    def v(self, value: np.ndarray) -> None:
        self._v = value

    def _predictions(self) -> tuple[np.ndarray, np.ndarray]:
        if self._pred is None:
            self._pred = self._mpc._predict(self._x0, self.v)
        return self._pred

    @property
    def x_pred(self) -> np.ndarray:
        return self._predictions()[0]

    @property
    def u_pred(self) -> np.ndarray:
        return self._predictions()[1]

    def _per_row(self, vals: np.ndarray | None, fill: float) -> np.ndarray:
        d, cd = self._mpc.design, self._mpc.cd
        out = np.full((d.N, d.Mx.shape[0]), fill)
        nd = cd.n_design_rows
        if vals is not None:
            out[cd.rows_k[:nd], cd.rows_i[:nd]] = vals[:nd]
        return out

    @property
    def margins(self) -> np.ndarray:
        """coef @ phi + const: the tightening of each row by the formula, at the solution's
        true disturbance bounds (not the solver's epigraph variables, free on inactive rows),
        with the additive channel's constant part."""
        cd = self._mpc.cd
        return self._per_row(cd.coef_rows @ self.phi + cd.const_rows, np.nan)

    @property
    def solver_margins(self) -> np.ndarray:
        """The tightening the solver's epigraph variables t imply (>= ``margins`` on the rows
        that bind; free on the others; NaN without a solver answer)."""
        if self._t is None:
            return self._per_row(None, np.nan)
        cd = self._mpc.cd
        t_used = np.zeros(cd.N)  # unscaled: t_a / sy_a
        t_used[cd.t_steps] = np.maximum(self._t, 0.0) / cd.sy
        return self._per_row(cd.coef_rows @ t_used + cd.const_rows, np.nan)

    @property
    def slacks(self) -> np.ndarray:
        cd = self._mpc.cd
        return self._per_row(None if self._s is None else self._s / cd.rs, 0.0)

    def __repr__(self) -> str:
        return (f"Solution(status={self.status!r}, u={self.u!r}, cost_bound={self.cost_bound:.6g}, "
                f"slack={self.slack:.3g}, path={self.path!r}, reason={self.reason!r})")


def _lazy_view(key: str) -> property:
    """A field of :class:`_KernelSolution` made by its ``_view(key)`` on first read; a write
    replaces it (``__dict__[key]``)."""
    def get(self: _KernelSolution) -> np.ndarray | None:
        return self._view(key)

    def put(self: _KernelSolution, value: np.ndarray | None) -> None:
        self.__dict__[key] = value

    return property(get, put)


class _KernelSolution(Solution):
    """A :class:`Solution` of the DAQP kernel (:meth:`GCMPC._solve_kernel`): ``u`` a view of
    one copy of the kernel's [u; phi; s] (``ups``), ``phi`` and the soft rows' slacks views of
    that copy and t / w views of the solver's variables ``xs``, made on first access (the
    Python path's values; no step of the controller reads them); ``at``: the kernel's
    offsets (``QpKernel.at``: m, m + N, soft, nv, nv + nt)."""

    def __init__(self, mpc: GCMPC, x0: np.ndarray, u: np.ndarray, status: str,
                 cost_bound: float, slack: float, solve_time: float, iterations: int, path: str,
                 info: str, du_slack: float, solver_time: float, extra: dict,
                 ups: np.ndarray, xs: np.ndarray, at: tuple) -> None:
        self.u, self.status, self.cost_bound, self.slack = u, status, cost_bound, slack
        self.solve_time, self.solver_time, self.iterations = solve_time, solver_time, iterations
        self.path, self.info, self.reason, self.du_slack = path, info, "", du_slack
        self.extra, self._v = extra, None
        self._mpc, self._x0, self._pred = mpc, x0, None
        self._ups, self._xs, self._at = ups, xs, at

    def _view(self, name: str) -> np.ndarray | None:
        d = self.__dict__
        if name not in d:  # (made once: the same object on every access)
            (m, mN, soft, nv, nvt), ups, xs = self._at, self._ups, self._xs
            if name == "_phi":
                d[name] = ups[m:mN]
            elif name == "_s_":
                d[name] = ups[mN:] if soft else None
            else:
                d[name] = xs[nv:nvt] if name == "_t_" else xs[:nv]
        return d[name]

    # Solution's fields, read from the kernel's buffers on first access and settable as there
    phi = _lazy_view("_phi")  # type: ignore[assignment]
    _s = _lazy_view("_s_")  # type: ignore[assignment]
    _t = _lazy_view("_t_")  # type: ignore[assignment]
    _w = _lazy_view("_w_")  # type: ignore[assignment]


class GCMPC:
    """Guaranteed-cost robust MPC for an :class:`UncertainSystem`.

    Design keywords (they enter :func:`make_design`): ``S`` terminal weight, ``design``
    "riccati" or "lmi", ``error_gain`` "auto" or theta in [0, 1], ``eps`` to force the
    S-procedure multiplier. Online settings: a :class:`GCMPCSettings` as ``settings=``, and/or
    its fields as keywords (``soft``, ``backend``, ``backup``, ``du_weight``, ...), validated
    there. ``extra_rows``: :class:`~gcmpc_fmu.gcmpc.condensed.ExtraRows` appended to the
    design's constraint rows. ``settings.terminal`` "invariant" / "invariant-box": the
    terminal constraint x_N in the design's robust invariant polytope (:mod:`.terminal`;
    ``terminal_set`` the set, computed at setup; ``TerminalSetEmpty`` when there is none).
    """

    def __init__(
        self, system: UncertainSystem, Q: object, R: object, horizon: int = 10,
        Mx: object | None = None, Mu: object | None = None, o: object | None = None, *,
        S: object | None = None, design: str = "riccati", error_gain: str | float = "auto",
        eps: float | None = None, settings: GCMPCSettings | None = None,
        extra_rows: ExtraRows | None = None, **options: Any,
    ) -> None:
        if not isinstance(system, UncertainSystem):
            raise GCMPCError("system must be an UncertainSystem")
        st = GCMPCSettings.of(settings, **options)
        if Mx is None and Mu is None:
            Mx, Mu, o = np.zeros((0, system.n)), np.zeros((0, system.m)), np.zeros(0)
        elif Mx is None or Mu is None or o is None:
            raise GCMPCError("give Mx, Mu and o together (or none of them)")
        d = make_design(system, Q, R, horizon, Mx, Mu, o, S=S, design=design,
                        error_gain=error_gain, eps=eps)
        self._init_online(d, st, extra_rows)

    @classmethod
    def from_design(cls, design: Design, settings: GCMPCSettings | None = None, *,
                    extra_rows: ExtraRows | None = None, terminal_set: TerminalSet | None = None,
                    **options: Any) -> GCMPC:
        """The online problem of a stored (e.g. unpickled) design, without redesign.
        ``terminal_set``: the design's terminal set computed before (e.g. cached with it),
        used when ``settings.terminal`` asks for one."""
        if not isinstance(design, Design):
            raise GCMPCError("from_design needs a gcmpc Design")
        self = cls.__new__(cls)
        self._init_online(design, GCMPCSettings.of(settings, **options), extra_rows,
                          terminal_set)
        return self

    def _init_online(self, d: Design, st: GCMPCSettings, extra: ExtraRows | None,
                     terminal_set: TerminalSet | None = None) -> None:
        self.design: Design = d
        self.settings = st
        self.terminal_set: TerminalSet | None = None
        if st.terminal != "none":
            unc = "block" if st.terminal == "invariant" else "box"
            du = st.terminal_du_max
            ts = terminal_set if terminal_set is not None else \
                design_terminal_set(d, unc, du_max=du)
            if ts.uncertainty != unc:
                raise GCMPCError(f"terminal={st.terminal!r} needs a set for the {unc!r} "
                                 f"uncertainty, got one for {ts.uncertainty!r}")
            if (du is None) != (ts.rate is None) or (
                    du is not None and not np.allclose(np.broadcast_to(du, (d.system.m,)),
                                                       ts.rate)):
                raise GCMPCError(f"terminal_du_max={du!r} needs a set with that rate bound, "
                                 f"got one with {None if ts.rate is None else ts.rate.tolist()}")
            self.terminal_set = ts
            # the terminal rows after the caller's extra rows
            extra = terminal_extra_rows(d, ts) if extra is None else \
                extra.stack(terminal_extra_rows(d, ts))
        self.cd: Condensed = condense(d, extra)
        cd = self.cd
        N, n, m = d.N, cd.n, cd.m
        self._forms: dict[str, Formulation] = {}
        self._backends: dict[str, Any] = {}
        self._input_rows = np.flatnonzero(~np.any(d.Mx != 0, axis=1) & np.any(d.Mu != 0, axis=1))
        # per-solve data, flattened once
        q = cd.Yx_raw.shape[1]
        self._Yx = cd.Yx_raw.reshape(N * q, n)
        self._Yv = cd.Yv_raw.reshape(N * q, cd.nv)
        self._q = q
        self._coef_rs = cd.rs[:, None] * cd.coef_rows  # normalized margin coefficients
        self._K0 = d.K[0]
        self._P0 = d.P[0]
        self._cost_coef = d.margins.cost_coef
        # one product per solve: [rs coef @ phi (the normalized margins); cost_coef @ phi]
        self._margin_cost = np.ascontiguousarray(np.vstack([self._coef_rs, self._cost_coef]))
        # _finish's buffers (temporaries that do not leave a solve): the squared disturbance
        # arguments (N q; (N, q) view), the product above (its rows' and its cost part as
        # views), the check's row values, |w|
        nr = self._nr = cd.nrows
        self._yy = np.zeros(N * q)
        self._yy2 = self._yy.reshape(N, q)
        self._me = np.zeros(self._margin_cost.shape[0])
        self._me_rows, self._me_cost = self._me[:nr], self._me[nr:]
        self._viol = np.zeros(nr)
        self._absw = np.zeros(cd.nv)
        self._tn0 = None
        self._has_extra = cd.o_extra.size > 0
        self._m = m
        self._x_shape, self._u_shape = (n,), (m,)  # (the input checks' shapes)
        self._o_shape, self._m1 = d.o.shape, m == 1
        self._shapes = ((n,), d.o.shape, (m,), (m,))  # (x0, o, u_prev, du_max)
        self._kfast: tuple[Any, str] | None = None  # (primary backend, its name): its kernel
        self._ready = self._backup_ready = False  # prepare(): the primary / the backup set up
        self.backend_of(st.backend)  # the backup is set up on first use, or by prepare()

    # ------------------------------------------------------------------ settings views
    @property
    def soft(self) -> bool:
        return self.settings.soft

    @property
    def du_weight(self) -> float:
        return self.settings.du_weight

    @property
    def backend(self) -> str:
        return self.settings.backend

    @property
    def o(self) -> np.ndarray:
        """The default right-hand side of the constraints."""
        return self.design.o

    def __getstate__(self) -> dict:
        st = self.__dict__.copy()
        st["_backends"] = {}  # solver handles are not picklable; rebuilt on first use
        st["_ready"] = st["_backup_ready"] = False
        st["_kfast"] = None
        return st

    def backend_of(self, name: str) -> Any:
        """The set-up backend ``name`` (built on first use; its formulation kind once)."""
        b = self._backends.get(name)
        if b is None:
            try:
                kind = backend_kind(name)
            except ValueError as exc:
                raise GCMPCError(str(exc)) from None
            form = self._forms.get(kind)
            if form is None:
                form = self._forms[kind] = Formulation(self.cd, self.design.K, self.settings,
                                                       kind)
            st = self.settings
            b = load_backend(name)(form, st.options_of(name), time_limit=st.time_limit,
                                   iter_limit=st.iter_limit)
            self._backends[name] = b
        return b

    def prepare(self, backup: bool = True) -> None:
        """Set up now everything a solve would otherwise set up on its first use, so that no
        solve pays for it: the primary backend's solver where it defers that (DAQP: the
        workspace and its factorization; with the option ``kernel``, the kernel's plan of this
        design's arrays, :meth:`.backend_daqp.QpKernel.register`, ~55 us, otherwise registered
        inside the first kernel solve), its formulation's per-step input map (built for the
        bounds' length, :meth:`Formulation.update`) and, with ``backup``, the same for the
        backup backend (otherwise on its first use, ~10 ms for Clarabel). The solves that
        follow are the same; :attr:`ready` / :attr:`prepared` say what is set up."""
        st = self.settings
        names = [st.backend]
        if backup and st.backup is not None and st.backup != st.backend:
            names.append(st.backup)
        no = self.design.o.size + self.cd.o_extra.size
        for name in names:
            b = self.backend_of(name)
            if hasattr(b, "prepare"):
                b.prepare()
            if b.form.n_o != no:
                b.form._input_map(no)
            k = getattr(b, "kernel", None)  # DAQP's compiled path: its plan registered now
            if k is not None and b.model is not None and k.Z is not b.form.Z:
                k.register(self, b)
                self._kernel_registered(b)
        self._ready = True
        self._backup_ready = self._backup_ready or backup or st.backup in (None, st.backend)

    def _kernel_registered(self, b: Any) -> None:
        """After ``b``'s kernel plan is registered: if ``b`` is the primary backend,
        :meth:`_solve_on` finds it without looking it up (``_kfast``)."""
        name = self.settings.backend
        if self._backends.get(name) is b:
            self._kfast = (b, name)

    @property
    def ready(self) -> bool:
        """The primary backend is set up (:meth:`prepare`): a solve on it sets nothing up."""
        return self._ready

    @property
    def prepared(self) -> bool:
        """The primary and the backup backend are set up (:meth:`prepare` with ``backup``)."""
        return self._ready and self._backup_ready

    def warm_start_from(self, other: GCMPC) -> None:
        """Start this problem's next solve from the final working set of ``other``'s (a design
        of the same structure, e.g. the neighbouring point of a gain schedule), on backends
        that keep one (DAQP); otherwise nothing."""
        name = self.settings.backend
        src = other._backends.get(name)
        if src is None or not hasattr(src, "active_set"):
            return
        self.backend_of(name).warm_start(src.active_set(), getattr(src, "last_x", None))

    def step_data(self) -> dict[str, Any]:
        """The data of this design that one DAQP step reads (``docs/controller.md`` section 8):
        the input map ``Z``, DAQP's problem (``H``, ``f0`` the constant part of the linear
        cost (the slack penalties; f[:m] is written per step), ``A``, ``bup_x`` / ``blo``
        variable and row bounds, ``sense``, soft weights ``rho`` / ``w``, its ``settings``),
        the output map ``Post``, ``margin_cost``, ``K0``, ``P0``, ``T``, ``tn``, ``rows_i``,
        ``rs`` and the sizes and constants. Arrays are the live ones (read only)."""
        b = self.backend_of("daqp")
        form = b.form
        if form.n_o != self.design.o.size + self.cd.o_extra.size:
            form._input_map(self.design.o.size + self.cd.o_extra.size)
        cd, st = self.cd, self.settings
        return {
            "n": cd.n, "m": cd.m, "N": cd.N, "q": self._q, "nv": cd.nv, "nt": cd.nt,
            "nx": form.nx, "nsd": form.nsd, "nrows": cd.nrows, "nsig": form.nsig,
            "ndu": form.ndu, "n_o": form.n_o, "Z": form.Z, "Post": form.Post,
            "margin_cost": self._margin_cost, "K0": self._K0, "P0": self._P0, "T": cd.T,
            "tn": form.tn, "rows_i": cd.rows_i, "rs": cd.rs, "o_extra": cd.o_extra,
            "H": b.H, "f0": b.f.copy() if b._ns else form.f0.copy(), "A": b.A,
            "bup_x": b.bup[: b.A.shape[1]].copy(), "blo": b.blo,
            "sense": b.sense, "rho": getattr(b, "_rho", None), "w": getattr(b, "_w", None),
            "settings": dict(b._opts), "native_soft": bool(b._soft), "O_CLIP": O_CLIP,
            "feas_tol": st.feas_tol, "du_weight": st.du_weight, "screen": st.screen,
        }

    def reset(self) -> None:
        """Forget the solvers' warm starts: the next solves do not depend on earlier ones (a
        controller reused across runs stays reproducible run by run)."""
        for b in self._backends.values():
            b.reset()

    # ------------------------------------------------------------------ helpers
    def _check_x0(self, x0: object, finite: bool = True) -> np.ndarray:
        if type(x0) is np.ndarray and x0.dtype == np.float64 and x0.ndim == 1:
            x = x0  # the common case, without a copy
        else:
            x = np.asarray(x0, dtype=float).reshape(-1)
        if x.shape != self._x_shape:
            raise GCMPCError(f"x0 has {x.size} entries, expected {self.design.system.n}")
        # a finite sum means finite entries (the exact test only when it is not, e.g. overflow)
        if finite and not all_finite(x):
            raise GCMPCError("x0 contains NaN or Inf")
        return x

    def _check_o(self, o: object | None, finite: bool = True) -> np.ndarray:
        if o is None:
            return self.design.o
        om = o if type(o) is np.ndarray and o.dtype == np.float64 else \
            np.asarray(o, dtype=float).reshape(-1)
        if om.shape != self.design.o.shape:
            raise GCMPCError(f"o has {om.size} entries, expected {self.design.o.size}")
        if finite and not math.isfinite(om.dot(om)) and np.isnan(om).any():
            raise GCMPCError("o contains NaN")
        return om

    def _check_finite(self, x: np.ndarray, om: np.ndarray, up: np.ndarray | None) -> None:
        """The finiteness tests of :meth:`_inputs` (``finite=False`` leaves them out), with its
        errors: x0 finite, o not NaN (inf: no bound), u_prev finite."""
        self._check_x0(x)
        self._check_o(om)
        if up is not None and not all_finite(up):
            raise GCMPCError(f"u_prev must be {self._m} finite numbers")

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

    def _phi(self, x0: np.ndarray, v_flat: np.ndarray) -> np.ndarray:
        if self._q == 0:
            return np.zeros(self.cd.N)
        y = self._Yx @ x0
        y += self._Yv @ v_flat
        y *= y
        return np.sqrt(y.reshape(self.cd.N, self._q).sum(axis=1))

    def _cost_bound(self, x0: np.ndarray, wn: np.ndarray, phi: np.ndarray,
                    du: np.ndarray | None) -> float:
        """x0'P0x0 + sum_k (||Lbar_k' v_k|| + cost_coef[k] @ phi)^2 [+ du_weight ||du_0||^2]."""
        e = self._cost_coef @ phi
        e += wn
        J = float(x0 @ self._P0 @ x0) + float(e @ e)
        if du is not None and self.settings.du_weight > 0:
            J += self.settings.du_weight * float(du @ du)
        return J

    def cost_bound_of(self, x0: np.ndarray, v: np.ndarray, u_prev: np.ndarray | None) -> float:
        """The guaranteed cost bound of offsets ``v`` (N, m) from ``x0``."""
        d = self.design
        vf = np.asarray(v, dtype=float).reshape(-1)
        w = np.linalg.solve(self.cd.T, vf).reshape(d.N, self._m)  # w_k = Lbar_k' v_k
        du = None if u_prev is None else -self._K0 @ x0 + vf[: self._m] - u_prev
        return self._cost_bound(x0, np.linalg.norm(w, axis=1), self._phi(x0, vf), du)

    def _fallback(self, x0, o, u_prev, status: str, info: str, t0: float, it: int,
                  pname: str, du_max: np.ndarray | None, reason: str,
                  solver_time: float = np.nan) -> Solution:
        d = self.design
        N, m = d.N, self._m
        box = None
        if du_max is not None and u_prev is not None:
            box = (u_prev - du_max, u_prev + du_max)
        u = self.saturate(-self._K0 @ x0, o, box)
        if not np.all(np.isfinite(u)):
            u = np.zeros(m) if u_prev is None else u_prev.copy()
        v = np.zeros((N, m))
        v[0] = u + self._K0 @ x0
        return Solution(self, x0, u, status, self.cost_bound_of(x0, v, u_prev), 0.0, v,
                        self._phi(x0, v.reshape(-1)), None, None,
                        solve_time=time.perf_counter() - t0, iterations=it, path=pname,
                        info=info, du_slack=self._du_excess(u, u_prev, du_max), reason=reason,
                        solver_time=solver_time)

    def fallback(self, x0: object, o: object | None = None, u_prev: object | None = None,
                 du_max: object | None = None, reason: str = "") -> Solution:
        """The saturated feedback -K_0 x0 with its guaranteed cost bound (status "fallback"),
        without any solver: the answer when there is no time to solve."""
        t0 = time.perf_counter()
        x, om, up, dm = self._inputs(x0, o, u_prev, du_max)
        return self._fallback(x, om, up, "fallback", "no solve", t0, 0, "", dm, reason)

    def _slack_fraction(self, s: np.ndarray | None, om: np.ndarray, du_ex: float,
                        dm: np.ndarray | None) -> float:
        """The largest slack as a fraction of the bound it loosens: row slack (user units)
        / |o_i|, rate excess / du_max (in user units where that bound is 0)."""
        out = 0.0
        if s is not None and s.size:
            o_all = np.concatenate([om, self.cd.o_extra]) if self._has_extra else om
            bound = np.abs(o_all[self.cd.rows_i])
            bound[~(bound > 0)] = 1.0  # a zero bound: user units
            frac = s / self.cd.rs / bound
            frac[~np.isfinite(bound)] = 0.0
            out = float(frac.max())
        if du_ex > 0 and dm is not None:
            d = float(np.min(dm))
            out = max(out, du_ex / d if d > 0 else du_ex)
        return out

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
        m = self._m
        if type(du_max) is np.ndarray and du_max.dtype == np.float64 and du_max.shape == \
                self._u_shape:
            dm = du_max
        else:
            dm = np.asarray(du_max, dtype=float).reshape(-1)
            if dm.size == 1 and m > 1:
                dm = np.full(m, dm[0])
        if dm.shape != (m,):
            raise GCMPCError(f"du_max has {dm.size} entries, expected 1 or {m}")
        lo = dm.item(0) if m == 1 else float(dm.min())
        if not lo >= 0:  # negative or NaN
            raise GCMPCError(f"du_max must be >= 0 (inf: no bound), got {dm}")
        if lo == np.inf:
            return None
        if up is None:
            raise GCMPCError("du_max needs u_prev (the bound is on |u_0 - u_prev|)")
        return dm

    def _inputs(self, x0, o, u_prev, du_max, finite: bool = True):
        """The inputs as float arrays, checked (GCMPCError otherwise); ``finite=False``: without
        the finiteness tests of x0, o and u_prev (:meth:`_check_finite`; a solve tests them
        when its one test of all inputs at once, :meth:`Formulation.load`, fails)."""
        x = self._check_x0(x0, finite)
        om = self._check_o(o, finite)
        up = None
        if u_prev is not None:
            up = u_prev if (type(u_prev) is np.ndarray and u_prev.dtype == np.float64
                            and u_prev.ndim == 1) else \
                np.asarray(u_prev, dtype=float).reshape(-1)
            if up.shape != self._u_shape or (finite and not all_finite(up)):
                raise GCMPCError(f"u_prev must be {self._m} finite numbers")
        return x, om, up, self._check_du_max(du_max, up)

    # ------------------------------------------------------------------ solve
    def solve(self, x0: object, o: object | None = None, u_prev: object | None = None,
              backend: str | None = None, du_max: object | None = None,
              deadline: float | None = None,
              clock: Callable[[], float] = time.perf_counter,
              solvers_end: float | None = None) -> Solution:
        """Solve on ``backend`` (default: the settings'); if that ends in "fallback" (solver
        error, cycling, limit, failed check) or "infeasible" and a ``backup`` is set, solve the
        same problem on it before settling for the saturated feedback. Before the backup, a
        backend whose ``cold_restart()`` accepts the failure (DAQP: a warm start that cycled or
        hit the iteration limit) solves the same problem once more from its cold start
        (``extra["cold_restart"]``: the first solve's info). ``deadline``: an instant of
        ``clock`` (default ``time.perf_counter``); the cold restart and the backup are tried
        only before it. ``solvers_end``: an instant of ``clock`` by which every solve but the
        first must have spent its time limit: the cold restart's and the backup's limits are
        cut to the time left until then (backends with ``cut_time_limit``; the limits are wall
        time, which bounds the thread's CPU time too), so that a late second solve cannot run
        past the caller's reserve. ``solve_time`` and ``iterations`` cover every solve and
        ``info`` says that the backup answered."""
        backup = self.settings.backup
        sol = self._solve_on(x0, o, u_prev, backend, du_max, screen=backup is not None)
        if sol is None:  # screened: far outside the rows, the backup solves first
            return self._solve_cut(x0, o, u_prev, backup, du_max, solvers_end, clock)
        if sol.status == "fallback" and (deadline is None or clock() < deadline):
            sol = self._cold_restart(sol, x0, o, u_prev, backend, du_max, solvers_end, clock)
        # "infeasible" too: the QP's 1-norm bound is more conservative than the exact SOCP,
        # which may still be feasible
        if sol.status not in ("fallback", "infeasible") or backup is None or backup == sol.path:
            return sol
        if deadline is not None and clock() >= deadline:
            return sol
        second = self._solve_cut(x0, o, u_prev, backup, du_max, solvers_end, clock)
        assert second is not None  # (not screened)
        second.solve_time += sol.solve_time
        second.info = f"{sol.path} failed ({sol.info}); {backup}: {second.info}".rstrip(": ")
        return second

    def _solve_cut(self, x0: object, o: object | None, u_prev: object | None,
                   backend: str | None, du_max: object | None, solvers_end: float | None,
                   clock: Callable[[], float]) -> Solution:
        """:meth:`_solve_on` (not screened) with the backend's time limit cut to the time left
        until ``solvers_end`` (None: as configured), and restored after."""
        b = self.backend_of(backend or self.settings.backend)
        cut = getattr(b, "cut_time_limit", None) if solvers_end is not None else None
        if cut is not None:
            assert solvers_end is not None
            cut(solvers_end - clock())
        try:
            sol = self._solve_on(x0, o, u_prev, backend, du_max)
        finally:
            if cut is not None:
                cut(None)
        assert sol is not None  # (not screened)
        return sol

    def _cold_restart(self, sol: Solution, x0: object, o: object | None, u_prev: object | None,
                      backend: str | None, du_max: object | None,
                      solvers_end: float | None = None,
                      clock: Callable[[], float] = time.perf_counter) -> Solution:
        """``sol`` solved again from the backend's cold start if its ``cold_restart()`` takes
        the failure (``sol`` itself otherwise), within ``solvers_end`` (:meth:`solve`)."""
        restart = getattr(self.backend_of(backend or self.settings.backend), "cold_restart", None)
        if restart is None or not restart():
            return sol
        second = self._solve_cut(x0, o, u_prev, backend, du_max, solvers_end, clock)
        second.solve_time += sol.solve_time
        second.iterations += sol.iterations
        second.extra["cold_restart"] = sol.info
        return second

    def _solve_on(self, x0: object, o: object | None = None, u_prev: object | None = None,
                  backend: str | None = None, du_max: object | None = None,
                  screen: bool = False) -> Solution | None:
        """Solve from the measured state ``x0``; ``o`` overrides the constraint bounds for this
        solve, ``u_prev`` is the previously applied input (for ``du_weight`` and ``du_max``),
        ``du_max`` (scalar or (m,), >= 0, inf = none) bounds the first input's change:
        |u_0 - u_prev| <= du_max componentwise (hard, or with one slack when ``soft``; the
        fallback is saturated to the rate interval too where that is compatible with the input
        rows). Numerical trouble never raises: it yields status "fallback"."""
        t0 = time.perf_counter()
        kf = self._kfast  # (the primary backend with its kernel's plan registered)
        if (kf is not None and backend is None
                and type(x0) is type(o) is type(u_prev) is type(du_max) is _ND
                and x0.dtype is o.dtype is u_prev.dtype is du_max.dtype is _F64
                and (x0.shape, o.shape, u_prev.shape, du_max.shape) == self._shapes
                and 0.0 <= (du_max.item(0) if self._m1 else float(du_max.min())) < _INF):
            # the DAS step's call on the primary's kernel: every input given, a float array of
            # its shape, a finite rate bound >= 0 (_solve_kernel without its look-ups)
            b, pname = kf
            x, om, up, dm = x0, o, u_prev, du_max
            try:
                code = b.kernel_solve(x, om, up, dm, self.settings.screen if screen else None)
            except Exception as exc:  # never propagate numerical trouble (as below)
                return self._fallback(x, om, up, "fallback", f"solver error: {exc!r}", t0, 0,
                                      pname, dm, "solver-failed")
            if code == QK_OK:
                form = b.form
                form.x0 = x  # (update_loaded's state)
                form.du_on = True
                return self._kernel_solution(b.kernel, x, True, t0, pname)
            sol = self._kernel_answer(b, code, x, om, up, dm, t0, pname)
            if sol is not _PYTHON_PATH:
                return sol
        else:
            pname = backend or self.settings.backend
            b = self._backends.get(pname)
            if getattr(b, "kernel", None) is not None and b.model is not None:
                x, om, up, dm = self._kernel_inputs(x0, o, u_prev, du_max)
                sol = self._solve_kernel(b, x, om, up, dm, screen, t0, pname)
                if sol is not _PYTHON_PATH:
                    return sol
            else:
                x, om, up, dm = self._inputs(x0, o, u_prev, du_max, finite=False)
        b = self.backend_of(pname)
        form = b.form
        o_ext = np.concatenate([om, self.cd.o_extra]) if self._has_extra else om
        # the input vector written once; its one finiteness test covers x0, o, u_prev and
        # du_max (the separate tests, with their errors, only when it fails)
        finite = form.load(x, o_ext, up, dm)
        if not finite:
            self._check_finite(x, om, up)
        try:
            if finite:
                form.update_loaded(x, up, dm)
            else:
                form.update_blocks(x, o_ext, up, dm)
            lim = self.settings.screen
            if screen and lim is not None and form.nrows and form.b_env.min() < -lim:
                return None  # (the caller solves on the backup)
            res: PathResult = b.solve()
        except Exception as exc:  # solver crash: never propagate numerical trouble
            return self._fallback(x, om, up, "fallback", f"solver error: {exc!r}", t0, 0, pname,
                                  dm, "solver-failed")
        st = getattr(b, "solver_time", np.nan)
        if res.status == "infeasible":
            return self._fallback(x, om, up, "infeasible", res.raw_status, t0, res.iterations,
                                  pname, dm, "infeasible", st)
        if res.status != "solved" or res.w is None or not all_finite(res.w):
            return self._fallback(x, om, up, "fallback", f"solver: {res.raw_status}", t0,
                                  res.iterations, pname, dm,
                                  _LIMIT_REASON.get(res.limit, "solver-failed"), st)
        return self._finish(x, om, up, res, t0, pname, dm, form, st)

    def _kernel_inputs(self, x0: object, o: object | None, u_prev: object | None,
                       du_max: object | None) -> tuple:
        """The inputs as ``_inputs(finite=False)`` takes them: float arrays of the right shapes
        as they are, anything else (a float64 of another dtype object included) by ``_inputs``,
        with its conversions and errors."""
        if (type(x0) is _ND and x0.dtype is _F64 and x0.shape == self._x_shape
                and (o is None or (type(o) is _ND and o.dtype is _F64
                                   and o.shape == self._o_shape))
                and (u_prev is None or (type(u_prev) is _ND and u_prev.dtype is _F64
                                        and u_prev.shape == self._u_shape))):
            om = self.design.o if o is None else o
            if du_max is None:
                return x0, om, u_prev, None
            if (type(du_max) is _ND and du_max.dtype is _F64
                    and du_max.shape == self._u_shape):
                lo = du_max.item(0) if self._m1 else float(du_max.min())
                if 0.0 <= lo < _INF and u_prev is not None:
                    return x0, om, u_prev, du_max
                if lo == _INF:
                    return x0, om, u_prev, None  # (inf: no bound)
                # NaN, negative, a bound without u_prev: _inputs' errors
        return self._inputs(x0, o, u_prev, du_max, finite=False)

    def _solve_kernel(self, b: Any, x: np.ndarray, om: np.ndarray, up: np.ndarray | None,
                      dm: np.ndarray | None, screen: bool, t0: float, pname: str) -> Any:
        """:meth:`_solve_on`'s update, solve and :meth:`_finish` by the DAQP backend's kernel
        (one compiled call: ``DaqpBackend.kernel_solve``), with the same statuses, reasons,
        info strings and Solution fields; ``_PYTHON_PATH`` when the input vector is not finite
        (or the input map is not built yet): the caller's path then solves."""
        form, k = b.form, b.kernel
        if k.Z is not form.Z:  # the plan of this design's arrays (prepare registers it)
            if form.n_o != self.design.o.size + self.cd.o_extra.size:
                return _PYTHON_PATH  # (the first update builds the input map)
            k.register(self, b)
            self._kernel_registered(b)
        try:
            code = b.kernel_solve(x, om, up, dm, self.settings.screen if screen else None)
        except Exception as exc:  # never propagate numerical trouble (as _solve_on)
            return self._fallback(x, om, up, "fallback", f"solver error: {exc!r}", t0, 0, pname,
                                  dm, "solver-failed")
        if code == QK_OK:
            form.x0 = x  # (update_loaded's state)
            form.du_on = up is not None and dm is not None
            return self._kernel_solution(k, x, dm is not None, t0, pname)
        return self._kernel_answer(b, code, x, om, up, dm, t0, pname)

    def _kernel_solution(self, k: Any, x: np.ndarray, rate: bool, t0: float,
                         pname: str) -> Solution:
        """_finish's Solution from the kernel's numbers (QK_OK; ``rate``: du_max given)."""
        io, sc = k.io_out, k.sc_out
        soft = io[4]
        ups = k.ups.copy()  # [u; phi; s]: u a view now, phi, s, t, w on first access
        return _KernelSolution(self, x, ups[:k.m], "soft" if soft else "optimal", sc[3],
                               sc[2] if soft else 0.0, time.perf_counter() - t0, io[1], pname,
                               _DAQP_INFO.get(io[0]) or f"daqp exitflag {io[0]}",
                               sc[1] if rate else 0.0, sc[4],
                               {"plan_slack": sc[5]} if k.plan_slack else {}, ups, k.x_out,
                               k.at)

    def _kernel_answer(self, b: Any, code: int, x: np.ndarray, om: np.ndarray,
                       up: np.ndarray | None, dm: np.ndarray | None, t0: float,
                       pname: str) -> Any:
        """The answer of the kernel's solve whose code is not QK_OK: ``_PYTHON_PATH`` (not
        finite), None (screened), or the fallback with _finish's reasons."""
        if code == QK_NOT_FINITE:
            return _PYTHON_PATH
        form, k = b.form, b.kernel
        form.x0 = x  # (update_loaded's state)
        form.du_on = up is not None and dm is not None
        if code == QK_SCREENED:
            return None
        st = b.solver_time
        if code == QK_FAILED:
            res = b.kernel_failure()
            if res.status == "infeasible":
                return self._fallback(x, om, up, "infeasible", res.raw_status, t0,
                                      res.iterations, pname, dm, "infeasible", st)
            return self._fallback(x, om, up, "fallback", f"solver: {res.raw_status}", t0,
                                  res.iterations, pname, dm,
                                  _LIMIT_REASON.get(res.limit, "solver-failed"), st)
        it, sc = k.io_out[1], k.sc_out
        if code == QK_CHECK_ROWS:
            return self._fallback(x, om, up, "fallback",
                                  f"solution fails the feasibility check by {sc[0]:.3g}",
                                  t0, it, pname, dm, "check-failed", st)
        assert code == QK_CHECK_RATE
        return self._fallback(x, om, up, "fallback",
                              f"solution fails the rate bound by {sc[1]:.3g}", t0,
                              it, pname, dm, "check-failed", st)

    def _finish(self, x, om, up, res: PathResult, t0: float, pname: str,
                dm: np.ndarray | None, form: Formulation, solver_time: float) -> Solution:
        """The solver's answer checked and turned into a :class:`Solution`. Temporaries that
        do not leave the call (the squared disturbance arguments, the margins and cost terms
        ``me``, the check's row values) live in buffers of this problem, made once
        (:meth:`_init_online`); what the Solution keeps (phi, the soft rows' slacks, u) is new
        per solve. The same floats as the expressions they replace: ``ndarray.dot`` is the
        product ``@`` computes (gemv / dot), ``np.add.reduce`` is ``sum``."""
        cd = self.cd
        N, m = cd.N, self._m
        w = res.w
        # one product gives Cw w, A_env x, the disturbance arguments y and the first input
        xs = res.x
        if xs is None:  # a result built from its parts: x = [w, t, rate slacks]
            xs = np.zeros(form.nx)
            xs[:cd.nv], xs[cd.nv:cd.nv + cd.nt] = w, res.t
            if form.nsd:
                xs[cd.nv + cd.nt] = res.sd or 0.0
                if form.nsd == 2:
                    xs[cd.nv + cd.nt + 1] = res.sd_plan or 0.0
        form.post(xs, x)
        if self._q:  # phi_k = ||y_k||: the squares summed per step, in place
            np.square(form.y, out=self._yy)
            phi = np.add.reduce(self._yy2, axis=1)
            np.sqrt(phi, out=phi)
        else:
            phi = np.zeros(N)
        me = self._me  # [rs coef @ phi (nrows); cost_coef @ phi (N)]
        self._margin_cost.dot(phi, out=me)
        s = res.s
        if res.native_soft:  # the solver's soft rows: their excess at the solution
            s = np.subtract(form.Aenv_x, form.b_env)
            np.maximum(s, 0.0, out=s)
        # a-posteriori check with the TRUE phi (sound whatever bound the backend used):
        # rs (nominal + coef @ phi - o) - s <= feas_tol, i.e. Cw w + (rs coef) phi - b_env - s
        nr = self._nr
        feas_tol = self.settings.feas_tol
        if nr:
            viol = np.add(form.Cw_w, self._me_rows, out=self._viol)
            viol -= form.b_env
            if s is not None:
                viol -= s
            worst = float(np.maximum.reduce(viol))
            if not worst <= feas_tol:  # NaN fails too
                return self._fallback(x, om, up, "fallback",
                                      f"solution fails the feasibility check by {worst:.3g}",
                                      t0, res.iterations, pname, dm, "check-failed", solver_time)
        u = form.u0.copy()
        sd = float(res.sd) if (res.sd is not None and dm is not None) else 0.0
        du_ex = 0.0
        if dm is not None:  # the rate rows, normalized as in the formulation
            if m == 1:
                u_0 = u.item(0)
                ex = abs(u_0 - up.item(0)) - dm.item(0)
                du_ex = max(ex, 0.0) if ex == ex else 0.0  # NaN (inf - inf): no bound
                nviol = ex / form.tn0 - sd if math.isfinite(ex) else 0.0
            else:
                du_ex = self._du_excess(u, up, dm)
                exv = np.abs(u - up) - dm
                fin = np.isfinite(exv)
                nviol = float(np.max(exv[fin] / form.tn[:m][fin])) - sd if fin.any() else 0.0
            if nviol > feas_tol:
                return self._fallback(x, om, up, "fallback",
                                      f"solution fails the rate bound by {du_ex:.3g}", t0,
                                      res.iterations, pname, dm, "check-failed", solver_time)
        smax = float(np.maximum.reduce(s)) if (s is not None and s.size) else 0.0
        smax = max(smax, sd)
        status = "soft" if smax > feas_tol else "optimal"
        slack = 0.0  # reported as a fraction of the bound it loosens
        if status == "soft":
            slack = self._slack_fraction(s, om, du_ex, dm)
        e = self._me_cost  # (a view of me)
        if m == 1:
            e += np.abs(w, out=self._absw)
        else:
            e += np.linalg.norm(w.reshape(N, m), axis=1)
        cb = float(x.dot(self._P0).dot(x)) + float(e.dot(e))
        du_weight = self.settings.du_weight
        if up is not None and du_weight > 0:
            if m == 1:  # one input: du'du is the one product du0 * du0 (the same float)
                du0 = u.item(0) - up.item(0)
                cb += du_weight * (du0 * du0)
            else:
                du = u - up
                cb += du_weight * float(du @ du)
        return Solution(self, x, u, status, cb, slack, None, phi, s, res.t,
                        solve_time=time.perf_counter() - t0, iterations=res.iterations,
                        path=pname, info=res.raw_status, du_slack=du_ex,
                        solver_time=solver_time,
                        extra={} if res.sd_plan is None else {"plan_slack": res.sd_plan}, w=w)
