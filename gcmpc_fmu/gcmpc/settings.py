"""Settings of the online problem of a :class:`~gcmpc_fmu.gcmpc.GCMPC`, validated in one place.

The design (gains, margins) is not configured here: it is the :class:`~gcmpc_fmu.gcmpc.Design`
(``make_design``). These settings shape only the online problem built from a design and how it
is solved, so one design serves any of them (``GCMPC.from_design(design, settings)``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .backends import backend_names
from .normbound import QP_NORMS
from .system import GCMPCError

__all__ = ["TERMINALS", "GCMPCSettings"]

TERMINALS = ("none", "invariant", "invariant-box")  # the terminal constraint (field terminal)


def _real(v: object) -> bool:
    """A real number: not a bool (True is no weight), not a string (float("1e5") would be)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _weights(name: str, w: object) -> tuple[float, float]:
    # a string is no pair: "12" would be read letter by letter as (1.0, 2.0)
    pair = isinstance(w, tuple | list | np.ndarray) and len(w) == 2
    if not (pair and all(_real(x) for x in w)):  # type: ignore[union-attr]
        raise GCMPCError(f"{name} must be a pair of numbers (linear, quadratic), got {w!r}")
    lin, quad = (float(x) for x in w)  # type: ignore[union-attr]
    if not (math.isfinite(lin) and math.isfinite(quad) and lin >= 0 and quad >= 0):
        raise GCMPCError(f"{name} must be finite and >= 0, got {w!r}")
    return lin, quad


@dataclass(frozen=True)
class GCMPCSettings:
    """How the online problem is posed and solved.

    ``soft``: soft constraint rows (one slack per kept row and step, penalized by
    ``slack_weights`` = (linear, quadratic) in normalized row units; the first-input rate rows
    share one slack penalized by ``du_slack_weights``, default ``slack_weights``).
    ``backend``: the solver, a name of the backend registry (:mod:`.backends`): "clarabel"
    (the exact SOCP), "daqp" or "osqp" (the sound 1-norm QP). ``backup``: the backend that
    re-solves a step whose first solve failed (None: straight to the saturated feedback).
    ``du_weight``: weight of ||u_0 - u_prev||^2 (in the cost and the cost bound).
    ``du_horizon``: True (N - 1) or a number of steps h: the rate bound ``du_max`` also on the
    plan's nominal input changes of steps 1..h (planning rows, no margins).
    ``solver_options``: {backend name: {option: value}} passed to that backend's solver.
    ``feas_tol``: normalized tolerance of the a-posteriori feasibility check.
    ``time_limit`` [s] / ``iter_limit``: limits of every solve (None: the backend's defaults);
    a solve that hits one ends in the saturated fallback (status "fallback").
    ``screen`` (normalized row units, None: off): when the measured state violates a kept row
    by more than this at zero offsets (max of -b_env: far outside the envelope), the
    ``backup`` solves first (an active-set solver's work grows with the rows it must
    activate, an interior-point solver's does not).
    ``terminal``: "none" (no terminal constraint), "invariant" (x_N in the maximal robust
    positively invariant polytope of the design under its last gain, for ||D||_2 <= 1) or
    "invariant-box" (the same for the diagonal box |delta_i| <= 1, the vehicle's form); the
    set is computed when the online problem is set up and an empty one raises
    ``TerminalSetEmpty`` there (:mod:`.terminal`).
    ``terminal_du_max`` (scalar or one per input, None: off; with a terminal set): a
    rate-aware set in (x, u_prev) that also keeps |u - u_prev| <= terminal_du_max under the
    terminal law, its rows on (x_N, u_{N-1}), and robust rate rows (with margins) on the true
    inputs of steps 1..N-1: the shifted plan then keeps the next first-input rate bound
    whenever that solve's ``du_max`` >= terminal_du_max (:mod:`.terminal`, "Rate-aware set").
    ``qp_norm``: how the QP backends bound each disturbance cone ||y_k||_2 <= t_k by linear
    rows (:mod:`.normbound`): "1-norm" (the 2^q sign vectors, up to sqrt(q) x the norm) or
    "polygon" (for q = 2, 3: 8 / 26 directions, at most 1.082 / 1.128 x the norm); both
    sound, the SOCP backend is exact either way.
    """

    soft: bool = False
    backend: str = "clarabel"
    backup: str | None = None
    du_weight: float = 0.0
    slack_weights: tuple[float, float] = (1e5, 1e3)
    du_slack_weights: tuple[float, float] | None = None
    du_horizon: bool | int = False
    solver_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    feas_tol: float = 1e-6
    time_limit: float | None = None
    iter_limit: int | None = None
    screen: float | None = None
    terminal: str = "none"
    terminal_du_max: float | tuple[float, ...] | None = None
    qp_norm: str = "1-norm"

    def __post_init__(self) -> None:
        self._check_types()
        known = backend_names()
        if self.backend not in known:
            raise GCMPCError(f"backend must be one of {known}, got {self.backend!r}")
        if self.backup is not None and self.backup not in known:
            raise GCMPCError(f"backup must be None or one of {known}, got {self.backup!r}")
        if not (math.isfinite(self.du_weight) and self.du_weight >= 0):
            raise GCMPCError(f"du_weight must be a finite nonnegative number, got "
                             f"{self.du_weight}")
        object.__setattr__(self, "du_weight", float(self.du_weight))
        object.__setattr__(self, "slack_weights", _weights("slack_weights", self.slack_weights))
        dsw = self.slack_weights if self.du_slack_weights is None else self.du_slack_weights
        object.__setattr__(self, "du_slack_weights", _weights("du_slack_weights", dsw))
        dh = self.du_horizon
        if isinstance(dh, bool | np.bool_):
            object.__setattr__(self, "du_horizon", bool(dh))
        elif isinstance(dh, numbers.Integral) and dh >= 0:
            object.__setattr__(self, "du_horizon", int(dh))
        else:
            raise GCMPCError(f"du_horizon must be a bool or a number of steps >= 0, got {dh!r}")
        opts = dict(self.solver_options or {})
        bad = sorted(set(opts) - set(known))
        if bad:
            raise GCMPCError(f"solver_options for unknown backend(s) {bad}; known: {known}")
        object.__setattr__(self, "solver_options", {k: dict(v) for k, v in opts.items()})
        if not (math.isfinite(self.feas_tol) and self.feas_tol > 0):
            raise GCMPCError(f"feas_tol must be > 0, got {self.feas_tol!r}")
        if self.qp_norm not in QP_NORMS:
            raise GCMPCError(f"qp_norm must be one of {QP_NORMS}, got {self.qp_norm!r}")
        if self.terminal not in TERMINALS:
            raise GCMPCError(f"terminal must be one of {TERMINALS}, got {self.terminal!r}")
        if self.terminal_du_max is not None:
            v = self.terminal_du_max
            vals = list(v) if isinstance(v, tuple | list | np.ndarray) else [v]
            if not all(_real(x) for x in vals):  # "0.1" or True is no rate
                raise GCMPCError(f"terminal_du_max must be None, a number or numbers, got "
                                 f"{v!r}")
            tdu = tuple(float(x) for x in vals)
            if not tdu or not all(math.isfinite(x) and x >= 0 for x in tdu):
                raise GCMPCError(f"terminal_du_max must be finite and >= 0, got {tdu}")
            if self.terminal == "none":
                raise GCMPCError("terminal_du_max needs a terminal set (terminal='invariant' "
                                 "or 'invariant-box')")
            object.__setattr__(self, "terminal_du_max", tdu)
        if self.time_limit is not None and not (self.time_limit > 0
                                                and math.isfinite(self.time_limit)):
            raise GCMPCError(f"time_limit must be None or > 0 s, got {self.time_limit!r}")
        if self.screen is not None and not (self.screen > 0 and math.isfinite(self.screen)):
            raise GCMPCError(f"screen must be None or > 0, got {self.screen!r}")
        il = self.iter_limit
        if il is not None and not (isinstance(il, numbers.Integral)
                                   and not isinstance(il, bool | np.bool_) and il > 0):
            raise GCMPCError(f"iter_limit must be None or a positive integer, got "
                             f"{self.iter_limit!r}")
        if il is not None:
            object.__setattr__(self, "iter_limit", int(il))

    def _check_types(self) -> None:
        """Each field of the right type, by name (:class:`GCMPCError`): a settings file or a
        command line gives strings and numbers as typed, and ``bool("false")`` is True, so
        ``soft`` is a real bool and every number a real number (a bool is not one: True would be
        a 1 s time limit or one iteration); the ranges are checked in ``__post_init__``."""
        def bad(name: str, expected: str) -> GCMPCError:
            return GCMPCError(f"{name} must be {expected}, got {getattr(self, name)!r}")

        if not isinstance(self.soft, bool | np.bool_):
            raise bad("soft", "true or false")
        object.__setattr__(self, "soft", bool(self.soft))
        for name in ("backend", "terminal", "qp_norm"):
            if not isinstance(getattr(self, name), str):
                raise bad(name, "a string")
        if self.backup is not None and not isinstance(self.backup, str):
            raise bad("backup", "a string or None")
        for name in ("du_weight", "feas_tol"):
            if not _real(getattr(self, name)):
                raise bad(name, "a number")
        for name in ("time_limit", "screen"):
            v = getattr(self, name)
            if v is not None and not _real(v):
                raise bad(name, "a number or None")
        so = self.solver_options
        if so is not None and not (isinstance(so, Mapping) and all(
                isinstance(k, str) and isinstance(v, Mapping) for k, v in so.items())):
            raise bad("solver_options", "a table of tables (backend -> options)")

    @classmethod
    def of(cls, settings: GCMPCSettings | None = None, **overrides: Any) -> GCMPCSettings:
        """``settings`` (default: the defaults) with the given fields replaced; unknown
        keywords are an error naming them."""
        base = settings if settings is not None else cls()
        if not isinstance(base, GCMPCSettings):
            raise GCMPCError(f"settings must be GCMPCSettings, got {type(base).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise GCMPCError(f"unknown GCMPC setting(s) {bad}; known: {sorted(names)}")
        return dataclasses.replace(base, **overrides) if overrides else base

    def horizon_steps(self, N: int) -> int:
        """The planned steps 1..h bounded by ``du_max`` (``du_horizon`` for horizon N)."""
        h = N - 1 if self.du_horizon is True else int(self.du_horizon)
        return min(h, N - 1)

    def options_of(self, backend: str) -> dict[str, Any]:
        """The solver options of ``backend``."""
        return dict(self.solver_options.get(backend, {}))
