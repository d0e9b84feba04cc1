"""The GCMPC driver-assistance steering controller ("gcmpc") and its nominal baseline ("nominal").

Per control period (Ts = 20 ms), from the measured (vx, vy, r) [m/s, m/s, rad/s] and the
driver's road-wheel angle request delta_driver [rad] (ISO 8855, left positive):

1. below ``vx_min`` (default 3 m/s) the driver is passed through (status "passthrough-low-speed")
   and the reference state follows the measurement;
2. x0 = [vy_ref, r_ref, delta_driver, vy, r, 1], where (vy_ref, r_ref) is the driver-intent
   reference: the ZOH-discretized linear bicycle at the measured vx driven by delta_driver
   (internal state, zero after :meth:`GCMPCController.reset`, as the paper's x = [0,0,0,0,0,1]);
3. the design nearest to (vx, alpha_hat_r = atan((vy - b r)/vx)) is picked from the
   :class:`gcmpc_fmu.schedule.GainSchedule`; its constraint bounds are re-evaluated at the
   measured vx (``o`` per step). Near a cell boundary (within ``blend_vx`` / ``blend_alpha_deg``
   of it) the neighbouring designs are solved too and their force commands blended with
   weights continuous in (vx, alpha_r), which removes the command jump at a switch. The blend
   keeps the input bound (convex) but the state-constraint guarantee holds per design, not
   for the blend (a deviation from plain gain scheduling); status / slack / cost bound are
   the worst over the blended solves;
4. the soft-constrained GCMPC problem is solved (penalizing the change of the force command from
   the previous step); Fyf_des = (-K_0 x0 + v_0) s_F [N]; a failed solve uses the library's
   fallback (saturated -K_0 x0);
5. delta = atan((vy + a r)/vx) - F_bar_f^{-1}(Fyf_des), the inverse on the monotone branch
   |alpha_f| <= robust front peak slip (force clipped to |F_bar_f| there).

Road-wheel rate (``rate_fraction``, default 0.9, of the rack's limit
:func:`gcmpc_fmu.steering_limits.rate_limit` at the measured vx, the table the ECU's monitor
uses): with the previous command delta_p and h = rate Ts, the command must satisfy
|delta - delta_p| <= h, i.e. the front slip alpha_f = beta_f - delta (beta_f = atan((vy + a r)/vx)
at the current measurement) must lie in [beta_f - delta_p - h, beta_f - delta_p + h]. F_bar_f is
strictly decreasing on the monotone branch, so this is exactly a force interval
[F_lo, F_hi] = [F_bar(alpha_hi), F_bar(alpha_lo)] (a side beyond the branch end is open: the
inverse never commands a slip beyond it). The MPC gets the largest symmetric bound around the
previous force inside it, du_max = min(u_prev - F_lo, F_hi - u_prev) / s_F (u_prev first moved
into the interval if the state drifted out of it), through ``solve(..., u_prev=, du_max=)``;
the blend of such solutions keeps it (convex). These are secants of F_bar, not the local slope
(``C_bar_f * h`` in the notes): the slope is not sound near the peak, where F_bar flattens
(slope -> 0 at the peak, and a linearization overestimates the allowed force change toward it),
and C_bar_f is the midpoint of the stiffness bounds, not -dF_bar/dalpha. As a last guard the
angle is clamped to [delta_p - h, delta_p + h] (counted in :attr:`GCMPCController.rate_stats`;
it acts only when the MPC used its rate slack, fell back, or the previous force was outside the
interval), so the ECU's monitor (at the full limit) never binds. Design switches no longer jump:
every design sees the same rate bound.

Deadline (``DasSettings.deadline``, default 5 ms of the 20 ms cycle): every step answers within
it whatever the input (on the wall clock strictly; on the CPU clock as far as the iteration
limits bound the solvers' work, see ``docs/controller.md``). Measurements that are NaN,
infinite or outside the ``DasSettings`` ranges are rejected before any solver (status
"fallback", reason "invalid-measurement": the driver's request, or the previous command,
through the rate guard). Each solve has iteration limits and a time limit
(:meth:`DasSettings.library_settings`); a solve that fails or hits a limit is re-solved on the
backup backend only while the backup's share of the budget is left, and a step whose answer is
not in by the deadline uses the guaranteed-cost saturated feedback -K_0 x0 (status "fallback",
reason "deadline"). ``SteeringCommand.reason`` names why a step did not use an in-time
solution. The budget is measured on ``deadline_clock``: "cpu" (the thread's CPU time: a compute
budget, independent of the machine's load, so that simulation results are reproducible) or
"wall" (for a real-time ECU).

"nominal" runs the same code with the nominal tire (zero-width box): no uncertainty, no margins,
nominal peak slips and friction in the bounds.
"""

from __future__ import annotations

import bisect
import contextlib
import dataclasses
import math
import numbers
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu import status as vocabulary
from gcmpc_fmu import steering_limits
from gcmpc_fmu.actuator import SteeringActuator
from gcmpc_fmu.afi import reference_step
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement
from gcmpc_fmu.envelope import tracking_cost, yaw_rate_limit
from gcmpc_fmu.gcmpc import GCMPC, GCMPCSettings, Solution, backend_names
from gcmpc_fmu.gcmpc import REASONS as SOLVER_REASONS
from gcmpc_fmu.gcmpc.backend_daqp import check_options as check_daqp_options
from gcmpc_fmu.gcmpc.backends import SetupRefusedError
from gcmpc_fmu.gcmpc.settings import TERMINALS
from gcmpc_fmu.schedule import DesignSpec, GainSchedule, GridPoint, load_schedule
from gcmpc_fmu.terminal_sets import schedule_terminal_sets
from gcmpc_fmu.uncertain_tire import ZERO_BOX
from gcmpc_fmu.vehicle import VehicleParams

__all__ = ["REASONS", "STATUSES", "DasSettings", "GCMPCController", "design_spec", "make_gcmpc",
           "make_nominal"]

_S = vocabulary.SolverStatus
LOW_SPEED = vocabulary.name_of(_S.PASSTHROUGH_LOW_SPEED)
FALLBACK = vocabulary.name_of(_S.FALLBACK)
OPTIMAL = vocabulary.name_of(_S.OPTIMAL)
SOFT = vocabulary.name_of(_S.SOFT)
INFEASIBLE = vocabulary.name_of(_S.INFEASIBLE)
SOLVED = (OPTIMAL, SOFT)  # the statuses of a solver solution (a hold takes only these)
SOLVER_FAILED = "solver-failed"  # the library's reason of a solver that failed or refused
assert SOLVER_FAILED in SOLVER_REASONS
# DasSettings.switch_rule: "nearest" takes the scheduled design every step; "hold" keeps the
# previous step's design while the scheduled one's (hard) problem is infeasible and the
# previous one's is solved (status in SOLVED)
SWITCH_RULES = ("nearest", "hold")
# every status the DAS puts in a SteeringCommand (names of the DBC's vocabulary)
STATUSES: tuple[str, ...] = (*(vocabulary.name_of(s) for s in vocabulary.SEVERITY), LOW_SPEED)
# every reason a step did not use an in-time solver solution (SteeringCommand.reason)
DEADLINE, INVALID = "deadline", "invalid-measurement"
REASONS: tuple[str, ...] = (*SOLVER_REASONS, DEADLINE, INVALID)
_CLOCKS: dict[str, Callable[[], float]] = {"cpu": time.thread_time, "wall": time.perf_counter}
FRONT_ANGLE = ("mid-step", "start")  # DasSettings.front_angle
DEFAULT_VX_REFINE = 0.05  # "gcmpc" default DesignSpec.vx_refine on the default speed grid
# "gcmpc" default DesignSpec.rear_slip_steps with the refined grid: the rear-slip rows
# constrained at the prediction steps k < REAR_SLIP_STEPS = 11 (k = 1..10), free from k = 11 on,
# where their tube is as wide as the bound itself (measured at N = 15, docs/guarantee.md, "The
# rear-slip row horizon"); a horizon that ends before k = 11 keeps every rear-slip row (measured
# at N = 7: the margins 0.35-0.43 of the bound where slack is used, docs/controller_fmu.md,
# "The prediction horizon")
REAR_SLIP_STEPS = 11


def default_rear_slip_steps(horizon: int) -> int | None:
    """The default ``DesignSpec.rear_slip_steps`` of a horizon: REAR_SLIP_STEPS (11: the
    rear-slip rows at k = 1..10) when the horizon reaches past it, else None (every step)."""
    return REAR_SLIP_STEPS if horizon > REAR_SLIP_STEPS else None


_SPEC_FIELDS = {f.name for f in fields(DesignSpec)}


def is_setup_refusal(exc: BaseException) -> bool:
    """True for the exception with which a solver refuses a design's set-up
    (:class:`gcmpc_fmu.gcmpc.backends.SetupRefusedError`: a property of the problem's data), as
    opposed to an error of the code or the configuration, which propagates.

    DAQP refuses there: its set-up (``setup_daqp``: the factorization of H, the bounds) fails
    for data such as a row with blower > bupper; the C build's model (``CDaqpModel``) and the
    daqp wheel (whose ``Model.setup`` returns the negative flag) both end in SetupRefusedError.
    Every other exception is not a refusal: a RuntimeError of the DAQP version check, a
    TypeError, Clarabel's constructor errors ("Bad input data", "Invalid settings": structural,
    raised when the design's problem is built)."""
    return isinstance(exc, SetupRefusedError)


class _StepModel:
    """What one step takes from one grid point's design model
    (:meth:`GCMPCController._step_model`): the front slip's reference beta_f [rad] under the
    planned force u [scaled] (:meth:`beta_of`: the mid-step prediction atan((c0 + c1 u) / vx)
    for ``front_angle="mid-step"``, the measured ``beta_f`` for "start", ``c1`` None), the
    design's nominal next (vy, r) without the force (``F3x``, ``F4x``: rows 3 and 4 of F x0)
    and their force gains (``G3``, ``G4``, mid-step only: :meth:`beta_at` reuses them for the
    end-of-step slip), and the rate bound's force interval (``u_ref``, ``du_max`` [scaled],
    None without a rate limit) given to that design's solve; ``empty``: that interval was
    empty (counted in ``rate_stats["empty"]`` for the model the step uses).

    A slotted class, not a closure and a dataclass: it is made on every step, and the rate
    bound's fixed point reads its coefficients directly (:meth:`GCMPCController._end_force`)."""

    __slots__ = ("F3x", "F4x", "G3", "G4", "beta_f", "c0", "c1", "du_max", "empty", "u_ref",
                 "vx", "x3", "x4")

    def __init__(self, beta_f: float, vx: float) -> None:
        self.beta_f, self.vx = beta_f, vx
        self.c0: float = 0.0
        self.c1: float | None = None  # None: the measured slip whatever the force ("start")
        self.F3x = self.F4x = self.G3 = self.G4 = self.x3 = self.x4 = 0.0
        self.u_ref: np.ndarray | None = None
        self.du_max: np.ndarray | None = None
        self.empty = False

    def beta_of(self, u: float) -> float:
        """beta_f [rad] under the planned force u [scaled]."""
        c1 = self.c1
        return self.beta_f if c1 is None else math.atan((self.c0 + c1 * u) / self.vx)

    def beta_at(self, u: float, at: float, a: float) -> float:
        """beta_f = atan((vy + a r)/vx) [rad] at the fraction ``at`` of the step (mid-step
        models only; ``a`` [m] the front axle's distance): (vy, r) that far towards the design
        model's nominal next state under the force u (the formula of
        :meth:`GCMPCController._beta_mid`, on the same products)."""
        vy1 = self.F3x + self.G3 * u
        r1 = self.F4x + self.G4 * u
        vy, r = self.x3 + at * (vy1 - self.x3), self.x4 + at * (r1 - self.x4)
        return math.atan((vy + a * r) / self.vx)


class _Table:
    """Piecewise-linear y(x) on a sorted table, for one float at a time: the value of
    ``np.interp(x, xp, fp)`` (ends held; same formula, so the same float) without numpy's
    per-call overhead; the cell is found by bisection, O(log n) in pure Python. ``slope[j]``:
    cell j's slope (fp[j+1] - fp[j]) / (xp[j+1] - xp[j]), computed once (the same float as per
    call; NaN for an empty cell, which bisection never selects)."""

    __slots__ = ("fp", "lut", "slope", "xp")

    def __init__(self, xp: Any, fp: Any) -> None:
        self.xp = [float(v) for v in xp]
        self.fp = [float(v) for v in fp]
        x, f = self.xp, self.fp
        self.slope = [(f[j + 1] - f[j]) / (x[j + 1] - x[j]) if x[j + 1] != x[j] else math.nan
                      for j in range(len(x) - 1)]
        # what the inlined lookups read, in one tuple: (xp, fp, slope, first x, last x)
        self.lut = (x, f, self.slope, x[0], x[-1])

    def __call__(self, x: float) -> float:
        xp, fp = self.xp, self.fp
        if not x > xp[0]:
            return fp[0] if x == x else math.nan
        if x >= xp[-1]:
            return fp[-1]
        j = bisect.bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
        if xp[j] == x:
            return fp[j]
        slope = self.slope[j]
        y = slope * (x - xp[j]) + fp[j]
        if y != y:  # as numpy: the other end's form when the first is not finite
            y = slope * (x - xp[j + 1]) + fp[j + 1]
            if y != y and fp[j] == fp[j + 1]:
                y = fp[j]
        return y


def _default_solver_options() -> dict[str, dict[str, Any]]:
    # iteration limits: the deterministic part of the compute budget (DAQP ~1-3 us per
    # iteration on the vehicle problem, Clarabel ~30 us)
    return {"daqp": {"iter_limit": 400}, "clarabel": {"max_iter": 30},
            "osqp": {"max_iter": 4000}}


@dataclass(frozen=True)
class DasSettings:
    """Everything that configures the DAS controller beyond its designs (:class:`DesignSpec`).

    ``vx_min`` [m/s]: pass-through speed. ``backend``: the online solver (a name of
    :func:`gcmpc_fmu.gcmpc.backend_names`; "daqp": the sound 1-norm QP; "clarabel": the exact
    SOCP, about 4 times slower); ``backup``: the backend re-solving a failed step (None:
    straight to the saturated feedback). ``soft``: soft constraints with per-row, per-step
    slacks (without a terminal set hard constraints are not recursively feasible);
    ``slack_weights`` / ``du_slack_weights``: their penalties (the rate slack's 100 times the
    rows': the guard enforces the rate anyway, so the plan gives on the envelope rows first).
    ``blend_vx`` [m/s] / ``blend_alpha_deg`` [deg]: half-widths of the bands around schedule-cell
    boundaries where the neighbouring designs' force commands are blended (0: nearest only).
    ``rate_fraction`` in (0, 1]: the command's road-wheel rate is kept under this fraction of
    the rack's limit (None: no rate limit); ``rate_vx`` [m/s] / ``rate_max`` [rad/s]: the limit
    table (default :mod:`gcmpc_fmu.steering_limits`, the ECU monitor's); ``rate_horizon``: the
    same bound on the plan's nominal input changes of steps 1..5 (library ``du_horizon``).
    ``deadline`` [s]: the compute budget of one step (None: no deadline), measured on
    ``deadline_clock`` ("cpu" or "wall"); ``primary_share`` / ``backup_share``: the fractions
    of it the primary and the backup solver get as their own time limit on the wall clock
    (:meth:`library_settings`); ``solver_options``: {backend: {option: value}}, the iteration
    limits by default. ``screen``: a measured state that violates a constraint row by more
    than this (normalized units, at zero offsets; the slaloms stay under 4.4) is solved by the
    backup first (library ``GCMPCSettings.screen``: DAQP's active set needs hundreds of
    iterations far outside the envelope, Clarabel ~15). ``max_abs_vx`` [m/s], ``max_abs_vy``
    [m/s], ``max_abs_r`` [rad/s], ``max_abs_delta`` [rad]: measurements and driver requests
    beyond these (or not finite) are rejected before the solver. ``cache_dir`` /
    ``use_cache``: the schedule's disk cache. ``terminal``: the library's terminal constraint
    ("none", "invariant", "invariant-box") with each grid design's set from
    :mod:`gcmpc_fmu.terminal_sets`; a design without a set runs without one
    (``GCMPCController.terminal_missing`` says which and why). ``terminal_du_max`` [scaled
    force per step, None: off]: rate-aware sets that also keep |u - u_prev| <= it under the
    terminal law, with robust rate rows over the horizon (``GCMPCSettings.terminal_du_max``);
    ``terminal_lazy``: each grid point's set computed when the run first uses it (not cached;
    ``terminal_missing`` then lists the points used so far). ``front_angle``: how the
    road-wheel angle realizes the planned front force over the step (the model holds the
    FORCE u over the step, the plant holds the ANGLE): "mid-step"
    (default) takes the front slip at the middle of the step, beta_f of the model's nominal
    prediction at Ts/2, and the force in the body's y axis (the plant's Fyf cos(delta)), so
    the step's average body force is u to second order in Ts; "start" the slip at the
    step's start and the tire force (the model's force then drifts with the slip over the
    step: ``docs/guarantee.md``).
    ``ax_max`` [m/s^2]: the bound on |dvx/dt| the envelope rows assume over the horizon: the
    model holds vx, the limits move with it (r_max = mu g / vx falls as the car speeds up, the
    rear-slip row vx tan(alpha_r_max) falls as it slows), so each step's rows take their
    smallest value over [vx - dv, vx + dv], dv = ax_max N Ts (0: the measured speed only).
    ``actuator_tau`` [s] / ``actuator_rate_max`` [rad/s]: the plant's steering actuator
    (first-order lag with a rate limit, :class:`gcmpc_fmu.actuator.SteeringActuator`) that the
    command compensates (None, default: the command acts directly on the tire, as on the
    bundled SingleTrack plant). With it the angle the force inversion gives is the step-average
    road-wheel angle the tire must see, the command is the one whose step average from the
    actuator's angle is that (the controller propagates the actuator's angle itself from its
    own commands: the measurement has no angle), and the rate bound and the guard act on the
    averages the rate-limited command reaches (:meth:`GCMPCController.angle_interval`).
    ``qp_norm``: the QP backends' polyhedral bound of the disturbance cones (library
    ``GCMPCSettings.qp_norm``: "1-norm" or the tighter "polygon"; validated there).
    ``switch_rule`` (:data:`SWITCH_RULES`): "nearest" (default) solves the scheduled design;
    "hold" (for hard constraints, ``soft=False``): when the scheduled design differs from the
    previous step's and its problem is infeasible, the previous design's problem is solved
    (its bounds at the measured vx, the rate bound's force interval from its own model) and
    used if that solve ends in a solution, status "optimal" or "soft"; an infeasible held
    problem, a fallback (failed solve, iteration or time limit, failed check) or an answer
    after the deadline leaves the scheduled design's infeasible result. A step that holds
    takes everything after the solve from the held design: the mid-step slip of the angle,
    the end-slip branch check, the bounds, ``one_step_model`` (the run stays in a design
    whose plan was feasible until the new one can be entered; nearest design only, no blend;
    :meth:`GCMPCController._hold_previous`, counted in ``GCMPCController.holds``).
    """

    vx_min: float = 3.0
    backend: str = "daqp"
    backup: str | None = "clarabel"
    soft: bool = True
    slack_weights: tuple[float, float] = (1e5, 1e3)
    du_slack_weights: tuple[float, float] = (1e7, 1e5)
    blend_vx: float = 0.0
    blend_alpha_deg: float = 0.0
    rate_fraction: float | None = 0.9
    rate_vx: tuple[float, ...] = steering_limits.RATE_VX
    rate_max: tuple[float, ...] = steering_limits.RATE_MAX
    rate_horizon: bool | int = 5
    deadline: float | None = 0.005
    deadline_clock: str = "cpu"
    primary_share: float = 0.4
    backup_share: float = 0.4
    solver_options: dict[str, dict[str, Any]] = field(default_factory=_default_solver_options)
    screen: float | None = 8.0
    max_abs_vx: float = 100.0
    max_abs_vy: float = 30.0
    max_abs_r: float = 5.0
    max_abs_delta: float = math.pi / 2
    cache_dir: str | Path | None = None
    use_cache: bool = True
    terminal: str = "none"
    terminal_du_max: float | None = None
    terminal_lazy: bool = False
    front_angle: str = "mid-step"
    ax_max: float = 2.0
    actuator_tau: float | None = None
    actuator_rate_max: float = math.inf
    qp_norm: str = GCMPCSettings.qp_norm  # the library's default (its one owner)
    switch_rule: str = "nearest"

    def __post_init__(self) -> None:
        # types first, each field by name: a command line or a campaign file gives strings
        # and numbers as typed, and bool("false") is True (soft="false" would run soft rows)
        def real(v: Any) -> bool:
            return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)

        def bad_type(name: str, expected: str) -> ValueError:
            return ValueError(f"{name} must be {expected}, got {getattr(self, name)!r}")

        for name in ("soft", "use_cache", "terminal_lazy"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise bad_type(name, "true or false")
            object.__setattr__(self, name, bool(getattr(self, name)))
        rh = self.rate_horizon
        if not (isinstance(rh, bool | np.bool_) or (isinstance(rh, numbers.Integral)
                                                    and rh >= 0)):
            raise bad_type("rate_horizon", "true, false or an integer >= 0")
        for name in ("vx_min", "blend_vx", "blend_alpha_deg", "primary_share", "backup_share",
                     "max_abs_vx", "max_abs_vy", "max_abs_r", "max_abs_delta", "ax_max",
                     "actuator_rate_max"):
            if not real(getattr(self, name)):
                raise bad_type(name, "a number")
        for name in ("rate_fraction", "deadline", "screen", "terminal_du_max", "actuator_tau"):
            v = getattr(self, name)
            if v is not None and not real(v):
                raise bad_type(name, "a number or None")
        for name in ("backend", "deadline_clock", "terminal", "front_angle", "qp_norm",
                     "switch_rule"):
            if not isinstance(getattr(self, name), str):
                raise bad_type(name, "a string")
        if self.backup is not None and not isinstance(self.backup, str):
            raise bad_type("backup", "a string or None")
        for name in ("slack_weights", "du_slack_weights", "rate_vx", "rate_max"):
            v = getattr(self, name)
            if isinstance(v, str | bytes) or not (isinstance(v, tuple | list | np.ndarray)
                                                  and all(real(x) for x in v)):
                raise bad_type(name, "a list of numbers")
        if self.cache_dir is not None and not isinstance(self.cache_dir, str | Path):
            raise bad_type("cache_dir", "a folder path or None")
        so = self.solver_options
        if not (isinstance(so, Mapping) and all(isinstance(k, str) and isinstance(v, Mapping)
                                                for k, v in so.items())):
            raise bad_type("solver_options", "a table of tables (backend -> options)")
        if "daqp" in so:  # its values checked here, not at the first solve
            check_daqp_options(so["daqp"])
        if self.switch_rule not in SWITCH_RULES:
            raise ValueError(f"switch_rule must be one of {SWITCH_RULES}, got "
                             f"{self.switch_rule!r}")
        if self.actuator_tau is not None:
            SteeringActuator(self.actuator_tau, self.actuator_rate_max)  # validates both
        if self.front_angle not in FRONT_ANGLE:
            raise ValueError(f"front_angle must be one of {FRONT_ANGLE}, got "
                             f"{self.front_angle!r}")
        if not (math.isfinite(self.ax_max) and self.ax_max >= 0.0):
            raise ValueError(f"ax_max must be a finite acceleration >= 0 m/s^2, got "
                             f"{self.ax_max!r}")
        if not (math.isfinite(self.vx_min) and self.vx_min > 0.0):
            raise ValueError(f"vx_min must be > 0 m/s, got {self.vx_min!r}")
        names = backend_names()
        if self.backend not in names:
            raise ValueError(f"backend must be one of {names}, got {self.backend!r}")
        if self.backup is not None and self.backup not in names:
            raise ValueError(f"backup must be None or one of {names}, got {self.backup!r}")
        if not (self.blend_vx >= 0.0 and self.blend_alpha_deg >= 0.0):
            raise ValueError(f"blend bands must be >= 0, got {self.blend_vx!r}, "
                             f"{self.blend_alpha_deg!r}")
        rf = self.rate_fraction
        if rf is not None and not (0.0 < rf <= 1.0):
            raise ValueError(f"rate_fraction must be in (0, 1] or None, got {rf!r}")
        object.__setattr__(self, "rate_vx", tuple(float(v) for v in self.rate_vx))
        object.__setattr__(self, "rate_max", tuple(float(v) for v in self.rate_max))
        steering_limits.rate_limit(0.0, self.rate_vx, self.rate_max)  # validates the table
        if any(not (r > 0 and math.isfinite(r)) for r in self.rate_max):
            raise ValueError(f"rate_max entries must be positive and finite, got {self.rate_max}")
        dl = self.deadline
        if dl is not None and not (math.isfinite(dl) and dl > 0):
            raise ValueError(f"deadline must be None or > 0 s, got {dl!r}")
        if self.deadline_clock not in _CLOCKS:
            raise ValueError(f"deadline_clock must be one of {sorted(_CLOCKS)}, got "
                             f"{self.deadline_clock!r}")
        if not (self.primary_share > 0 and self.backup_share > 0
                and self.primary_share + self.backup_share < 1):  # the rest: a reserve
            raise ValueError(f"primary_share and backup_share must be > 0 with a sum < 1, got "
                             f"{self.primary_share!r}, {self.backup_share!r}")
        for name in ("max_abs_vx", "max_abs_vy", "max_abs_r", "max_abs_delta"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be > 0 and finite, got {v!r}")
        object.__setattr__(self, "solver_options",
                           {k: dict(v) for k, v in dict(self.solver_options).items()})
        if self.terminal not in TERMINALS:
            raise ValueError(f"terminal must be one of {TERMINALS}, got {self.terminal!r}")
        tdu = self.terminal_du_max
        if tdu is not None:
            if (not isinstance(tdu, numbers.Real) or isinstance(tdu, bool)
                    or not (tdu >= 0.0 and math.isfinite(tdu))):
                raise ValueError(f"terminal_du_max must be None or finite >= 0, got {tdu!r}")
            if self.terminal == "none":  # as the library (GCMPCSettings): no set, no rate
                raise ValueError("terminal_du_max needs a terminal set (terminal="
                                 "'invariant' or 'invariant-box'), got terminal='none'")

    @property
    def backup_room(self) -> float:
        """[s] The budget that must be left to start the backup: its share and half of the
        reserve (1 - primary_share - backup_share, the rest is for the fallback)."""
        if self.deadline is None:
            return 0.0
        reserve = 1.0 - self.primary_share - self.backup_share
        return (self.backup_share + 0.5 * reserve) * self.deadline

    @property
    def solvers_room(self) -> float:
        """[s] The time after the step's start by which every solve has spent its time limit
        (``primary_share + backup_share`` of the deadline; inf without one): a cold restart's
        or the backup's limit is cut to the time left until then (``GCMPC.solve``'s
        ``solvers_end``). The rest of the deadline is the reserve for what the solvers' limits
        do not bound: a solver's set-up of each solve (Clarabel's KKT factorization and
        initial point), the answer's checks, the fallback, the force-to-angle inversion."""
        if self.deadline is None:
            return math.inf
        return (self.primary_share + self.backup_share) * self.deadline

    def library_settings(self, du_weight: float) -> GCMPCSettings:
        """The GCMPC online settings of every grid design (validated there).

        With a deadline the solvers get time limits of their own (on the wall clock, which
        bounds the thread's CPU time too: a thread cannot use more CPU than the wall time that
        passes): the primary solve ``primary_share`` of the deadline and the backup
        ``backup_share`` (it is started only while that much and a reserve are left,
        :attr:`backup_room`), besides the iteration limits. On a loaded machine a solve
        descheduled for longer than its share stops early and the step falls back (certified,
        reason "time-limit"): runs that must not depend on the load use ``deadline=None``
        (the bench's lockstep runs)."""
        opts = {k: dict(v) for k, v in self.solver_options.items()
                if k in (self.backend, self.backup)}
        if self.deadline is not None:
            opts.setdefault(self.backend, {})[_TIME_OPTION[self.backend]] = \
                self.primary_share * self.deadline
            if self.backup is not None and self.backup != self.backend:
                opts.setdefault(self.backup, {})[_TIME_OPTION[self.backup]] = \
                    self.backup_share * self.deadline
        return GCMPCSettings(
            soft=self.soft, backend=self.backend, backup=self.backup, du_weight=du_weight,
            slack_weights=self.slack_weights, du_slack_weights=self.du_slack_weights,
            du_horizon=self.rate_horizon if self.rate_fraction is not None else False,
            solver_options=opts, screen=self.screen, qp_norm=self.qp_norm)


# each backend's name of its time-limit option [s]
# SteeringCommand's fields in the order GCMPCController.step passes them
_COMMAND_FIELDS = ("delta", "Fyf_des", "status", "slack", "r_max", "alpha_r_max", "Fyf_max",
                   "cost_bound", "solve_time", "reason")
if tuple(f.name for f in fields(SteeringCommand)) != _COMMAND_FIELDS:  # pragma: no cover
    raise ImportError("SteeringCommand's fields changed: update GCMPCController.step's call")
_TIME_OPTION = {"daqp": "time_limit", "osqp": "time_limit", "clarabel": "time_limit"}
_DAS_FIELDS = {f.name for f in fields(DasSettings)}


class GCMPCController:
    """Scheduled GCMPC steering controller (implements ``SteeringController``).

    ``spec``: the offline designs (:class:`DesignSpec`; its ``Ts`` is :attr:`period`);
    ``settings``: :class:`DasSettings` (fields may also be given as keywords, replacing the
    settings' ones); ``schedule``: a prebuilt :class:`GainSchedule` of ``spec`` (else loaded
    from the cache); ``name``: the registered name.

    ``rate_stats`` (since the last :meth:`reset`): ``steps`` rate-limited steps, ``guard``
    steps where the last-guard clamp moved the angle by more than ``GUARD_TOL`` rad,
    ``guard_max`` the largest such move [rad], ``du_slack`` steps where the MPC used its rate
    slack, ``empty`` steps whose allowed force interval was empty (the previous angle is more
    than h from the branch of the inverse). ``reasons``: count of each
    ``SteeringCommand.reason`` since the last reset. ``cold_restarts``: solves where a
    warm-started DAQP solve cycled or hit its iteration limit and the library solved the same
    problem again from DAQP's cold start (``GCMPC.solve``), since the last reset.
    ``setups_in_step``: set-ups done inside a step since the last reset (a design's online
    problem and primary solver, the driver model at a speed not yet tabulated; 0 after
    :meth:`prepare` with solvers: no step sets anything up then); ``prepare_time`` [s]: the
    wall time :meth:`prepare` took. ``setup_refused``: {(vx, alpha_hat_r): the solver's
    message} of the designs whose set-up inside a step the solver refused (each step on one
    gives its fallback, reason "solver-failed"; :meth:`_setup_in_step`; kept by
    :meth:`reset`). ``holds``: steps solved on the previous design (``switch_rule="hold"``).
    """

    GUARD_TOL = 1e-6  # rad (solver round-off is ~1e-10 rad; the CAN LSB is 1.7e-4 rad)

    def __init__(self, spec: DesignSpec | None = None, settings: DasSettings | None = None, *,
                 name: str = "gcmpc", schedule: GainSchedule | None = None,
                 **overrides: Any) -> None:
        base = settings if settings is not None else DasSettings()
        if not isinstance(base, DasSettings):
            raise TypeError(f"settings must be DasSettings, got {type(base).__name__}")
        bad = sorted(set(overrides) - _DAS_FIELDS)
        if bad:
            raise ValueError(f"unknown DAS setting(s) {bad}; known: {sorted(_DAS_FIELDS)}")
        self.settings: DasSettings = replace(base, **overrides) if overrides else base
        st = self.settings
        self.name = name
        self.spec = spec if spec is not None else DesignSpec()
        self.period: float = self.spec.Ts  # s, the control period the designs assume
        self.schedule = (schedule if schedule is not None else
                         load_schedule(self.spec, Path(st.cache_dir) if st.cache_dir else None,
                                       st.use_cache))
        self.front = self.schedule.front
        self._p = self.spec.params
        # the front tire's intermediary force and its inverse, and the rate table, as scalar
        # tables (the same values as the envelope's and steering_limits' np.interp, per float)
        fr = self.front
        self._F_bar = _Table(fr.alpha, 0.5 * (fr.F_sup + fr.F_inf))
        self._F_inv = _Table(fr._inv_force, fr._inv_alpha)
        self._rate = _Table(st.rate_vx, st.rate_max)
        self._rate_min = float(min(st.rate_max))
        # [m/s] the speed change the rows allow for over the horizon (DasSettings.ax_max)
        self._dv = st.ax_max * self.spec.horizon * self.spec.Ts
        cost = tracking_cost(self.spec.weights, self.spec.force_scale)
        self._lib = st.library_settings(float(cost.du_weight[0, 0]))
        # the backup starts only while its own share of the budget is left, and every solve
        # has spent its time limit by solvers_room after the step's start
        self._backup_room = st.backup_room
        self._solvers_room = st.solvers_room
        self._cost_scale = cost.cost_scale
        self._clock = _CLOCKS[st.deadline_clock]
        self._blend_alpha = math.radians(st.blend_alpha_deg)
        # the plant's steering actuator the command compensates (DasSettings.actuator_tau)
        self._act = (SteeringActuator(st.actuator_tau, st.actuator_rate_max)
                     if st.actuator_tau is not None else None)
        self._mpcs: dict[int, GCMPC] = {}
        # terminal sets per grid point (i, j); the points without one, by (vx, alpha_hat_r)
        self._terminal_sets: dict[tuple[int, int], Any] = {}
        self.terminal_missing: dict[tuple[float, float], str] = {}
        if st.terminal != "none":
            self._terminal_sets = schedule_terminal_sets(
                self.schedule, "block" if st.terminal == "invariant" else "box",
                Path(st.cache_dir) if st.cache_dir else None, st.use_cache,
                du_max=st.terminal_du_max, lazy=st.terminal_lazy)
            for (i, j), ts in self._terminal_sets.items():
                if isinstance(ts, str):
                    gp = self.schedule.points[i][j]
                    self.terminal_missing[(gp.vx, gp.alpha_hat_r)] = ts
        self._point_index = {id(gp): (i, j) for i, row in enumerate(self.schedule.points)
                             for j, gp in enumerate(row)}
        self._ref_coef: dict[float, tuple[float, ...]] = {}  # (_reference_coefficients)
        # per design (id of its grid point): F[3], F[4] (rows, views) and G[3, 0], G[4, 0] of
        # its system, the mid-step slip's data (_step_model)
        self._mid_rows: dict[int, tuple[np.ndarray, np.ndarray, float, float]] = {}
        self._x0 = np.zeros(6)
        self._vx_ref_max = float(self.spec.vx_grid[-1])
        self._prepared = False
        self.prepare_time = math.nan  # [s] wall time of prepare() (NaN before it)
        # designs whose set-up inside a step the solver refused (_setup_in_step), by id(gp),
        # and their refusals by (vx, alpha_hat_r); kept by reset() as the set-ups are
        self._refused: set[int] = set()
        self.setup_refused: dict[tuple[float, float], str] = {}
        self.reset()

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero the reference state, forget the previous command and the solvers' warm starts,
        zero ``rate_stats`` and ``reasons``: a reset controller behaves as a new one."""
        for mpc in self._mpcs.values():
            mpc.reset()
        self._xref = np.zeros(2)
        self._u_prev: np.ndarray | None = None
        self._delta_prev: float | None = None
        self._delta_act: float | None = None  # the actuator's angle at the step's start [rad]
        self._last_mpc: GCMPC | None = None  # the design of the previous solve
        self._last_gp: GridPoint | None = None  # its grid point
        self.holds = 0  # steps solved on the previous design (switch_rule "hold")
        self._last_model: tuple[GridPoint, np.ndarray, np.ndarray] | None = None
        self.rate_stats = {"steps": 0, "guard": 0, "guard_max": 0.0, "du_slack": 0, "empty": 0}
        self.reasons: dict[str, int] = {}
        self.cold_restarts = 0  # failed warm solves solved again from the cold start
        self.setups_in_step = 0  # set-ups inside a step (_setup_in_step, the driver model)

    def rate_step(self, vx: float) -> float:
        """The largest road-wheel change per period [rad] the controller allows at vx [m/s]
        (inf when the rate limit is off)."""
        st = self.settings
        if st.rate_fraction is None:
            return math.inf
        lim = self._rate(abs(vx)) if math.isfinite(vx) else self._rate_min
        return st.rate_fraction * lim * self.spec.Ts

    def _inverse(self, Fyf: float) -> float:
        """The slip [rad] with F_bar(alpha_f) = Fyf [N] on the monotone branch
        (``front.inverse_F_bar`` per float, through the scalar table)."""
        mag = self._F_inv(min(abs(Fyf), self.front.F_bar_max))
        return -mag if Fyf > 0 else (mag if Fyf < 0 else 0.0)

    def _mid_angle(self, Fyf: float, beta_ref: float) -> float:
        """The road-wheel angle [rad] of the body force Fyf [N] = F_bar(alpha_f) cos(delta) at
        the mid-step slip beta_ref [rad]: delta = beta_ref - F_bar^-1(Fyf), then the fixed
        point delta = beta_ref - F_bar^-1(Fyf / max(cos(delta), 0.5)), 4 iterations at most,
        stopped once delta moves by under 1e-10 rad (the C twin's loop: same count, same test).

        :meth:`_inverse` with the table lookup inlined for a force inside the table
        (:meth:`_Table.__call__`'s formula on the same floats); every other case goes through
        :meth:`_inverse` itself."""
        F_inv = self._F_inv
        xp, fp, slope, x_first, x_last = F_inv.lut
        F_max = self.front.F_bar_max
        cos, bisect_right = math.cos, bisect.bisect_right
        delta = beta_ref - self._inverse(Fyf)
        for _ in range(4):
            F = Fyf / max(cos(delta), 0.5)
            x = -F if F < 0 else F  # abs(F)
            x = F_max if F_max < x else x  # min(abs(F), F_max)
            if F != 0.0 and x_first < x < x_last:  # _inverse, the table's interior case
                j = bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
                xj = xp[j]
                if xj == x:
                    mag = fp[j]
                else:
                    mag = slope[j] * (x - xj) + fp[j]
                    if mag != mag:  # not finite: the table's own handling
                        mag = F_inv(x)
                alpha_f = -mag if F > 0 else mag
            else:
                alpha_f = self._inverse(F)
            d_next = beta_ref - alpha_f
            done = abs(d_next - delta) < 1e-10  # rad
            delta = d_next
            if done:
                break
        return delta

    def _mid_coefficients(self, gp: GridPoint, x0: np.ndarray) -> tuple[float, float]:
        """(c0, c1) with vy + a r at mid-step = c0 + c1 u (u the planned force, s_F units): half
        way to the design model's nominal next state."""
        assert gp.design is not None
        sysm = gp.design.system
        m = _StepModel(0.0, 1.0)
        m.x3, m.x4 = float(x0[3]), float(x0[4])
        m.F3x, m.F4x = float(sysm.F[3] @ x0), float(sysm.F[4] @ x0)
        m.G3, m.G4 = float(sysm.G[3, 0]), float(sysm.G[4, 0])
        return self._mid_terms(m)

    def _mid_terms(self, m: _StepModel) -> tuple[float, float]:
        """:meth:`_mid_coefficients` from the model's products (x0[3], x0[4], F[3] x0,
        F[4] x0, G[3], G[4])."""
        a = self._p.a
        c0 = 0.5 * (m.x3 + m.F3x) + a * 0.5 * (m.x4 + m.F4x)
        c1 = 0.5 * m.G3 + a * 0.5 * m.G4
        return c0, c1

    def _beta_mid(self, gp: GridPoint, x0: np.ndarray, u: float, vx: float,
                  at: float = 0.5) -> float:
        """beta_f = atan((vy + a r)/vx) [rad] at the fraction ``at`` of the step (0.5: the
        middle): (vy, r) that far towards the design model's nominal next state under the
        force u (s_F units)."""
        assert gp.design is not None
        sysm = gp.design.system
        vy1 = float(sysm.F[3] @ x0) + float(sysm.G[3, 0]) * u
        r1 = float(sysm.F[4] @ x0) + float(sysm.G[4, 0]) * u
        p = self._p
        vy, r = x0[3] + at * (vy1 - x0[3]), x0[4] + at * (r1 - x0[4])
        return math.atan((vy + p.a * r) / vx)

    # ---- the steering actuator (DasSettings.actuator_tau) --------------------------------
    def _actual_angle(self, dd: float) -> float | None:
        """The actuator's road-wheel angle [rad] at the step's start (None without an actuator
        model): propagated from the controller's own commands; before the first command the
        driver's request (the wheel followed the driver)."""
        if self._act is None:
            return None
        if self._delta_act is None:
            return min(max(dd, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
        return self._delta_act

    def _advance_actuator(self, cmd: float, d0: float | None = None) -> None:
        """Propagate the actuator's angle over the step under the command ``cmd`` [rad] from
        ``d0`` (default: the propagated angle, or the command itself before the first)."""
        act = self._act
        if act is None:
            return
        if d0 is None:
            d0 = self._delta_act if self._delta_act is not None else cmd
        self._delta_act = act.step(d0, cmd, self.period)[0]

    def angle_interval(self, h: float, d_act: float | None) -> tuple[float, float, float]:
        """(lo, held, hi) [rad]: the road-wheel angles in force over the step under the
        commands delta_prev - h, delta_prev, delta_prev + h (the rate-limited command range):
        the commands themselves without an actuator model, with one the step averages from the
        actuator's angle ``d_act`` (increasing in the command, so [lo, hi] is every average
        the rate-limited command reaches)."""
        dp = self._delta_prev
        assert dp is not None
        if d_act is None or self._act is None:
            return dp - h, dp, dp + h
        act, T = self._act, self.period
        return (act.average(d_act, dp - h, T), act.average(d_act, dp, T),
                act.average(d_act, dp + h, T))

    def _actuator_command(self, d_act: float, average: float, h: float) -> float:
        """The command [rad] whose step average from ``d_act`` is ``average`` (inside the
        rate-limited command range, where round-off could leave it)."""
        assert self._act is not None
        cmd = self._act.command_for_average(d_act, average, self.period)
        if math.isfinite(h) and self._delta_prev is not None:
            cmd = min(max(cmd, self._delta_prev - h), self._delta_prev + h)
        return cmd

    def _force_bound(self, beta: _StepModel | float, h: float, s_F: float,
                     u_prev: np.ndarray | None, mid: bool = False,
                     ends: tuple[float, float, float] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(u_ref, du_max) of :meth:`_force_interval`, an empty interval counted in
        ``rate_stats["empty"]``."""
        u_ref, du_max, empty = self._force_interval(beta, h, s_F, u_prev, mid, ends)
        if empty:
            self.rate_stats["empty"] += 1
        return u_ref, du_max

    def _force_interval(self, beta: _StepModel | float, h: float, s_F: float,
                        u_prev: np.ndarray | None, mid: bool = False,
                        ends: tuple[float, float, float] | None = None
                        ) -> tuple[np.ndarray, np.ndarray, bool]:
        """(u_ref, du_max, empty) [scaled force] for |delta - delta_prev| <= h (see module doc;
        ``empty``: no commandable slip within the rate, not counted here).

        ``beta``: the step's model (:class:`_StepModel`), whose ``beta_of(u)`` is the front
        slip's reference beta_f [rad] under the planned force u (the measured beta_f for
        ``front_angle="start"``; the mid-step prediction for "mid-step", where the force is
        the body force F_bar cos(delta)), or a number: that beta_f whatever the force. The
        command delta(u) = beta_of(u) - alpha(u) increases with u, so the ends of the interval
        are the forces whose angle is delta_prev -+ h (``ends``: the angles in force under the
        commands delta_prev - h, delta_prev, delta_prev + h, :meth:`angle_interval`; default
        those commands): each the fixed point of :meth:`_end_force`."""
        assert self._delta_prev is not None
        if isinstance(beta, _StepModel):
            c0, c1, vx, beta_c = beta.c0, beta.c1, beta.vx, beta.beta_f
        else:
            c0, c1, vx, beta_c = 0.0, None, 1.0, float(beta)
        a_inv = self.front.alpha_inv_max
        dp = self._delta_prev
        d_lo, d_held, d_hi = ends if ends is not None else (dp - h, dp, dp + h)
        end = self._end_force
        if u_prev is None:  # e.g. after pass-through: the force of the held angle
            u_prev = np.array([end(c0, c1, vx, beta_c, d_held, 0.0, mid, s_F)[0]])
        u0 = float(u_prev[0])  # the fixed points' start
        f_hi, a_lo = end(c0, c1, vx, beta_c, d_hi, u0, mid, s_F)
        f_lo, a_hi = end(c0, c1, vx, beta_c, d_lo, u0, mid, s_F)
        if a_lo > a_inv or a_hi < -a_inv:  # no commandable slip within the rate: the nearest
            # end of the branch (the guard clamps the angle)
            return np.array([end(c0, c1, vx, beta_c, d_held, u0, mid, s_F)[0]]), np.zeros(1), True
        f_lo = f_lo if a_hi < a_inv else -math.inf
        f_hi = f_hi if a_lo > -a_inv else math.inf
        u_ref = min(max(u0, f_lo), f_hi)
        return (np.array([u_ref]), np.array([max(min(u_ref - f_lo, f_hi - u_ref), 0.0)]),
                False)

    def _end_force(self, c0: float, c1: float | None, vx: float, beta_c: float,
                   delta_e: float, u0: float, mid: bool, s_F: float) -> tuple[float, float]:
        """(force [scaled] whose command is the angle delta_e [rad], its slip [rad]): the fixed
        point u = F_bar(beta(u) - delta_e) cos(delta_e) / s_F from u0 [scaled], with
        beta(u) = atan((c0 + c1 u) / vx) [rad] (the mid-step slip, :class:`_StepModel`) or
        ``beta_c`` whatever the force (``c1`` None). A contraction (beta moves by under 1e-6
        rad per N): 5 iterations with ``mid`` (1 without: beta does not depend on u), stopped
        once the slip moves by under 1e-10 rad (the C twin's loop: same count, same test).

        The hot loop of a step (~10 lookups): F_bar's table lookup is inlined for x inside the
        table (:meth:`_Table.__call__`'s formula on the same floats), every other case goes
        through the table itself; the slip is clamped to the branch |a| <= alpha_inv_max as
        min(max(a, -a_inv), a_inv) does (a NaN stays NaN)."""
        F_bar = self._F_bar
        xp, fp, slope, x_first, x_last = F_bar.lut
        a_inv = self.front.alpha_inv_max
        atan, bisect_right = math.atan, bisect.bisect_right
        k = (math.cos(delta_e) if mid else 1.0) / s_F
        a = (beta_c if c1 is None else atan((c0 + c1 * u0) / vx)) - delta_e
        f = 0.0
        for _ in range(5 if mid else 1):
            x = -a_inv if a < -a_inv else (a_inv if a > a_inv else a)
            if x_first < x < x_last:  # inside the table: _Table.__call__'s interior case
                j = bisect_right(xp, x) - 1  # xp[j] <= x < xp[j + 1]
                xj = xp[j]
                if xj == x:
                    y = fp[j]
                else:
                    y = slope[j] * (x - xj) + fp[j]
                    if y != y:  # not finite: the table's own handling
                        y = F_bar(x)
            else:
                y = F_bar(x)
            f = y * k
            a_next = (beta_c if c1 is None else atan((c0 + c1 * f) / vx)) - delta_e
            done = abs(a_next - a) < 1e-10  # rad: the fixed point reached
            a = a_next
            if done:
                break
        return f, a

    def _step_model(self, gp: GridPoint, x0: np.ndarray, vx: float, beta_f: float, h: float,
                    ends: tuple[float, float, float] | None, d_act: float | None,
                    mid: bool) -> _StepModel:
        """The quantities of this step that come from the design model of ``gp``: with
        ``front_angle="mid-step"`` (``mid``) the mid-step slip beta_f = atan((c0 + c1 u)/vx)
        of its nominal prediction (:meth:`_mid_coefficients`), and the rate bound's force
        interval (``ends``: :meth:`angle_interval`, None without a rate limit) computed with
        that slip. One helper for the scheduled design and for a held one
        (``switch_rule="hold"``), so that a step's solve, its angle and its model all come
        from one design."""
        model = _StepModel(beta_f, vx)
        if mid:  # beta_f at mid-step = atan((c0 + c1 u) / vx), affine in the planned force
            rows = self._mid_rows.get(id(gp))
            if rows is None:  # once per design: its rows, not indexed again every step
                assert gp.design is not None
                sysm = gp.design.system
                rows = (sysm.F[3], sysm.F[4], float(sysm.G[3, 0]), float(sysm.G[4, 0]))
                self._mid_rows[id(gp)] = rows
            F3, F4, model.G3, model.G4 = rows
            model.x3, model.x4 = x3, x4 = x0.item(3), x0.item(4)
            # ndarray.dot is the product @ computes (ddot): the same floats
            model.F3x, model.F4x = F3x, F4x = float(F3.dot(x0)), float(F4.dot(x0))
            # _mid_terms, inlined (the same expressions)
            a = self._p.a
            model.c0 = 0.5 * (x3 + F3x) + a * 0.5 * (x4 + F4x)
            model.c1 = 0.5 * model.G3 + a * 0.5 * model.G4
        if ends is None:
            model.u_ref = self._u_prev
            return model
        # with an actuator the rate range is centred on the held command's average (the wheel
        # keeps moving towards the previous command), not on the previous force
        model.u_ref, model.du_max, model.empty = self._force_interval(
            model, h, self.spec.force_scale, self._u_prev if d_act is None else None, mid,
            ends)
        return model

    def _mpc(self, gp: GridPoint) -> GCMPC:
        key = id(gp)
        mpc = self._mpcs.get(key)
        if mpc is None:
            assert gp.design is not None  # the schedule only hands out feasible points
            ts = self._terminal_sets.get(self._point_index.get(key, (-1, -1)))
            if ts is not None and not isinstance(ts, str):
                rate = None if ts.rate is None else tuple(float(x) for x in ts.rate)
                mpc = GCMPC.from_design(gp.design, replace(self._lib,
                                                           terminal=self.settings.terminal,
                                                           terminal_du_max=rate),
                                        terminal_set=ts)
            else:
                mpc = GCMPC.from_design(gp.design, self._lib)
            self._mpcs[key] = mpc
        return mpc

    def _hold_previous(self, last: GCMPC, vx: float, x0: np.ndarray,
                       u_ref: np.ndarray | None, du_max: np.ndarray | None,
                       deadline: float, solvers_end: float | None) -> Solution | None:
        """``switch_rule="hold"``: the previous step's design's solution at this step (its
        bounds at the measured vx; ``u_ref`` / ``du_max``: the rate bound's force interval of
        that design's model, :meth:`_step_model`), counted in ``holds``; None when no time is
        left or the solve did not end in a solution: only "optimal" / "soft" (:data:`SOLVED`)
        are taken; "infeasible" and every fallback (a failed solve, an iteration or time
        limit, a failed check) leave the scheduled design's result, and so does an answer
        after the deadline."""
        clock = self._clock
        gp = self._last_gp
        assert gp is not None
        if clock() >= deadline:
            return None
        sol = last.solve(x0, o=gp.constraints.o_at(vx, self._dv), u_prev=u_ref, du_max=du_max,
                         deadline=deadline - self._backup_room, clock=clock,
                         solvers_end=solvers_end)
        self._count_cold_restart(sol)
        if sol.status not in SOLVED or clock() > deadline:
            return None
        self.holds += 1
        return sol

    def _reference_coefficients(self, vx: float, in_step: bool = True
                                ) -> tuple[float, float, float, float, float, float]:
        """(Fd[0,0], Fd[0,1], Gd[0,0], Fd[1,0], Fd[1,1], Gd[1,0]) of the driver reference
        model (``reference_step``) at ``vx`` [m/s] quantized to 1 cm/s, as floats, cached by
        that key: the step's driver-model update reads six numbers. ``in_step``: a miss is a
        set-up inside the step (~4 ms CPU, counted in ``setups_in_step``); :meth:`prepare`
        tabulates the grid's speeds."""
        key = round(vx, 2)  # 1 cm/s speed quantization of the reference model
        c = self._ref_coef.get(key)
        if c is None:
            if in_step:  # not tabulated by prepare(): a set-up inside the step
                self.setups_in_step += 1
            Fd, Gd = reference_step(self._p, key, self.spec.Ts)
            c = (float(Fd[0, 0]), float(Fd[0, 1]), float(Gd[0, 0]),
                 float(Fd[1, 0]), float(Fd[1, 1]), float(Gd[1, 0]))
            if len(self._ref_coef) > 8192:  # speeds far off the grid: bounded memory
                self._ref_coef.clear()
            self._ref_coef[key] = c
        return c

    def prepare(self, solvers: bool | None = None) -> None:
        """Tabulate the driver reference model over the grid's speeds (1 cm/s) and, with
        ``solvers`` (default: under a deadline), set up every grid point's online problem (its
        terminal set, lazy ones too), its solver workspace, its per-step input maps and its
        backup now, and build the schedule's lookup tables, so that no step pays for any of
        it (once: later calls return at once; a reset keeps them; ``prepare_time`` says what
        it took). Without a deadline (lockstep runs) the online
        problems are set up on first use: the same problems, so the same commands, without
        ~10 ms per design of a refined schedule at the start of every run."""
        if self._prepared:
            return
        t0 = time.perf_counter()
        if self.settings.deadline is not None if solvers is None else solvers:
            for row in self.schedule.points:
                for gp in row:
                    if gp.design is not None:  # (terminal sets too, lazy ones included)
                        self._prepare_point(gp)
        lo, hi = self.settings.vx_min, self._vx_ref_max
        for k in range(round(lo * 100), round(hi * 100) + 1):
            self._reference_coefficients(k / 100.0, in_step=False)
        self._prepare_lookup()
        self._prepared = True
        self.prepare_time = time.perf_counter() - t0

    def _prepare_lookup(self) -> None:
        """Build the schedule's lookup tables (its grids as lists, the nearest-feasible-point
        table, O(grid points x feasible points) on first use) with one lookup of each kind a
        step makes."""
        st = self.settings
        vx = float(self.spec.vx_grid[0])
        self.schedule.select(vx, 0.0)
        if st.blend_vx > 0.0 or self._blend_alpha > 0.0:
            self.schedule.blend(vx, 0.0, st.blend_vx, self._blend_alpha)

    def _setup_in_step(self, gp: GridPoint) -> GCMPC:
        """The design of ``gp`` set up inside a step (not prepared): its online problem and its
        primary solver now, before the step's clock check, so that a set-up that spent the
        step's budget gives the certified fallback (reason "deadline") instead of starting a
        solve; counted in ``setups_in_step``. Its time is not bounded by the deadline:
        :meth:`prepare` before the run leaves none (the bench and the ECU call it).

        A set-up the solver refuses (:func:`is_setup_refusal`) does not leave the step: the
        design is recorded in ``setup_refused`` (once: it is not set up again, the refusal
        is a property of its problem) and every step on it gives its certified saturated
        feedback, status "fallback", reason "solver-failed", without a solve (the C
        controller's answer on a design whose DAQP set-up failed; no backup either, as in C).
        Any other exception propagates: a programming error must not look like a solver's
        refusal."""
        key = id(gp)
        mpc = self._mpcs.get(key)
        if mpc is not None and key in self._refused:
            return mpc  # refused before: not tried again, not counted
        self.setups_in_step += 1
        return self._prepare_point(gp, backup=False)

    def _prepare_point(self, gp: GridPoint, backup: bool = True) -> GCMPC:
        """The design of ``gp`` with its online problem and solvers set up (``backup``: its
        backup solver too); a set-up the solver refuses (:func:`is_setup_refusal`) is recorded
        in ``setup_refused`` and the design's steps give the fallback (reason "solver-failed",
        as the C controller's ``gcmpc_das_prepare`` reports and carries on); any other
        exception propagates. The primary is set up first and alone: only its refusal marks the
        design; a backup the solver refuses stays unprepared (its first use fails inside
        ``GCMPC.solve``, which gives the fallback, reason "solver-failed"), so that a working
        primary is solved as in a lockstep run, which sets up the primary only."""
        mpc = self._mpc(gp)
        try:
            mpc.prepare(backup=False)
        except Exception as exc:
            if not is_setup_refusal(exc):
                raise
            self._refused.add(id(gp))
            self.setup_refused[(gp.vx, gp.alpha_hat_r)] = f"{type(exc).__name__}: {exc}"
            return mpc
        if backup:  # the backup now (the primary is set up: a no-op); a refused backup is
            with contextlib.suppress(SetupRefusedError):  # left unprepared (docstring)
                mpc.prepare(backup=True)
        return mpc

    def _count_cold_restart(self, sol: Solution) -> None:
        """Count a failed warm DAQP solve that the library solved again from the cold start
        (``GCMPC.solve``'s cold restart; C: ``gcmpc_das_cold_restarts``)."""
        if "cold_restart" in sol.extra:
            self.cold_restarts += 1

    @staticmethod
    def _late(mpc: GCMPC, sol: Solution, x0: np.ndarray, o: np.ndarray,
              u_ref: np.ndarray | None, du_max: np.ndarray | None) -> Solution:
        """The certified answer of a step whose solve ended after the deadline: the saturated
        feedback, reason "deadline". A solve that ended in it (status "fallback": a limit, a
        failure) has computed it already for the same inputs: reused, not computed again
        (the late path costs no second fallback)."""
        if sol.status == FALLBACK:
            sol.reason = DEADLINE
            return sol
        return mpc.fallback(x0, o=o, u_prev=u_ref, du_max=du_max, reason=DEADLINE)

    def _count(self, reason: str) -> None:
        if reason:
            self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def _invalid(self, vx: float, dd: float, t0: float) -> SteeringCommand:
        """A rejected measurement: the driver's request (or the previous command when the
        request itself is unusable) through the rate guard; no solver, no state update."""
        st = self.settings
        ok_dd = math.isfinite(dd) and abs(dd) <= st.max_abs_delta
        prev = self._delta_prev
        delta = dd if ok_dd else (prev if prev is not None else 0.0)
        if prev is not None and st.rate_fraction is not None:
            h = self.rate_step(vx if math.isfinite(vx) else math.inf)  # non-finite: slowest
            delta = min(max(delta, prev - h), prev + h)
        delta = min(max(delta, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
        self._delta_prev = delta
        self._advance_actuator(delta)
        self._u_prev = None
        self._last_model = None
        self._count(INVALID)
        return SteeringCommand(delta=delta, status=FALLBACK, reason=INVALID,
                               solve_time=self._clock() - t0)

    def one_step_model(self) -> dict[str, Any] | None:
        """The model of the last step's prediction (None after a pass-through step or reset):
        the uncertain system of the design used (the largest blend weight's), F, G, H, Ex, Eu
        (state SI, input u = Fyf / force_scale), the state x0 and the applied input u, and the
        measured rows (vy, r): the plant's next state should lie in
        {F x + G u + H d + W_box t : |d_i| <= |(Ex x + Eu u)_i|, |t_j| <= 1} (``W_box``: the
        additive channel's box, None without one; checked by the bench,
        ``testbench.model_validity``). Cheap: references, no copies."""
        if self._last_model is None:
            return None
        gp, x, u = self._last_model
        assert gp.design is not None
        s = gp.design.system
        return {"F": s.F, "G": s.G, "H": s.H, "Ex": s.Ex, "Eu": s.Eu, "x": x, "u": u,
                "rows": (3, 4), "names": ("vy", "r"), "W_box": gp.system.W_box}

    # ------------------------------------------------------------------------------------
    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        """One control period; see the module docstring. Never raises on a measurement: bad
        ones are rejected (status "fallback", reason "invalid-measurement")."""
        clock = self._clock
        t0 = clock()
        st = self.settings
        try:
            vx, vy, r = float(meas.vx), float(meas.vy), float(meas.r)
            dd = float(delta_driver)
        except (AttributeError, TypeError, ValueError):  # not a measurement at all
            return self._invalid(math.nan, math.nan, t0)
        if not (abs(vx) <= st.max_abs_vx and abs(vy) <= st.max_abs_vy and abs(r) <= st.max_abs_r
                and abs(dd) <= st.max_abs_delta):  # also False for NaN
            return self._invalid(vx, dd, t0)
        p = self._p
        if vx < st.vx_min:  # the driver, inside the rack's range and the rate guard
            self._xref = np.array([vy, r])
            self._u_prev = None
            delta = min(max(dd, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
            if self._delta_prev is not None:  # from the last command (both in the range)
                h = self.rate_step(vx)  # [rad per step], inf without a rate guard
                delta = min(max(delta, self._delta_prev - h), self._delta_prev + h)
            self._delta_prev = delta
            self._advance_actuator(delta)
            self._last_model = None
            return SteeringCommand(delta=delta, status=LOW_SPEED, solve_time=clock() - t0)
        deadline = math.inf if st.deadline is None else t0 + st.deadline
        solvers_end = None if st.deadline is None else t0 + self._solvers_room
        x0 = self._x0
        x0[0], x0[1], x0[2], x0[3], x0[4], x0[5] = self._xref[0], self._xref[1], dd, vy, r, 1.0
        alpha_r = math.atan((vy - p.b * r) / vx)
        beta_f = math.atan((vy + p.a * r) / vx)
        s_F = self.spec.force_scale
        h = self.rate_step(vx) if self._delta_prev is not None else math.inf
        if st.blend_vx > 0.0 or self._blend_alpha > 0.0:
            blend = self.schedule.blend(vx, alpha_r, st.blend_vx, self._blend_alpha)
        else:  # the nearest design alone (O(1): bisection on the short grids, a table)
            blend = ((self.schedule.select(vx, alpha_r), 1.0),)
        # the largest blend weight's design: the model (the first of equal weights)
        gp_main = blend[0][0] if len(blend) == 1 else max(blend, key=lambda gw: gw[1])[0]
        mid = st.front_angle == "mid-step"
        d_act = None if self._act is None else self._actual_angle(dd)  # None: no actuator
        ends = self.angle_interval(h, d_act) if math.isfinite(h) else None
        if ends is not None:
            self.rate_stats["steps"] += 1
        # the model's slip and the rate bound's force interval (every blended design gets
        # gp_main's); a hold replaces both with the held design's (_step_model)
        model = self._step_model(gp_main, x0, vx, beta_f, h, ends, d_act, mid)
        u_ref, du_max = model.u_ref, model.du_max
        Fyf, worst, slack, cb, du_slack, reason = 0.0, OPTIMAL, 0.0, 0.0, 0.0, ""
        cons = None
        for gp, w in blend:
            cons = gp.constraints
            mpc = self._mpcs.get(id(gp))
            if mpc is None or not mpc.ready:  # not prepared: set up here, counted (once)
                mpc = self._setup_in_step(gp)
            refused = id(gp) in self._refused
            last = self._last_mpc
            if last is not None and mpc is not last and not refused:  # a schedule switch:
                mpc.warm_start_from(last)  # start the new design from the last working set
            self._last_mpc = mpc
            o = cons.o_at(vx, self._dv)
            if clock() >= deadline:  # no time left for a solve: the certified fallback
                sol = mpc.fallback(x0, o=o, u_prev=u_ref, du_max=du_max, reason=DEADLINE)
            elif refused:  # its set-up was refused (_setup_in_step): no solve, the fallback
                sol = mpc.fallback(x0, o=o, u_prev=u_ref, du_max=du_max, reason=SOLVER_FAILED)
            else:
                sol = mpc.solve(x0, o=o, u_prev=u_ref, du_max=du_max,
                                deadline=deadline - self._backup_room, clock=clock,
                                solvers_end=solvers_end)
                if "cold_restart" in sol.extra:  # (_count_cold_restart, inlined)
                    self.cold_restarts += 1
                if clock() > deadline:  # the answer came too late: not used
                    sol = self._late(mpc, sol, x0, o, u_ref, du_max)
            held_gp = self._last_gp
            if (sol.status == INFEASIBLE and st.switch_rule == "hold" and len(blend) == 1
                    and last is not None and mpc is not last and held_gp is not None
                    and id(held_gp) not in self._refused):
                # the held design's own slip and force interval: its solve, the angle and the
                # step's model all come from it if it is used
                held_model = self._step_model(held_gp, x0, vx, beta_f, h, ends, d_act, mid)
                held = self._hold_previous(last, vx, x0, held_model.u_ref, held_model.du_max,
                                           deadline, solvers_end)
                if held is not None:
                    sol, gp, mpc = held, held_gp, last
                    cons, gp_main, model = gp.constraints, gp, held_model
                    self._last_mpc = last
            self._last_gp = gp
            du_slack = max(du_slack, float(sol.du_slack))
            u = float(sol.u[0])
            s_status = sol.status
            if not math.isfinite(u):  # cannot happen with the library's fallback; stay safe
                u, s_status = 0.0, FALLBACK
            Fyf += w * u * s_F
            if s_status != worst and vocabulary.severity(s_status) > vocabulary.severity(worst):
                worst = s_status
            reason = reason or sol.reason
            slack = max(slack, float(sol.slack))
            cb = max(cb, float(sol.cost_bound))
        assert cons is not None
        if model.empty:  # the force interval of the model the step used was empty
            self.rate_stats["empty"] += 1
        beta_of = model.beta_of  # the slip under a planned force, of the model used
        beta_ref = beta_f
        # the command's bounds: cons.bounds(vx)'s fields, without building its record
        r_max_vx = yaw_rate_limit(cons.params, vx, cons.mu_min, cons.r_max_form)
        Fyf = min(max(Fyf, -cons.Fyf_max), cons.Fyf_max)
        branch_moved = False
        if mid:  # the slip at mid-step of the planned force, the body force Fyf = F cos(delta)
            beta_ref = beta_of(Fyf / s_F)
            delta = self._mid_angle(Fyf, beta_ref)
            # the slip at the step's start and end inside the monotone branch too (the mid
            # slip is the force's; the plant passes through the others)
            beta_end = model.beta_at(Fyf / s_F, 1.0, p.a)  # gp_main's model (_beta_mid)
            a_inv = self.front.alpha_inv_max
            lo_b = max(beta_f, beta_end) - a_inv
            hi_b = min(beta_f, beta_end) + a_inv
            if lo_b <= hi_b and not lo_b <= delta <= hi_b:
                delta = min(max(delta, lo_b), hi_b)
                branch_moved = True
        else:
            alpha_f = self._inverse(Fyf)
            delta = beta_ref - alpha_f
        Fyf_planned = Fyf
        if ends is not None:  # last guard: the angle rate itself (the averages it reaches)
            lo, hi = ends[0], ends[2]
            if du_slack > 0.0:
                self.rate_stats["du_slack"] += 1
            if delta < lo or delta > hi:
                moved = max(lo - delta, delta - hi)
                delta = min(max(delta, lo), hi)
                if moved > self.GUARD_TOL:
                    self.rate_stats["guard"] += 1
                    self.rate_stats["guard_max"] = max(self.rate_stats["guard_max"], moved)
                    # the (body) force the intermediary tire gives at the applied slip
                    cd = math.cos(delta) if mid else 1.0
                    Fyf = min(max(self._F_bar(beta_ref - delta) * cd,
                                  -cons.Fyf_max), cons.Fyf_max)
        if branch_moved and Fyf == Fyf_planned:  # the force of the slip kept on the branch
            Fyf = min(max(self._F_bar(beta_ref - delta) * math.cos(delta),
                          -cons.Fyf_max), cons.Fyf_max)
        if d_act is not None:  # delta is the step average the force needs: its command
            delta = self._actuator_command(d_act, delta, h)
        # the rack's absolute range (only reached from extreme measured states)
        delta = min(max(delta, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
        self._delta_prev = delta
        if self._act is not None:
            self._advance_actuator(delta, d_act)
        self._u_prev = np.array([Fyf / s_F])
        self._last_model = (gp_main, x0.copy(), self._u_prev)
        # the driver-intent model at the speed clamped to the schedule's range (where the
        # designs are clamped too), tabulated by prepare(): no model is computed per step
        v_ref = min(vx, self._vx_ref_max)
        coef = self._ref_coef.get(round(v_ref, 2))  # (the tabulated case, inlined)
        f00, f01, g0, f10, f11, g1 = coef if coef is not None else \
            self._reference_coefficients(v_ref)
        xr0, xr1 = float(self._xref[0]), float(self._xref[1])
        self._xref = np.array([f00 * xr0 + f01 * xr1 + g0 * dd, f10 * xr0 + f11 * xr1 + g1 * dd])
        if reason:  # (_count, inlined)
            self.reasons[reason] = self.reasons.get(reason, 0) + 1
        # positional: a frozen dataclass's keyword call costs ~1 us more (the field order is
        # checked at import, _COMMAND_FIELDS)
        return SteeringCommand(delta, Fyf, worst, slack, r_max_vx, cons.alpha_r_max,
                               cons.Fyf_max, cb * self._cost_scale, clock() - t0, reason)


_OBJECTS = ("spec", "settings", "schedule")  # whole objects a factory also takes


def _split_config(config: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any],
                                                   dict[str, Any]]:
    spec_kw = {k: v for k, v in config.items() if k in _SPEC_FIELDS}
    das_kw = {k: v for k, v in config.items() if k in _DAS_FIELDS}
    objects = {k: config[k] for k in _OBJECTS if k in config}
    bad = sorted(set(config) - _SPEC_FIELDS - _DAS_FIELDS - set(_OBJECTS))
    if bad:
        raise ValueError(f"unknown gcmpc setting(s) {bad}; DasSettings fields "
                         f"{sorted(_DAS_FIELDS)}, DesignSpec fields {sorted(_SPEC_FIELDS)}, "
                         f"objects {list(_OBJECTS)}")
    return spec_kw, das_kw, objects


def design_spec(vehicle: VehicleParams | None = None, box: Any = None, Ts: float | None = None,
                nominal: bool = False, **config: Any) -> DesignSpec:
    """The :class:`DesignSpec` the "gcmpc" (``nominal``: "nominal") factory designs for the
    run's vehicle, box and period and the keywords ``config`` (as :func:`make_gcmpc`)."""
    return _spec_and_settings(vehicle, box, Ts, config, nominal)[0]


def _spec_and_settings(vehicle: VehicleParams | None, box: Any, Ts: float | None,
                       config: dict[str, Any], nominal: bool
                       ) -> tuple[DesignSpec, dict[str, Any], dict[str, Any]]:
    spec_kw, das_kw, objects = _split_config(config)
    if vehicle is not None:
        spec_kw.setdefault("params", vehicle)
    if Ts is not None:
        spec_kw.setdefault("Ts", float(Ts))
    if nominal:  # the nominal baseline: no uncertainty whatever the run's box
        spec_kw.update(box=ZERO_BOX, uncertain=False)
    elif box is not None:
        spec_kw.setdefault("box", box)
    b = spec_kw.get("box")
    if (not nominal and "spec" not in objects and "vx_grid" not in spec_kw
            and getattr(b, "has_additive", False)):
        # a box with an additive channel (sized for the model within 2.5 % of the measured
        # speed, docs/guarantee.md): the default speed grid refined; an explicit grid or spec
        # is used as given, and without an additive channel the default grid (63 designs);
        # with it the rear-slip rows' horizon (their tube is as wide as their bound at the far
        # steps: slack on 1.4-3.3 % of the switching-tire slalom's steps without it)
        spec_kw.setdefault("vx_refine", DEFAULT_VX_REFINE)
        if "rear_slip_steps" not in spec_kw:
            horizon = spec_kw.get("horizon", DesignSpec.horizon)
            spec_kw["rear_slip_steps"] = default_rear_slip_steps(horizon)
    base = objects.get("spec") or DesignSpec()
    return dataclasses.replace(base, **spec_kw), das_kw, objects


def _build(name: str, vehicle: VehicleParams | None, box: Any, Ts: float | None,
           config: dict[str, Any], nominal: bool) -> GCMPCController:
    spec, das_kw, objects = _spec_and_settings(vehicle, box, Ts, config, nominal)
    return GCMPCController(spec, objects.get("settings"), name=name,
                           schedule=objects.get("schedule"), **das_kw)


def make_gcmpc(vehicle: VehicleParams | None = None, box: Any = None, Ts: float | None = None,
               **config: Any) -> GCMPCController:
    """Factory of "gcmpc": ``vehicle`` / ``box`` / ``Ts`` the run's nominal vehicle,
    uncertainty box and period (DesignSpec ``params``, ``box``, ``Ts``); further keywords are
    :class:`DasSettings` fields, :class:`DesignSpec` fields (e.g. ``weights``, ``horizon``,
    grids), ``spec=``, ``settings=`` and ``schedule=`` objects; anything else is an error
    naming it. With a box that has an additive channel (``add_vy`` / ``add_r``) and without
    ``vx_grid`` or ``spec``, the default speed grid is refined (``vx_refine`` =
    :data:`DEFAULT_VX_REFINE`: 350 designs instead of 63, cached): the additive bound is sized
    for that model; and the rear-slip rows are constrained at the prediction steps
    k < :func:`default_rear_slip_steps` (11: k = 1..10; a horizon of at most 11 steps keeps
    every step) only (``rear_slip_steps``, ``docs/guarantee.md``)."""
    return _build("gcmpc", vehicle, box, Ts, config, nominal=False)


def make_nominal(vehicle: VehicleParams | None = None, box: Any = None, Ts: float | None = None,
                 **config: Any) -> GCMPCController:
    """Factory of "nominal": as "gcmpc" with the nominal tire (zero box, no uncertainty; the
    run's ``box`` is not used: the baseline ignores uncertainty by definition)."""
    return _build("nominal", vehicle, box, Ts, config, nominal=True)
