"""Backend "daqp": the sound QP (:mod:`.formulation`, kind "qp") by DAQP (dense dual active set).

Set up once per design (dense H and A, contiguous); each solve passes only the new linear cost
and upper bounds (``Model.update``), warm-started from the previous active set. The soft envelope
rows are DAQP's native soft constraints (sense 8) with per-row weights: DAQP adds a slack
s_r >= 0 to row r and the cost w_r s_r + s_r^2 / (2 rho_r), so w_r = slack_lin and
rho_r = 1 / (2 slack_quad) give exactly the problem with explicit slacks (same optimum, same
bound) without nrows extra variables (option ``native_soft=False``: explicit slack variables
instead, for comparison; ``python -m testbench.perf gcmpc`` times both). The rate slacks stay
variables (one shared per group of rows, a different penalty than per-row slacks). A tiny
weight (~1e-6) on t makes the Hessian definite (the constraints are unchanged, so soundness is
not affected).

Warm starts: across the solves of one design DAQP keeps its working set. Another design of the
same structure (a gain-schedule switch) can start from this one's final working set
(:meth:`DaqpBackend.active_set` -> :meth:`DaqpBackend.warm_start`): the rows with a nonzero
multiplier, and for a soft row its slack state (DAQP's penalty 0.5 rho (|lam| - w)_+^2: no slack
while |lam| <= w), which DAQP otherwise starts as "slack free"; and each 1-norm epigraph block
in it starts from this design's sign row that is largest at the other design's solution
(:meth:`DaqpBackend._epigraph_rows`). On the default box's slalom a switch then takes 30
iterations at the median instead of 53 from the multiplier signs alone and ~80 from the empty
set (``python -m testbench.perf cfmu`` prints the distributions). Shifting the working set by
one stage (row k from row k + 1 of the previous plan), within a design or at a switch, was
measured and is worse (within a design: median 17 iterations instead of 3);
``docs/controller_fmu.md`` ("Performance") has the variants measured. The C controller
(``fmu_build/controller/c/gcmpc_das.c``) does the same, iteration for iteration.

The kernel (option ``kernel: True``, with ``library`` only; not the default): on the C build,
one compiled call per solve (``fmu_build/controller/c/qp_kernel.c``, :class:`QpKernel`) does
what ``Formulation.update_loaded``, :meth:`DaqpBackend.solve` (the working set to start from,
the epigraph reduction, the row screening, the solve and its a-posteriori loop) and the numeric
part of ``GCMPC._finish`` do, over a plan of this design's arrays registered once (by
``GCMPC.prepare``, else in the first kernel solve; :attr:`QpKernel.registrations`); Python
builds the Solution and the fallbacks as before. The call is the library's Python function
``_qp_kernel.solve`` (which also writes the input vector) where ``qp_kernel.c`` was compiled
with Python's headers, else ctypes' call after the writes in Python. Its products call the
BLAS numpy calls, with numpy's arguments, so the floats are the Python path's
(``tests/test_qp_kernel.py``). A solve whose input vector is not finite, explicit row slacks
(``native_soft=False``) and the wheel take the Python path.

Cold restart: a warm start can lead DAQP into cycling (exit flag -2) or the iteration limit on
a nearly degenerate step that it solves from the empty working set. :meth:`DaqpBackend.cold_restart`
(called by :meth:`GCMPC.solve` after such a failure) makes the next solve of the same problem
start from the base working set, as after :meth:`reset`; the C controller does the same.

:meth:`DaqpBackend.prepare` sets the model up before the first solve; :meth:`DaqpBackend.reset`
keeps a set-up model and starts its next solve from the base working set (the same solves as a
new model, bit for bit).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from .backends import SetupRefusedError
from .condensed import O_CLIP
from .formulation import Formulation, PathResult, all_finite
from .time_limits import TIME_LIMIT_FLOOR, as_daqp, cut_limit

__all__ = ["DaqpBackend", "QpKernel"]

_INF = 1e30
# DAQP's pivot_tol, this backend's default (an option "pivot_tol" replaces it; the C export
# mirrors it): 0 turns off DAQP's reordering of the last two rows of the working set when the
# second last has a pivot D below the tolerance (default 1e-8). That reordering removes and
# re-adds a row and recurses (daqp_pivot_last <-> daqp_remove_constraint): on extreme in-range
# states (nearly dependent soft and epigraph rows) it swapped up to ~2500 rows in one solve,
# 6-20 ms spent inside 12-60 counted iterations and past DAQP's time check (every 32
# iterations). Without it an iteration is one row added or removed (O(m n)), so iterations
# bound the work. The slalom never triggers it (0 swaps in 1000 steps): the same solves.
PIVOT_TOL = 0.0
# the DAQP release whose pivot_tol semantics PIVOT_TOL relies on: 0.11.0 reads pivot_tol only in
# daqp_pivot_last; DAQP's later sources also gate daqp_refine_active on it, so another release
# must be re-checked (the worst random states, tests/test_controller_fmu_deadline.py) first
PIVOT_TOL_DAQP = "0.11.0"


def check_daqp_version(version: str, what: str = "daqp") -> None:
    """Raise RuntimeError unless ``version`` (of the DAQP wheel or sdist ``what``) is
    ``PIVOT_TOL_DAQP``, the release whose pivot_tol semantics ``PIVOT_TOL`` = 0 was checked on."""
    if version != PIVOT_TOL_DAQP:
        raise RuntimeError(
            f"{what} is DAQP {version}, PIVOT_TOL = {PIVOT_TOL} was checked on DAQP "
            f"{PIVOT_TOL_DAQP} only (pivot_tol read only in daqp_pivot_last there; later DAQP "
            "also gates daqp_refine_active on it): re-check the worst random states "
            "(tests/test_controller_fmu_deadline.py) and update PIVOT_TOL_DAQP")


# The row screening (exact: the QP is unchanged): before a warm solve DAQP is told to leave out
# (sense flag DAQP_IMMUTABLE, never added to its working set) the rows that are far from active
# at a reference point (the handed-over x at a design switch, else the last solution): in each
# epigraph block (the nsig / nt norm-bound rows of one t_a) all but its SCREEN_KEEP largest,
# and the envelope rows below -SCREEN_SLACK there (normalized units); never a row in the
# working set the solve starts from. At DAQP's optimum every left-out row is evaluated, one
# violated beyond DAQP's primal tolerance is let in and DAQP solves again from its working set,
# until none is: an optimum of the relaxation that satisfies every row is the full QP's. The
# scan for the most violated row then forms M_i u for the rows it scans only (DAQP's M u buffer
# set aside: the same sums). Options "screen_keep" / "screen_slack" replace them (keep 0: off);
# the C export mirrors them. Only on a DAQP build that can flag rows in place (CDaqpModel, the
# C controller's): the wheel's Model.update(sense=...) refactors the working set each time.
# Slalom, callgrind (docs/controller_fmu.md "Performance"): C step p99 1.82 M -> 1.29 M
# instructions (1-norm), 6.44 M -> 3.78 M (polygon).
SCREEN_KEEP = 2
SCREEN_SLACK = 0.01


def screen_settings(options: dict) -> tuple[int, float]:
    """The row screening's (rows kept per epigraph block, the envelope rows' margin) from the
    DAQP options (``screen_keep`` / ``screen_slack``, else ``SCREEN_KEEP`` / ``SCREEN_SLACK``);
    ValueError unless an integer >= 0 and a finite number >= 0."""
    keep = options.get("screen_keep", SCREEN_KEEP)
    slack = options.get("screen_slack", SCREEN_SLACK)
    if (isinstance(keep, bool) or not isinstance(keep, (int, np.integer))
            or not 0 <= keep <= 2**31 - 1):  # the C controller's int
        raise ValueError(f"DAQP option screen_keep must be an integer in [0, 2**31 - 1], got "
                         f"{keep!r}")
    if (isinstance(slack, bool) or not isinstance(slack, (int, float, np.floating))
            or not math.isfinite(slack) or slack < 0):
        raise ValueError(f"DAQP option screen_slack must be a finite number >= 0, got {slack!r}")
    return int(keep), float(slack)


# the DAQP settings that are counts (DAQP reads them as integers), and the least of each
_COUNTS = {"iter_limit": 1, "cycle_tol": 0}
_INT_MAX = 2**31 - 1  # DAQP's int
# this backend's own options beside DAQP's settings (_SETTINGS)
_OWN = ("native_soft", "library", "kernel", "screen_keep", "screen_slack")


def check_options(options: Mapping[str, Any]) -> None:
    """ValueError naming the first DAQP option of ``options`` (the "daqp" table of
    ``solver_options``) that this backend cannot take: an unknown name; one of DAQP's settings
    (``_SETTINGS``) that is not a finite real number >= 0 (``iter_limit`` an integer >= 1,
    ``cycle_tol`` an integer >= 0, both within DAQP's int; ``time_limit`` [s], 0: none);
    ``native_soft`` / ``kernel`` not True or False; ``library`` not a path; the screening's
    (:func:`screen_settings`)."""
    bad = sorted(set(options) - set(_SETTINGS) - set(_OWN))
    if bad:
        raise ValueError(f"unknown DAQP setting(s) {bad}; DAQP's: {list(_SETTINGS)}, this "
                         f"backend's: {list(_OWN)}")
    for k in _SETTINGS:
        if k not in options:
            continue
        v = options[k]
        real = (not isinstance(v, bool | np.bool_) and isinstance(v, int | float | np.number)
                and math.isfinite(float(v)))
        if not real or v < 0:
            raise ValueError(f"DAQP option {k} must be a finite number >= 0, got {v!r}")
        if k in _COUNTS and (float(v) != int(v) or not _COUNTS[k] <= v <= _INT_MAX):
            raise ValueError(f"DAQP option {k} must be an integer in [{_COUNTS[k]}, "
                             f"{_INT_MAX}], got {v!r}")
    for k in ("native_soft", "kernel"):
        if k in options and not isinstance(options[k], bool | np.bool_):
            raise ValueError(f"DAQP option {k} must be True or False, got {options[k]!r}")
    lib = options.get("library")
    if lib is not None and not isinstance(lib, str | os.PathLike):
        raise ValueError(f"DAQP option library must be a path to the C build, got {lib!r}")
    screen_settings(options)


@functools.cache
def _wheel_checked() -> None:
    import importlib.metadata

    check_daqp_version(importlib.metadata.version("daqp"), "the daqp package")
# DAQP sense flags: in the working set, at its lower bound, soft, a soft row's slack held at 0
_ACTIVE, _LOWER, _SOFT, _SLACK_FIXED = 1, 2, 8, 32
_CLEAR_ACTIVE = np.int32(~(_ACTIVE | _LOWER))  # a sense without its working-set flags
_SETTINGS = ("iter_limit", "primal_tol", "dual_tol", "eps_prox", "cycle_tol", "time_limit",
             "zero_tol", "pivot_tol", "progress_tol", "refactor_tol")
# DAQP exit flags that are not "optimal" (1) / "soft optimal" (2)
_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
          -5: "nonconvex", -6: "overdetermined initial active set", -7: "time limit"}


class CDaqpModel:
    """``daqp.Model``'s calls (setup, soft_weights, settings, update, solve) on a DAQP shared
    library with the API of ``fmu_build/controller/c/daqp_model.c`` (``libdaqp_model.so``,
    :func:`fmu_build.controller.daqp_c.daqp_model_library`: DAQP compiled as in the C
    controller), through ctypes. The DaqpBackend option ``library`` (its path) selects it."""

    def __init__(self, library: str) -> None:
        import ctypes

        self._ct = ct = ctypes
        lib = ct.CDLL(str(library))
        dp, ip = ct.POINTER(ct.c_double), ct.POINTER(ct.c_int)
        lib.dm_setup.restype = ct.c_void_p
        lib.dm_setup.argtypes = [ct.c_int, ct.c_int, ct.c_int, dp, dp, dp, dp, dp, ip, ip]
        lib.dm_free.argtypes = [ct.c_void_p]
        lib.dm_soft_weights.argtypes = [ct.c_void_p, dp, dp]
        lib.dm_set.argtypes = [ct.c_void_p, ct.c_char_p, ct.c_double]
        lib.dm_get.argtypes = [ct.c_void_p, ct.c_char_p]
        lib.dm_get.restype = ct.c_double
        lib.dm_update.argtypes = [ct.c_void_p, dp, dp, ip]
        lib.dm_solve.argtypes = [ct.c_void_p, dp, dp, ip, dp, dp]
        lib.dm_rowwise_mu.argtypes = [ct.c_void_p]
        lib.dm_screen.argtypes = [ct.c_void_p, ip, ct.c_int]
        lib.dm_screen.restype = ct.c_int
        lib.dm_unscreen.argtypes = [ct.c_void_p, ip, ct.c_int]
        if hasattr(lib, "qk_solve"):  # the kernel (QpKernel), in the same library
            lib.qk_new.restype = ct.c_void_p
            lib.qk_new.argtypes = [ct.c_void_p, ip, ct.c_int, dp, ct.c_int,
                                   ct.POINTER(ct.c_void_p), ct.POINTER(ct.c_int64), ct.c_int,
                                   ct.c_void_p, ct.c_void_p, ip]
            lib.qk_free.argtypes = [ct.c_void_p]
            lib.qk_solve.argtypes = [ct.c_void_p, ct.c_int, ct.c_double]
            lib.qk_solve.restype = ct.c_int
            lib.qk_set_nod.argtypes = [ct.c_void_p, ct.c_int]
            lib.qk_set_nod.restype = ct.c_int
        self._lib, self._h = lib, None
        self._iter, self._fval, self._time = ct.c_int(), ct.c_double(), ct.c_double()

    def _p(self, a: np.ndarray, kind: str = "d"):  # type: ignore[no-untyped-def]
        ct = self._ct
        return a.ctypes.data_as(ct.POINTER(ct.c_double if kind == "d" else ct.c_int))

    def setup(self, H, f, A, bupper, blower, sense) -> int:  # type: ignore[no-untyped-def]
        d = [np.ascontiguousarray(x, dtype=float) for x in (H, f, A, bupper, blower)]
        s = np.ascontiguousarray(sense, dtype=np.int32)
        n, m = d[1].size, d[3].size
        if d[0].shape != (n, n):
            raise ValueError(f"H must be ({n}, {n}) for f of size {n}, got {d[0].shape}")
        if d[2].ndim != 2 or d[2].shape[1] != n:
            raise ValueError(f"A must have {n} columns, got shape {d[2].shape}")
        if not (d[4].size == s.size == m):
            raise ValueError(f"bupper, blower, sense must have one size, got {m}, "
                             f"{d[4].size}, {s.size}")
        if m - d[2].shape[0] < 0:
            raise ValueError(f"A has {d[2].shape[0]} rows, more than the {m} bounds")
        flag = self._ct.c_int()
        self._n, self._m = n, m
        self._h = self._lib.dm_setup(n, m, m - d[2].shape[0], *(self._p(x) for x in d),
                                     self._p(s, "i"), self._ct.byref(flag))
        if not self._h:
            raise SetupRefusedError(f"DAQP (C build) refused the problem: flag {flag.value}")
        self._x, self._lam = np.zeros(n), np.zeros(m)
        return int(flag.value)

    def soft_weights(self, rho_u: np.ndarray, w_u: np.ndarray) -> None:
        r = np.ascontiguousarray(rho_u, dtype=float)
        w = np.ascontiguousarray(w_u, dtype=float)
        self._lib.dm_soft_weights(self._h, self._p(r), self._p(w))

    @property
    def settings(self) -> dict:
        """The settings this class handles, read from the DAQP workspace itself."""
        out = {}
        for k in _SETTINGS:
            v = float(self._lib.dm_get(self._h, k.encode()))
            out[k] = int(v) if k in ("iter_limit", "cycle_tol") else v
        return out

    @settings.setter
    def settings(self, st: dict) -> None:
        for k, v in st.items():
            if self._lib.dm_set(self._h, k.encode(), float(v)) < 0:
                raise ValueError(f"DAQP (C build): setting {k!r} not handled")

    def get(self, name: str) -> float:
        """One DAQP setting from the workspace."""
        return float(self._lib.dm_get(self._h, name.encode()))

    def rowwise_mu(self) -> None:
        """DAQP's scan forms M_i u for the rows it scans only (its M u buffer set aside)."""
        self._lib.dm_rowwise_mu(self._h)

    def screen(self, rows: np.ndarray) -> np.ndarray:
        """Mark ``rows`` (int32, constraint indices) DAQP_IMMUTABLE but those in the working
        set the next solve starts from; the marked ones."""
        r = np.array(rows, dtype=np.int32)
        return r[: self._lib.dm_screen(self._h, self._p(r, "i"), int(r.size))]

    def unscreen(self, rows: np.ndarray) -> None:
        r = np.ascontiguousarray(rows, dtype=np.int32)
        self._lib.dm_unscreen(self._h, self._p(r, "i"), int(r.size))

    def update(self, f: np.ndarray, bupper: np.ndarray,
               sense: np.ndarray | None = None) -> None:
        fa = np.ascontiguousarray(f, dtype=float)
        ba = np.ascontiguousarray(bupper, dtype=float)
        sa = None if sense is None else np.ascontiguousarray(sense, dtype=np.int32)
        self._lib.dm_update(self._h, self._p(fa), self._p(ba),
                            None if sa is None else self._p(sa, "i"))

    def solve(self):  # type: ignore[no-untyped-def]
        ct = self._ct
        flag = self._lib.dm_solve(self._h, self._p(self._x), self._p(self._lam),
                                  ct.byref(self._iter), ct.byref(self._fval),
                                  ct.byref(self._time))
        info = {"lam": self._lam.copy(), "iterations": self._iter.value,
                "solve_time": self._time.value}
        return self._x.copy(), self._fval.value, flag, info

    def __del__(self) -> None:
        if getattr(self, "_h", None):
            self._lib.dm_free(self._h)
            self._h = None


class DaqpBackend:
    name = "daqp"

    def __init__(self, form: Formulation, options: dict | None = None,
                 time_limit: float | None = None, iter_limit: int | None = None) -> None:
        import daqp

        _wheel_checked()
        opts = dict(options or {})
        check_options(opts)
        native = bool(opts.pop("native_soft", True))
        library = opts.pop("library", None)  # a DAQP build of our own (CDaqpModel)
        kernel = opts.pop("kernel", False)  # one compiled call per solve (QpKernel)
        if kernel and not library:
            raise ValueError("DAQP option kernel needs the option library (the C build of "
                             "DAQP: fmu_build.controller.daqp_c.daqp_model_library()); the "
                             "kernel runs on that build only")
        self._screen_keep, self._screen_slack = screen_settings(opts)
        opts.pop("screen_keep", None)
        opts.pop("screen_slack", None)
        if time_limit is not None:
            opts.setdefault("time_limit", float(time_limit))
        if iter_limit is not None:
            opts.setdefault("iter_limit", int(iter_limit))
        opts.setdefault("pivot_tol", PIVOT_TOL)
        self._daqp, self._opts, self.form = daqp, opts, form
        self._library = library
        cd = form.cd
        nv, nt, nx = cd.nv, cd.nt, form.nx
        nr = form.nrows
        ns = 0 if (native or not form.soft) else nr  # explicit row slacks
        self._nx, self._ns = nx, ns
        nxs = nx + ns
        H = np.zeros((nxs, nxs))
        H[:nx, :nx] = form.H
        H[nv:nv + nt, nv:nv + nt] += 2.01e-6 * np.eye(nt)
        H[nx:, nx:] = 2.0 * form.row_quad * np.eye(ns)
        self.H = np.ascontiguousarray(H)
        A = np.zeros((form.b.size, nxs))
        A[:, :nx] = form.A_qp
        A[:nr, nx:] = -np.eye(nr)[:, :ns]
        self.A = np.ascontiguousarray(A)
        self.f = np.concatenate([form.f, np.full(ns, form.row_lin)])
        mr = self.A.shape[0]
        self.bup = np.concatenate([np.full(nxs, _INF), np.zeros(mr)])
        self.blo = np.concatenate([np.full(nxs, -_INF), np.full(mr, -_INF)])
        self.blo[nv + nt: nxs] = 0.0  # slacks >= 0 (simple bounds)
        self.sense = np.zeros(nxs + mr, dtype=np.int32)
        self._soft = form.soft and native
        self._soft_w: np.ndarray | None = None
        if self._soft:
            env = slice(nxs, nxs + nr)
            self.sense[env] = _SOFT
            self._rho = np.full(nxs + mr, 1e-6)  # DAQP's default rho_soft (rows not soft)
            self._w = np.zeros(nxs + mr)
            q = form.row_quad
            self._rho[env] = 1.0 / (2.0 * q) if q > 0 else 1e12
            self._w[env] = form.row_lin
        # the soft rows with a weight (active_set's slack state), once per design
        self._soft_w = (self.sense & _SOFT != 0) if self._soft else None
        self._b_rows = self.bup[nxs:]
        self.model = None
        self._restart = False  # set up, the next solve starts from the base working set
        self.solver_time = math.nan
        self._lam: np.ndarray | None = None  # duals of the last solve (its working set)
        self._start: np.ndarray | None = None  # a working set to start the next solve from
        self._start_x: np.ndarray | None = None  # the variables it was the optimum of
        self._x_last: np.ndarray | None = None  # the variables of the last solve
        self._warm = False  # the last solve started from a working set other than the base one
        self._flag = 0  # DAQP's exit flag of the last solve
        self._screens = False  # the model flags rows in place (CDaqpModel) and keep > 0
        self.screened = 0  # rows left out of the last solve at its end (tests)
        self.screen_solves = 0  # DAQP solves of the last solve() (1 + re-solves)
        # the kernel (GCMPC._solve_on uses it once the model is set up); explicit row slacks:
        # the Python path
        self.kernel: QpKernel | None = QpKernel() if kernel and not ns else None

    def reset(self) -> None:
        """Forget the warm active set; a set-up model stays (its factorization depends on the
        design only) and its next solve starts from the base working set, as a new one."""
        self._lam = self._start = self._start_x = self._x_last = None
        self._restart = self.model is not None

    def cold_restart(self) -> bool:
        """After a warm-started solve that cycled (exit flag -2) or hit the iteration limit
        (-4): start the next solve from the base working set, as after :meth:`reset` (the
        caller solves the same problem again), and return True; otherwise change nothing and
        return False (a cold solve, an infeasible problem, the time limit, a success)."""
        if not (self._warm and self._flag in (-2, -4)) or self.model is None:
            return False
        self._start = self._start_x = None
        self._restart = True
        return True

    def cut_time_limit(self, seconds: float | None) -> None:
        """The next solves' time limit [s]: the configured one cut to ``seconds`` (> 0), or
        the configured one again (None). For a solve that must end before a step's deadline
        (``GCMPC.solve``'s ``solvers_end``); DAQP reads its clock every 32 iterations."""
        base = self._opts.get("time_limit", 0.0) or math.inf  # DAQP: 0 is no limit
        lim = as_daqp(cut_limit(base, seconds))
        if self.model is None:  # the set-up the first solve would do (the same solves follow)
            self._setup()
        if lim != self._time_limit:
            self.model.settings = {"time_limit": lim}
            self._time_limit = lim

    def prepare(self) -> None:
        """Set the DAQP model up now (otherwise on the first solve): the same solves follow."""
        if self.model is None:
            self._setup()

    def active_set(self) -> np.ndarray | None:
        """The sense flags of the last solve's working set (None before a successful solve)."""
        if self._lam is None:
            return None
        lam = self._lam
        # the flags as bytes OR-ed into a copy of the sense (fewer numpy calls than boolean
        # indexing; the same flags): a positive multiplier ACTIVE, a negative ACTIVE | LOWER,
        # NaN and +-0 none
        pos = np.greater(lam, 0.0)
        neg = np.less(lam, 0.0)
        f = np.multiply(neg.view(np.uint8), _ACTIVE | _LOWER)
        f |= pos.view(np.uint8)
        if self._soft_w is not None:  # a soft row whose |multiplier| is within its weight
            pos |= neg  # lam != 0 (NaN excluded: |NaN| <= w is False anyway)
            fixed = np.less_equal(np.abs(lam), self._w, out=neg)
            fixed &= pos
            fixed &= self._soft_w
            f |= np.left_shift(fixed.view(np.uint8), _SLACK_FIXED.bit_length() - 1)  # no slack
        return np.bitwise_or(self.sense, f)

    @property
    def last_x(self) -> np.ndarray | None:
        """The variables of the last successful solve (None otherwise)."""
        return self._x_last

    def warm_start(self, sense: np.ndarray | None, x: np.ndarray | None = None) -> None:
        """Start the next solve from ``sense`` (another design's :meth:`active_set`; ignored
        when None or of another size). With ``x``, that design's :attr:`last_x`: in each
        1-norm epigraph block with a row in ``sense``, the row of this problem that is largest
        at ``x`` (this step's right-hand sides) takes the block's place (:meth:`_epigraph_rows`)."""
        if sense is not None and sense.shape == self.sense.shape:
            self._start = sense
            self._start_x = x if x is not None and x.shape == (self._nx,) else None

    def _epigraph_rows(self, start: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``start`` with each 1-norm epigraph block (the 2^q sign rows sigma' y_a <= t_a of one
        t_a) that has a row in the working set reduced to the one row with the largest value
        sigma' (Yw w + Yx x0) - t_a at ``x`` (the first of equal ones): the sign pattern of
        y_a under this design's data, where the other design's pattern may differ."""
        form = self.form
        nt, nsig = form.cd.nt, form.nsig
        if not (nt and nsig) or self._ns:
            return start
        r0, nxs = form.nrows, self.A.shape[1]
        res = (self.A[r0:r0 + nsig, :] @ x - form.b_sig).reshape(nt, nsig // nt)
        out = start.copy()
        blk = out[nxs + r0:nxs + r0 + nsig].reshape(nt, nsig // nt)  # a view into out
        on = (blk & _ACTIVE).any(axis=1)
        # every block's reduced rows at once (its flags cleared, its largest row active), then
        # written over the blocks with a row in the set only: fewer numpy calls than masking
        # the blocks first (a design switch's step; the same flags)
        new = blk & _CLEAR_ACTIVE
        new[np.arange(nt), res.argmax(axis=1)] |= _ACTIVE
        np.copyto(blk, new, where=on[:, None])
        return out

    def _screen_rows(self, ref: np.ndarray) -> np.ndarray:
        """The rows to leave out at the reference point ``ref`` (constraint indices, int32):
        the envelope rows with A_i ref - b_i < -screen_slack, and in each epigraph block the
        rows after its screen_keep largest (descending, the first of equal ones first)."""
        form = self.form
        nr, nsig, nt, nxs = form.nrows, form.nsig, form.cd.nt, self.A.shape[1]
        na = nr + nsig
        v = self.A[:na] @ ref - self._b_rows[:na]
        out = [np.flatnonzero(v[:nr] < -self._screen_slack)]
        if nt and nsig and self._screen_keep < nsig // nt:
            nsg = nsig // nt
            order = np.argsort(-v[nr:na].reshape(nt, nsg), axis=1, kind="stable")
            out.append((order[:, self._screen_keep:] + (nr + nsg * np.arange(nt))[:, None])
                       .ravel())
        return (np.concatenate(out) + nxs).astype(np.int32)

    def _check_screened(self, scr, x, flag, info):  # type: ignore[no-untyped-def]
        """The a-posteriori check of a solve with the rows ``scr`` left out (``x, flag, info``
        its answer): while DAQP is optimal and a left-out row is violated at x beyond DAQP's
        primal tolerance, let those rows in and solve again from DAQP's working set (what is
        left of the one iteration limit); clear the remaining marks. The last answer, with the
        iterations and solve times of all solves."""
        m = self.model
        na = self.form.nrows + self.form.nsig
        rows = scr - self.A.shape[1]  # rows of A (the screened rows are envelope / epigraph rows)
        it, t = int(info.get("iterations", 0)), float(info.get("solve_time", 0.0))
        limit = tlim = None
        while flag in (1, 2) and all_finite(x):
            viol = (self.A[:na] @ x - self._b_rows[:na])[rows] > self._primal_tol
            if not viol.any():
                break
            m.unscreen(scr[viol])
            scr, rows = scr[~viol], rows[~viol]
            if limit is None:
                limit, tlim = int(m.get("iter_limit")), float(m.get("time_limit"))
            # what is left of the one iteration limit (DAQP: while iter < iter_limit) and of
            # the one time limit [s] (0: none; at least TIME_LIMIT_FLOOR, as a cut limit)
            st = {"iter_limit": max(limit - it, 1)}
            if tlim > 0.0:
                st["time_limit"] = max(tlim - t, TIME_LIMIT_FLOOR)
            m.settings = st
            x, _fval, flag, info = m.solve()
            it += int(info.get("iterations", 0))
            t += float(info.get("solve_time", 0.0))
            self.screen_solves += 1
        if limit is not None:
            m.settings = {"iter_limit": limit, "time_limit": tlim}
        m.unscreen(scr)
        self.screened = int(scr.size)
        info = dict(info, iterations=it, solve_time=t)
        return x, flag, info

    def _setup(self) -> None:
        """The model from the base working set; the first solve passes its working set (the
        base one or a handed-over one) once the soft weights are in (DAQP reads them to start
        a soft row in its slack state), so that solve is the same whenever the set-up ran."""
        m = CDaqpModel(self._library) if self._library else self._daqp.Model()
        self.f[: self._nx] = self.form.f
        res = m.setup(self.H, self.f, self.A, self.bup, self.blo, self.sense)
        flag = res[0] if isinstance(res, tuple) else res  # the wheel: (flag, time); C: flag
        if flag is not None and flag < 0:  # the wheel returns a refusal; the C build raises it
            raise SetupRefusedError(f"DAQP refused the problem: flag {flag}")
        if self._soft:
            m.soft_weights(rho_u=self._rho, w_u=self._w)
        if self._opts:
            st = m.settings
            st.update(self._opts)
            m.settings = st
        self.model = m
        self._screens = self._screen_keep > 0 and isinstance(m, CDaqpModel)
        if self._screens:
            m.rowwise_mu()
            self._primal_tol = m.get("primal_tol")
        self._time_limit = self._opts.get("time_limit", 0.0)  # in the model now
        self._restart = True

    def solve(self) -> PathResult:
        form = self.form
        self._flag = 0
        self._b_rows[:] = form.b
        f = form.f
        if self._ns:
            self.f[: self._nx] = f
            f = self.f
        if self.model is None:
            self._setup()
        self._warm = self._start is not None or not self._restart
        ref = None  # the screening's reference point
        if self._screens:
            if self._start is not None:
                if self._start_x is not None and all_finite(self._start_x):
                    ref = self._start_x
            elif not self._restart and self._x_last is not None and all_finite(self._x_last):
                ref = self._x_last
        if self._start is not None or self._restart:
            start = self._start if self._start is not None else self.sense
            if self._start is not None and self._start_x is not None:
                start = self._epigraph_rows(start, self._start_x)
            self._start_x = None
            self.model.update(f=f, bupper=self.bup, sense=start)
            self._start = None
            self._restart = False
        else:
            self.model.update(f=f, bupper=self.bup)
        scr = self.model.screen(self._screen_rows(ref)) if ref is not None else None
        x, _fval, flag, info = self.model.solve()
        self.screened, self.screen_solves = 0, 1
        if scr is not None and scr.size:
            x, flag, info = self._check_screened(scr, x, flag, info)
        self._flag = int(flag)
        self._lam = info.get("lam") if flag in (1, 2) else None
        self._x_last = x if flag in (1, 2) else None
        self.solver_time = float(info.get("solve_time", math.nan))
        it = int(info.get("iterations", 0))
        if flag not in (1, 2) or x is None or not all_finite(x):
            word = _FLAGS.get(int(flag), "failed")
            res = PathResult(status="infeasible" if flag == -1 else "failed",
                             raw_status=f"daqp exitflag {flag} ({word})", iterations=it)
            res.limit = word if flag in (-4, -7) else ""
            return res
        res = form.solved(x, PathResult(status="solved", raw_status=f"daqp exitflag {flag}",
                                        iterations=it), self._nx if self._ns else None)
        # the native slacks are the rows' excess at the solution (the caller computes them)
        res.native_soft = not self._ns and form.soft
        return res

    # ------------------------------------------------------------------ the kernel
    def kernel_solve(self, x0: np.ndarray, om: np.ndarray, up: np.ndarray | None,
                     dm: np.ndarray | None, lim: float | None) -> int:
        """:meth:`Formulation.update_loaded` and :meth:`solve` (and ``GCMPC._finish``'s numbers)
        in one call of the kernel (registered: :meth:`QpKernel.register`; the model set up):
        the input vector written, the working set to start from (the handed-over one, with
        its epigraph rows at the handed-over x, or the base one after a set-up, reset or cold
        restart, else DAQP's own), the screening's reference point (the handed-over x, else
        the last solution) chosen as :meth:`solve` does; ``lim``: return QK_SCREENED when the
        smallest envelope bound is below -lim (``GCMPC.settings.screen``). Its code; unless
        QK_NOT_FINITE / QK_SCREENED this backend's state is that of :meth:`solve` after the
        same solve, and the kernel's ``x`` (a new array), ``io`` and ``sc`` hold the answer."""
        k = self.kernel
        py = k.py
        if py is None:  # ctypes' call: the input vector's parts written here
            k.z_x[...] = x0
            k.z_om[...] = om
            k.z_u[...] = 0.0 if up is None else up
            k.z_d[...] = 0.0 if dm is None else dm
        flags = 0  # (QK_HAS_U / QK_HAS_DM: set by the call from up / dm)
        if self._start is not None or self._restart:
            return self._kernel_from_start(k, flags, x0, om, up, dm, lim)
        if self._x_last is not None and self._screens:
            if self._x_last is k.x_out:  # the kernel's last x: its product is kept
                flags = QK_REF_LAST
            else:
                k.ref[...] = self._x_last
                flags = QK_REF
        if py is not None:
            code = py(k.iplan, flags, 0.0, x0, om, up, dm) if lim is None else \
                py(k.iplan, flags | QK_SCREEN_CHECK, lim, x0, om, up, dm)
        else:
            code = self._kernel_call(k, flags, up, dm, lim)
        if code in (QK_NOT_FINITE, QK_SCREENED):  # nothing else changed
            return code
        self._warm = True  # (from DAQP's own working set)
        # _kernel_result's body, inlined on this path (the step's usual solve): the call cost
        # 2.85-2.86 -> 2.89-2.91 x of DAQP's own time (perf controller -- --kernel, paired)
        io = k.io_out = k.io.tolist()
        flag = self._flag = io[0]
        if flag == 1 or flag == 2:
            self._x_last = k.x_out = k.x.copy()
            self._lam = k.lam
        else:
            k.x_out = self._lam = self._x_last = None
        sc = k.sc_out = k.sc.tolist()
        self.solver_time = sc[4]
        self.screened = io[2]
        self.screen_solves = io[3]
        return code

    @staticmethod
    def _kernel_call(k: QpKernel, flags: int, up: np.ndarray | None, dm: np.ndarray | None,
                     lim: float | None) -> int:
        """qk_solve through ctypes (the input vector written)."""
        if up is not None:
            flags |= QK_HAS_U
        if dm is not None:
            flags |= QK_HAS_DM
        if lim is None:
            return k.call(k.cplan, flags, k.c_zero)
        return k.call(k.cplan, flags | QK_SCREEN_CHECK, k.c_lim(lim))

    def _kernel_from_start(self, k: QpKernel, flags: int, x0: np.ndarray, om: np.ndarray,
                           up: np.ndarray | None, dm: np.ndarray | None,
                           lim: float | None) -> int:
        """:meth:`kernel_solve` from a working set (the handed-over one, with its epigraph rows
        at the handed-over x, or the base one after a set-up, reset or cold restart)."""
        start, sx = self._start, self._start_x
        k.start[...] = self.sense if start is None else start
        flags |= QK_SENSE
        if sx is not None and start is not None:  # (a hand-over with its x)
            k.start_x[...] = sx
            flags |= QK_EPIGRAPH
            if self._screens:
                flags |= QK_REF | QK_REF_STARTX
        if k.py is not None:
            code = k.py(k.iplan, flags if lim is None else flags | QK_SCREEN_CHECK,
                        0.0 if lim is None else lim, x0, om, up, dm)
        else:
            code = self._kernel_call(k, flags, up, dm, lim)
        if code in (QK_NOT_FINITE, QK_SCREENED):
            return code
        self._warm = start is not None
        self._start = self._start_x = None
        self._restart = False
        return self._kernel_result(k, code)

    def _kernel_result(self, k: QpKernel, code: int) -> int:
        """The backend's state after the kernel's solve (that of :meth:`solve`)."""
        io = k.io_out = k.io.tolist()
        flag = self._flag = io[0]
        if flag == 1 or flag == 2:
            self._x_last = k.x_out = k.x.copy()
            self._lam = k.lam
        else:
            k.x_out = self._lam = self._x_last = None
        sc = k.sc_out = k.sc.tolist()
        self.solver_time = sc[4]
        self.screened = io[2]
        self.screen_solves = io[3]
        return code

    def kernel_failure(self) -> PathResult:
        """The PathResult :meth:`solve` returns after the kernel's QK_FAILED solve."""
        flag, it = self._flag, self.kernel.io_out[1]
        word = _FLAGS.get(flag, "failed")
        res = PathResult(status="infeasible" if flag == -1 else "failed",
                         raw_status=f"daqp exitflag {flag} ({word})", iterations=it)
        res.limit = word if flag in (-4, -7) else ""
        return res


# qp_kernel.c's codes and flags
QK_OK, QK_NOT_FINITE, QK_SCREENED, QK_FAILED, QK_CHECK_ROWS, QK_CHECK_RATE = range(6)
QK_HAS_U, QK_HAS_DM, QK_SENSE, QK_EPIGRAPH, QK_REF, QK_REF_STARTX, QK_SCREEN_CHECK, \
    QK_REF_LAST = 1, 2, 4, 8, 16, 32, 64, 128
# the plan's arrays in qp_kernel.c's order (P_*)
_PLAN = ("Z", "z", "zb", "b", "f", "Post", "xz", "post", "margin_cost", "P0", "A", "bup",
         "rows_i", "rs", "tn", "x", "lam", "phi", "s", "u", "start", "start_x", "ref", "sc",
         "io")


@functools.cache
def numpy_blas() -> tuple[int | None, int | None]:
    """The addresses of the cblas_dgemv / cblas_ddot that numpy's products call (its bundled
    scipy-openblas, 64-bit integers), or (None, None) where they are not found (the kernel then
    forms its products in plain loops: the same values up to the last bits)."""
    import ctypes
    import glob
    import os

    here = os.path.dirname(np.__file__)
    for path in sorted(glob.glob(os.path.join(here, os.pardir, "numpy.libs",
                                              "libscipy_openblas64_*.so"))):
        try:
            lib = ctypes.CDLL(path)
            gemv, dot = lib.scipy_cblas_dgemv64_, lib.scipy_cblas_ddot64_
        except (OSError, AttributeError):
            continue
        return (ctypes.cast(gemv, ctypes.c_void_p).value,
                ctypes.cast(dot, ctypes.c_void_p).value)
    return None, None


@functools.cache
def _kernel_module(path: str):  # type: ignore[no-untyped-def]
    """``solve`` of the module ``_qp_kernel`` in the library ``path`` (qp_kernel.c compiled
    with QK_PYTHON: ``fmu_build.controller.daqp_c``), or None where it is not there."""
    import importlib.machinery
    import importlib.util

    try:
        loader = importlib.machinery.ExtensionFileLoader("_qp_kernel", path)
        spec = importlib.util.spec_from_file_location("_qp_kernel", path, loader=loader)
        assert spec is not None
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
    except (ImportError, OSError, AssertionError):
        return None
    return mod.solve


class QpKernel:
    """The plan of ``qp_kernel.c`` for one design (:meth:`DaqpBackend.kernel_solve`): the
    pointers to its arrays (kept alive here), the output buffers, the views of the input
    vector."""

    def __init__(self) -> None:
        self.plan = None
        self.Z = None  # the input map the plan was registered for (a new one: register again)
        self.x_out: np.ndarray | None = None  # the last solve's variables (a new array)
        self.io_out: list[int] = []  # the last solve's io, as Python ints
        self.sc_out: list[float] = []  # and its sc, as Python floats
        self._keep: list = []
        self.registrations = 0  # plans registered (GCMPC.prepare registers one before a run)

    def register(self, mpc, b: DaqpBackend) -> None:  # type: ignore[no-untyped-def]
        """Register ``b``'s design (of the GCMPC ``mpc``; its model set up, its input map
        built); ValueError if the C library refuses a size."""
        import ctypes as ct

        form, cd, model = b.form, mpc.cd, b.model
        assert isinstance(model, CDaqpModel) and model._h
        n, m, no = cd.n, cd.m, form.n_o
        nx, mt = b.A.shape[1], b.sense.size
        nod = mpc.design.o.size
        # u, phi and the slacks in one block (one copy per solve: _KernelSolution's views)
        ups = np.zeros(m + cd.N + form.nrows)
        out = {"x": np.zeros(nx), "lam": np.zeros(mt), "phi": ups[m:m + cd.N],
               "s": ups[m + cd.N:], "u": ups[:m],
               "start": np.zeros(mt, dtype=np.int32), "start_x": np.zeros(nx),
               "ref": np.zeros(nx), "sc": np.zeros(8), "io": np.zeros(8, dtype=np.int32)}
        z = form._z
        arrays = {
            "Z": form.Z, "z": z, "zb": form._zb, "b": form.b, "f": form.f, "Post": form.Post,
            "xz": form._xz, "post": form._post, "margin_cost": mpc._margin_cost,
            "P0": np.ascontiguousarray(mpc._P0, dtype=float), "A": b.A, "bup": b.bup,
            "rows_i": np.ascontiguousarray(cd.rows_i, dtype=np.int32), "rs": cd.rs,
            "tn": form.tn, **out}
        for name, a in arrays.items():
            want = np.int32 if name in ("rows_i", "start", "io") else np.float64
            if a.dtype != want or not a.flags.c_contiguous:
                raise ValueError(f"kernel plan: {name} must be C-contiguous {want.__name__}")
        keep = [arrays[k] for k in _PLAN]
        iv = np.array([n, m, cd.N, form.q, cd.nv, cd.nt, form.nx, form.nsd, form.nrows,
                       form.nsig, form.ndu, no, int(form.soft), int(b._screens),
                       b._screen_keep], dtype=np.int32)
        dv = np.array([mpc.settings.feas_tol, form.du_weight, O_CLIP, b._screen_slack,
                       getattr(b, "_primal_tol", 0.0), TIME_LIMIT_FLOOR, form.tn0])
        pv = (ct.c_void_p * len(keep))(*(a.ctypes.data for a in keep))
        psz = (ct.c_int64 * len(keep))(*(a.size for a in keep))
        gemv, dot = numpy_blas()
        lib, err = model._lib, ct.c_int()
        h = lib.qk_new(model._h, iv.ctypes.data_as(ct.POINTER(ct.c_int)), iv.size,
                       dv.ctypes.data_as(ct.POINTER(ct.c_double)), dv.size, pv, psz, len(keep),
                       gemv, dot, ct.byref(err))
        if not h:
            e = -err.value - 1
            what = _PLAN[e] if 0 <= e < len(_PLAN) else f"code {err.value}"
            raise ValueError(f"kernel plan refused by the C library: {what}")
        if lib.qk_set_nod(h, nod) != 0:  # (before the old plan is let go: it stays whole)
            lib.qk_free(h)
            raise ValueError("kernel plan refused by the C library: o's size")
        self.close()
        self._lib, self.plan, self.Z = lib, h, form.Z
        for name, a in out.items():  # the plan's output and input buffers
            setattr(self, name, a)
        self.x_out = None  # (the new plan has no last solution)
        self.z_x, self.z_om = z[:n], z[n:n + nod]  # the input vector's parts, as load's
        self.z_u, self.z_d = z[n + no:n + no + m], z[n + no + m:n + no + 2 * m]
        z[n + nod:n + no] = cd.o_extra  # (constant; what load writes there)
        self.nv, self.nvt = cd.nv, cd.nv + cd.nt  # (the Solution's views of x)
        self.ups, self.m = ups, m  # (and of the block's copy: _KernelSolution's offsets)
        self.at = (m, m + cd.N, bool(form.soft), cd.nv, cd.nv + cd.nt)
        self.soft, self.plan_slack = bool(form.soft), form.nsd == 2
        self.solve = lib.qk_solve
        # the per-solve call: qk_solve without argtypes (their conversions cost ~0.15 us a
        # call), its plan a c_void_p and its double a c_double made once (the same call)
        call = lib["qk_solve"]  # (a function object of its own: no argtypes)
        call.restype = ct.c_int
        self.call, self.cplan, self.c_zero = call, ct.c_void_p(h), ct.c_double(0.0)
        self._c_lims: dict[float, object] = {}
        # the call with the input vector's writes, as a Python function of the same library
        # (where it was compiled with Python's headers), else ctypes' call after four writes
        self.py = _kernel_module(lib._name)
        self.iplan = int(h)
        self._keep = [keep, iv, dv, model]  # alive as long as the plan
        self.blas = gemv is not None
        self.registrations += 1

    def c_lim(self, lim: float):  # type: ignore[no-untyped-def]
        """``lim`` as a c_double (made once per value: GCMPCSettings.screen)."""
        c = self._c_lims.get(lim)
        if c is None:
            import ctypes as ct

            c = self._c_lims[lim] = ct.c_double(lim)
        return c

    def close(self) -> None:
        if self.plan:
            self._lib.qk_free(self.plan)
        self.plan = None
        self.Z = None
        self.iplan, self.cplan = 0, None  # (no handle to the freed plan is left)

    def __del__(self) -> None:
        if getattr(self, "plan", None):
            self.close()
