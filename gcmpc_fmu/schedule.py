"""Gain schedule of guaranteed-cost designs over (vx, alpha_hat_r), cached on disk.

The augmented system (:mod:`gcmpc_fmu.afi`) depends on the speed vx [m/s] and the rear-slip
linearization point alpha_hat_r [rad]. One GCMPC design (:func:`gcmpc_fmu.gcmpc.make_design`:
robust Riccati gains K_k, cost matrices P_k, offset weights, margins) is computed offline per grid
point, with the envelope rows of :mod:`gcmpc_fmu.envelope` normalized at that grid speed.

Selection per control step: the nearest grid speed and the nearest grid slip to the measured
rear slip (clamped to the grid). A grid point whose design is infeasible (the library raises
``GCMPCError``; e.g. with the slip window at 5 m/s and |alpha_hat| >= 2 deg) is kept with
``design=None`` and its error text, and the nearest feasible point is used instead. The
physical bounds are re-evaluated at the measured speed by the controller (``o`` per step), so
only the model is quantized.

Selection is O(1) per step: a bisection on each (short) grid and a table of the nearest
feasible point per grid cell, computed once.

Cache: ``$GCMPC_FMU_CACHE`` or ``~/.cache/gcmpc-fmu``, one pickle per :class:`DesignSpec`, named
by a SHA-256 of every parameter that enters the designs (vehicle, box, weights, horizon, Ts,
scales, grids, forms) and of the source code that computes them: the design modules of the
GCMPC library (:data:`_LIBRARY_DESIGN_MODULES`), this package's model modules and the design
functions of this module. The online solver (formulation, backends, ``mpc.py``) and the schedule
lookup never enter a design, so editing them keeps the cache.
"""

from __future__ import annotations

import bisect
import contextlib
import dataclasses
import hashlib
import inspect
import itertools
import math
import multiprocessing
import numbers
import os
import pickle
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcmpc_fmu.afi import STATE_NAMES, AugmentedSystem, augmented_system, slip_window
from gcmpc_fmu.envelope import (
    R_MAX_FORMS,
    ROW_NAMES,
    CostWeights,
    EnvelopeConstraints,
    envelope_constraints,
    tracking_cost,
)
from gcmpc_fmu.gcmpc import Design, GCMPCError, UncertainSystem, make_design
from gcmpc_fmu.gcmpc.margins import CHANNELS, MarginData, choose_theta, margin_data
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import TireEnvelope, UncertaintyBox, axle_envelopes
from gcmpc_fmu.vehicle import VehicleParams

CACHE_ENV = "GCMPC_FMU_CACHE"
DESIGN_JOBS_ENV = "GCMPC_DESIGN_JOBS"  # processes per schedule build (design_jobs)
_POOL_MIN_DESIGNS = 16  # below this a pool's start-up (~2 s per process) outweighs the designs
DEFAULT_VX_GRID = (5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 40.0)
DEFAULT_ALPHA_GRID_DEG = (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0)
_SOURCE_MODULES = ("uncertain_tire.py", "afi.py", "envelope.py", "tire.py", "vehicle.py")
# the library modules that compute a Design (make_design and what it calls)
_LIBRARY_DESIGN_MODULES = ("design.py", "riccati.py", "margins.py", "lmi.py", "system.py")
ERROR_GAINS = ("theta", "tube")  # DesignSpec.error_gain
REAR_SLIP_FORMS = ("tan", "angle")  # DesignSpec.rear_slip (gcmpc_fmu.afi)
# the candidate error gains of error_gain="tube": theta K_k on the library's grid, and the
# rear-slip LQR gains of these input weights (normalized rear-slip row, input in kN)
TUBE_THETAS = tuple(float(t) for t in np.linspace(0.05, 1.0, 20))
TUBE_SLIP_WEIGHTS = (3e-3, 1e-2, 3e-2, 1e-1, 3e-1)
# the rear-slip rows (envelope.ROW_NAMES) and the (vy, r) state columns (afi.STATE_NAMES) that
# with_row_steps and tube_margins use as the literals [:2] / Mx[:, 3] > 0 and 3:5: their source
# enters the design cache key (_source_fingerprint), so they are checked here against the names
# (a reordering fails at import) instead of being rewritten (which would change every key)
REAR_SLIP_ROWS = (ROW_NAMES.index("alpha_r+"), ROW_NAMES.index("alpha_r-"))
VY_R_STATES = slice(STATE_NAMES.index("vy"), STATE_NAMES.index("r") + 1)
if REAR_SLIP_ROWS != (0, 1) or (VY_R_STATES.start, VY_R_STATES.stop) != (3, 5):
    raise ImportError(f"schedule.with_row_steps / tube_margins assume the rear-slip rows (0, 1) "
                      f"and the (vy, r) states 3:5, got {REAR_SLIP_ROWS} and {VY_R_STATES}")


@dataclass(frozen=True)
class DesignSpec:
    """Every parameter that enters the offline designs.

    ``box``: the tire uncertainty (zero width and ``uncertain=False`` for the nominal baseline);
    ``horizon`` N; ``Ts`` [s]; ``force_scale`` [N per input unit]; ``rear_slip`` see
    :mod:`gcmpc_fmu.afi`; ``r_max_form`` see :mod:`gcmpc_fmu.envelope`; ``vx_grid`` [m/s];
    ``alpha_grid_deg`` [deg]; ``eps_fraction`` the S-procedure multiplier as a fraction of its
    upper limit; ``slip_window_deg`` d [deg] (None: off): the notes' sound extension, rear
    stiffness bounded over [alpha_hat - d, alpha_hat + d] x W and |alpha_r - alpha_hat| <= d
    constrained along the horizon (d should exceed half the alpha grid spacing).
    ``vx_cell``: each design covers every speed of its grid cell (:func:`vx_cells`) with two
    more uncertainty channels (:func:`gcmpc_fmu.afi.augmented_system`), so the one-step
    prediction set holds at the measured speed, not only at the grid speed. ``vx_refine``
    (None: off): designs at more speeds between those of ``vx_grid``
    (:attr:`design_vx_grid`), each spacing at most this fraction of its lower speed.
    The box's additive bounds (``box.add_vy``, ``box.add_r``) enter every design as the
    library's additive channel W (:func:`gcmpc_fmu.afi.additive_matrices`).
    ``error_gain``: the error feedback of the margins (the tube), "theta" (the library's
    theta K_k, theta minimizing the sum of the row-normalized margins) or "tube"
    (:func:`tube_margins`: the candidate gain whose widest row of the tube is the narrowest).
    ``rear_slip_steps`` (None: off): the rear-slip rows are constrained at the prediction
    steps k < rear_slip_steps only (the design's ``row_steps``; the yaw-rate and front-force
    rows at every step): at the far steps their tube is as wide as the bound itself
    (``docs/guarantee.md``, "Where the slack is used").
    ``tube_channels``: the uncertainty's structure the margins use, "block" (the library's
    ||D||_2 <= 1 and the additive ball) or "box" (the vehicle's own: each tire channel
    |delta_i| <= 1 and the additive box ``W_box``, per channel; :func:`box_margins`).
    """

    params: VehicleParams = field(default_factory=VehicleParams)
    box: UncertaintyBox = field(default_factory=UncertaintyBox)
    weights: CostWeights = field(default_factory=CostWeights)
    horizon: int = 15
    Ts: float = 0.02
    force_scale: float = 1000.0
    rear_slip: str = "tan"
    r_max_form: str = "sustainable"
    uncertain: bool = True
    vx_grid: tuple[float, ...] = DEFAULT_VX_GRID
    alpha_grid_deg: tuple[float, ...] = DEFAULT_ALPHA_GRID_DEG
    eps_fraction: float = 0.95
    slip_window_deg: float | None = None
    vx_cell: bool = False
    vx_refine: float | None = None
    error_gain: str = "theta"
    rear_slip_steps: int | None = None
    tube_channels: str = "block"

    def __post_init__(self) -> None:
        ks = self.rear_slip_steps
        if ks is not None and not (isinstance(ks, int) and 2 <= ks <= self.horizon):
            raise ValueError(f"rear_slip_steps must be None or a step in [2, horizon], got "
                             f"{ks!r}")
        if self.tube_channels not in CHANNELS:
            raise ValueError(f"tube_channels must be one of {CHANNELS}, got "
                             f"{self.tube_channels!r}")
        if self.error_gain not in ERROR_GAINS:
            raise ValueError(f"error_gain must be one of {ERROR_GAINS}, got {self.error_gain!r}")
        rf = self.vx_refine
        if rf is not None and not (isinstance(rf, int | float) and 0.0 < rf < 1.0):
            raise ValueError(f"vx_refine must be None or a relative spacing in (0, 1), got {rf!r}")
        vg = tuple(float(v) for v in self.vx_grid)
        ag = tuple(float(a) for a in self.alpha_grid_deg)
        bad = any(not (math.isfinite(v) and v > 0) for v in vg)
        if not vg or bad or list(vg) != sorted(set(vg)):
            raise ValueError(f"vx_grid must be strictly increasing positive speeds, got {vg}")
        if not ag or list(ag) != sorted(set(ag)) or any(abs(a) >= 20.0 for a in ag):
            raise ValueError(f"alpha_grid_deg must be strictly increasing, |a| < 20, got {ag}")
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {self.horizon!r}")
        object.__setattr__(self, "vx_grid", vg)
        object.__setattr__(self, "alpha_grid_deg", ag)

    @property
    def design_vx_grid(self) -> tuple[float, ...]:
        """The speeds [m/s] of the designs: ``vx_grid``, and with ``vx_refine`` = s more speeds
        in between, evenly spaced in each interval, so that no spacing exceeds s times its
        lower speed (the model's speed at most s/2 of the measured one off)."""
        g = self.vx_grid
        if self.vx_refine is None:
            return g
        out = [g[0]]
        for lo, hi in itertools.pairwise(g):
            k = max(1, math.ceil((hi - lo) / (self.vx_refine * lo) - 1e-9))
            out += [lo + (hi - lo) * i / k for i in range(1, k)] + [hi]
        return tuple(round(v, 6) for v in out)

    def key(self) -> str:
        """Hex SHA-256 of the spec and of the source code computing the designs."""
        h = hashlib.sha256()
        fields_ = dataclasses.asdict(self)
        for name in ("add_vy", "add_r"):  # no additive channel: the key of a box without one
            if fields_["box"][name] == 0.0:
                del fields_["box"][name]
        if fields_["vx_refine"] is None:  # the key of a spec without the field
            del fields_["vx_refine"]
        if fields_["error_gain"] == "theta":  # the key of a spec without the field
            del fields_["error_gain"]
        if fields_["rear_slip_steps"] is None:  # the key of a spec without the field
            del fields_["rear_slip_steps"]
        if fields_["tube_channels"] == "block":  # the key of a spec without the field
            del fields_["tube_channels"]
        h.update(repr(fields_).encode())
        h.update(_source_fingerprint().encode())
        return h.hexdigest()


def _check_spec_types(spec: DesignSpec) -> None:
    """Each field of ``spec`` of its type, by name (``ValueError``, as the class's own checks;
    not ``GCMPCError``, which the build reads as an infeasible grid point): a campaign's
    ``[controller_config.gcmpc]`` gives values as typed, and ``uncertain = "false"`` is truthy,
    ``horizon = true`` one step, ``vx_grid = ["5"]`` was read as 5.0 m/s. So the flags are
    real bools, the numbers real finite numbers (a bool is not one), the forms known names;
    the ranges of the grids and steps stay with :meth:`DesignSpec.__post_init__`."""
    def real(v: object) -> bool:
        return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)

    def bad(name: str, expected: str) -> ValueError:
        return ValueError(f"{name} must be {expected}, got {getattr(spec, name)!r}")

    for name, cls in (("params", VehicleParams), ("box", UncertaintyBox),
                      ("weights", CostWeights)):
        if not isinstance(getattr(spec, name), cls):
            raise bad(name, f"of type {cls.__name__}")
    if isinstance(spec.horizon, bool | np.bool_):
        raise bad("horizon", "a positive integer")
    for name in ("Ts", "force_scale"):
        v = getattr(spec, name)
        if not (real(v) and math.isfinite(v) and v > 0):
            raise bad(name, "a finite number > 0")
    if not (real(spec.eps_fraction) and 0.0 < spec.eps_fraction < 1.0):
        raise bad("eps_fraction", "a number in (0, 1) (a fraction of the multiplier's limit)")
    sw = spec.slip_window_deg
    if sw is not None and not (real(sw) and math.isfinite(sw) and sw > 0):
        raise bad("slip_window_deg", "None or a finite number of degrees > 0")
    if spec.vx_refine is not None and not real(spec.vx_refine):
        raise bad("vx_refine", "None or a number")
    for name in ("uncertain", "vx_cell"):
        if not isinstance(getattr(spec, name), bool | np.bool_):
            raise bad(name, "true or false")
    forms = {"rear_slip": REAR_SLIP_FORMS, "r_max_form": R_MAX_FORMS}
    for name, known in forms.items():
        if not (isinstance(getattr(spec, name), str) and getattr(spec, name) in known):
            raise bad(name, f"one of {known}")
    for name in ("vx_grid", "alpha_grid_deg"):
        v = getattr(spec, name)
        if not (isinstance(v, tuple | list | np.ndarray)
                and all(real(x) and math.isfinite(x) for x in v)):
            raise bad(name, "a list of finite numbers")


# The type checks run before the class's own __post_init__. They are hooked here, outside the
# class body, on purpose: the class's source enters every design's cache key
# (_source_fingerprint), and a check that only refuses a spec changes no design (nor any value
# of a spec it accepts), so it must not invalidate the cached schedules (and the exported FMUs).
_range_checks = DesignSpec.__post_init__


def _checked_post_init(self: DesignSpec) -> None:
    _check_spec_types(self)
    _range_checks(self)


DesignSpec.__post_init__ = _checked_post_init  # type: ignore[method-assign]


def design_sources() -> list[Path]:
    """The source files that enter the cache key: the library's design modules and the model
    modules (the online solver and the lookup are not among them)."""
    import gcmpc_fmu.gcmpc as lib

    lib_dir = Path(lib.__file__).parent
    pkg = Path(__file__).parent
    return [lib_dir / name for name in _LIBRARY_DESIGN_MODULES] + \
        [pkg / name for name in _SOURCE_MODULES]


def _source_fingerprint() -> str:
    """Hash of the source that computes a design: :func:`design_sources` and this module's
    design functions (not the online solver, not the lookup)."""
    h = hashlib.sha256()
    for f in design_sources():
        if f.exists():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    for fn in (compute_design, finish_design, with_row_steps, tube_width, tube_margins,
               box_margins, _grid_row, DesignSpec):
        h.update(inspect.getsource(fn).encode())
    return h.hexdigest()


def cache_dir() -> Path:
    """The cache directory: $GCMPC_FMU_CACHE or ~/.cache/gcmpc-fmu."""
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "gcmpc-fmu"


def compute_design(spec: DesignSpec, system: AugmentedSystem,
                   cons: EnvelopeConstraints) -> Design:
    """One GCMPC design (a picklable :class:`gcmpc_fmu.gcmpc.Design`) at a grid point."""
    cost = tracking_cost(spec.weights, spec.force_scale)
    H = system.H
    if not (np.any(system.Ex) or np.any(system.Eu)):
        # Nominal: give H = 0 as well (no uncertainty channel at all: nothing to propagate in
        # the margins; also needed by the library before ef52c8e, whose recursion failed at
        # eps = inf for H != 0 with Ex = Eu = 0).
        H = np.zeros_like(H)
    usys = UncertainSystem(system.F, system.G, H, system.Ex, system.Eu, system.W)
    d = make_design(usys, cost.Q, cost.R, spec.horizon, cons.Mx, cons.Mu,
                    cons.o_at(system.vx),
                    eps_fraction=spec.eps_fraction)
    return finish_design(spec, system, d)


# the DesignSpec fields that finish_design applies to the library's design (they change the
# margins and the row horizon only, never K, P, eps): rederive_schedule may swap them
MARGIN_FIELDS = ("tube_channels", "error_gain", "rear_slip_steps")


def finish_design(spec: DesignSpec, system: AugmentedSystem, d: Design) -> Design:
    """The library's design ``d`` (``make_design``, its theta margins for the full block) with
    the spec's margin fields (:data:`MARGIN_FIELDS`): the per-channel tube, the tube error
    gain, the row horizon."""
    usys = d.system
    if spec.tube_channels == "box" and not usys.is_nominal:
        d = dataclasses.replace(d, margins=box_margins(d, system.W_box))
    if spec.error_gain == "tube" and not usys.is_nominal:
        W_box = system.W_box if spec.tube_channels == "box" else None
        d = dataclasses.replace(d, margins=tube_margins(d, spec.tube_channels, W_box))
    return with_row_steps(spec, d)


def rederive_schedule(base: GainSchedule, spec: DesignSpec) -> GainSchedule:
    """The schedule of ``spec`` from the designs of ``base``, whose spec may differ from it in
    :data:`MARGIN_FIELDS` only and has their defaults but ``rear_slip_steps``: each design's
    nominal part (K, P, eps and the library's theta margins) is that of ``make_design``, so
    :func:`finish_design` on it gives the design ``build_schedule(spec)`` computes, without
    the nominal part's cost (a measurement tool: the margins of another structure on a cached
    schedule)."""
    b = base.spec
    nominal_fields = {f.name: getattr(b, f.name) for f in dataclasses.fields(b)
                      if f.name not in MARGIN_FIELDS}
    if dataclasses.replace(spec, **nominal_fields) != spec:
        raise ValueError("rederive_schedule: the specs differ outside MARGIN_FIELDS")
    if b.tube_channels != "block" or b.error_gain != "theta":
        raise ValueError("rederive_schedule needs a base with the library's margins "
                         "(tube_channels='block', error_gain='theta')")
    points = [[dataclasses.replace(gp, design=None if gp.design is None else finish_design(
        spec, gp.system, dataclasses.replace(gp.design, row_steps=None))) for gp in row]
        for row in base.points]
    return GainSchedule(spec, base.front, base.rear, points, 0.0, 0)


def box_margins(design: Design, W_box: np.ndarray | None) -> MarginData:
    """The per-channel margins (``margin_data(..., channels="box")``) of ``design``: the
    vehicle's uncertainty is the diagonal box of its tire channels, and ``W_box`` (None: no
    additive channel) its additive box (:func:`gcmpc_fmu.afi.additive_matrices`, inside the
    ball of the system's W). theta is chosen on the library's grid by the library's score of
    these margins (``choose_theta``); the nominal part (K, P, eps) is the design's."""
    s = design.system
    W = s.W if s.has_additive else None
    return choose_theta(s.F, s.G, s.H, s.Ex, s.Eu, design.K, design.Lbar, design.Mx, design.Mu,
                        W=W, channels="box", W_box=W_box if W is not None else None)


def with_row_steps(spec: DesignSpec, d: Design) -> Design:
    """``d`` with the row horizon of ``spec.rear_slip_steps`` on its rear-slip rows (the rows
    of Mx on vy - b r: ``envelope.ROW_NAMES`` 0, 1), the others at every step."""
    if spec.rear_slip_steps is None:
        return d
    steps = np.full(d.Mx.shape[0], d.N)
    steps[:2] = spec.rear_slip_steps
    return dataclasses.replace(d, row_steps=steps)


def tube_width(design: Design, md: MarginData) -> float:
    """The widest row of the tube: max over steps k and rows i of the tightening at the
    disturbance bound phi_k = 1 per step (1 kN of uncertain force), relative to |o_i|."""
    t = md.tightening(np.ones(design.N))
    o = np.abs(design.o)
    o[o == 0] = 1.0
    return float(np.max(t / o[None, :]))


def tube_margins(design: Design, channels: str = "block",
                 W_box: np.ndarray | None = None) -> MarginData:
    """The margins of the error gain with the narrowest tube (:func:`tube_width`) among: the
    design's own (the library's theta choice), theta K_k for theta in :data:`TUBE_THETAS`, and
    the constant gains on (vy, r) of the discrete LQR of the error that weights the rear-slip
    row (Mx_alpha e)^2 against w_u u^2, w_u in :data:`TUBE_SLIP_WEIGHTS` (the front force
    steers the rear slip only through the yaw rate: a gain aimed at it, not at the tracking).

    The margins are those of :func:`gcmpc_fmu.gcmpc.margins.margin_data` for that gain: sound
    for any error gain (the error policy u = -K z + v - Kt e, ``docs/gcmpc.md``), with the cost
    correction of K - Kt. Only the tube changes: the nominal gains K, P and eps are the
    design's. ``channels`` / ``W_box``: those of ``margin_data`` (the tube of
    ``DesignSpec.tube_channels``; the design's own margins must be of the same kind)."""
    import scipy.linalg as sla

    s = design.system
    W = s.W if s.has_additive else None
    best, best_w = design.margins, tube_width(design, design.margins)

    def consider(md: MarginData) -> None:
        nonlocal best, best_w
        w = tube_width(design, md)
        if np.isfinite(w) and w < best_w * (1 - 1e-9):
            best, best_w = md, w

    for th in TUBE_THETAS:
        consider(margin_data(s.F, s.G, s.H, s.Ex, s.Eu, design.K, design.Lbar, design.Mx,
                             design.Mu, th, W, channels=channels, W_box=W_box))
    rows = np.flatnonzero(design.Mx[:, 3] > 0)[:1]  # the rear-slip row +(vy - b r)
    if rows.size:
        m_row = design.Mx[rows[0], 3:5]
        Fs, Gs = s.F[3:5, 3:5], s.G[3:5]
        for wu in TUBE_SLIP_WEIGHTS:
            try:
                P = sla.solve_discrete_are(Fs, Gs, np.outer(m_row, m_row) + 1e-9 * np.eye(2),
                                           np.array([[wu]]))
            except (np.linalg.LinAlgError, ValueError):
                continue
            Kt = np.zeros_like(design.K)
            Kt[:, :, 3:5] = np.linalg.solve(wu + Gs.T @ P @ Gs, Gs.T @ P @ Fs)
            consider(margin_data(s.F, s.G, s.H, s.Ex, s.Eu, design.K, design.Lbar, design.Mx,
                                 design.Mu, 1.0, W, Kt=Kt, channels=channels, W_box=W_box))
    return best


@dataclass
class GridPoint:
    """One scheduled design with the model and constraints it was built from."""

    vx: float
    alpha_hat_r: float
    system: AugmentedSystem
    constraints: EnvelopeConstraints
    design: Design | None  # None: the design is infeasible at this point (see ``error``)
    error: str = ""


@dataclass
class GainSchedule:
    """The designs on the (vx, alpha_hat_r) grid; ``points[i][j]`` at vx_grid[i], alpha_grid[j]."""

    spec: DesignSpec
    front: TireEnvelope
    rear: TireEnvelope
    points: list[list[GridPoint]]
    build_time: float  # s, offline design time of the grid (0 when nothing was computed)
    n_designs: int

    @property
    def vx_grid(self) -> np.ndarray:
        """The designs' speeds [m/s] (:attr:`DesignSpec.design_vx_grid`)."""
        return np.asarray(self.spec.design_vx_grid)

    @property
    def alpha_grid(self) -> np.ndarray:
        """Rear-slip grid [rad]."""
        return np.radians(np.asarray(self.spec.alpha_grid_deg))

    def _nearest(self, i: int, j: int) -> GridPoint:
        """Point (i, j), or the nearest feasible one: same speed first, then other speeds
        (a table built on first use)."""
        table = self.__dict__.get("_nearest_table")
        if table is None:
            table = self._nearest_table = self._build_nearest()
        return table[i][j]

    def _build_nearest(self) -> list[list[GridPoint]]:
        ni, nj = len(self.points), len(self.points[0])
        feas = [(ii, jj) for ii in range(ni) for jj in range(nj)
                if self.points[ii][jj].design is not None]
        if not feas:
            raise RuntimeError("no feasible design in the schedule")
        out = []
        for i in range(ni):
            row = []
            for j in range(nj):
                _, _, ii, jj = min((abs(ii - i), abs(jj - j), ii, jj) for ii, jj in feas)
                row.append(self.points[ii][jj])
            out.append(row)
        return out

    def __getstate__(self) -> dict:
        st = self.__dict__.copy()
        st.pop("_nearest_table", None)  # derived: rebuilt on first use
        st.pop("_grids", None)
        return st

    def _grid_lists(self) -> tuple[list[float], list[float]]:
        g = self.__dict__.get("_grids")
        if g is None:
            g = self._grids = ([float(v) for v in self.spec.design_vx_grid],
                               [math.radians(a) for a in self.spec.alpha_grid_deg])
        return g

    def select(self, vx: float, alpha_r: float) -> GridPoint:
        """Nearest feasible grid design to speed vx [m/s] and rear slip alpha_r [rad] (both
        clamped to the grid)."""
        if not (math.isfinite(vx) and math.isfinite(alpha_r)):
            raise ValueError(f"vx and alpha_r must be finite, got {vx!r}, {alpha_r!r}")
        gv, ga = self._grid_lists()
        return self._nearest(nearest_index(gv, vx), nearest_index(ga, alpha_r))

    def blend(self, vx: float, alpha_r: float, band_vx: float,
              band_alpha: float) -> list[tuple[GridPoint, float]]:
        """Grid points and convex weights (summing to 1) around (vx [m/s], alpha_r [rad])."""
        if not (math.isfinite(vx) and math.isfinite(alpha_r)):
            raise ValueError(f"vx and alpha_r must be finite, got {vx!r}, {alpha_r!r}")
        gv, ga = self._grid_lists()
        wv = blend_weights_1d(gv, vx, band_vx)
        wa = blend_weights_1d(ga, alpha_r, band_alpha)
        return [(self._nearest(i, j), a * b) for i, a in wv for j, b in wa]


def nearest_index(grid: list[float], x: float) -> int:
    """Index of the grid point nearest to x (a sorted list; ties to the lower index, as
    ``argmin(|grid - x|)``)."""
    k = bisect.bisect_left(grid, x)
    if k == 0:
        return 0
    if k == len(grid):
        return k - 1
    return k if grid[k] - x < x - grid[k - 1] else k - 1


def blend_weights_1d(grid: list[float] | np.ndarray, x: float,
                     band: float) -> list[tuple[int, float]]:
    """Nearest grid index with weight 1, or two neighbours near a cell boundary.

    Within ``band`` of the midpoint between the nearest point i and its neighbour j on the side
    of x, the weights ramp linearly from (1, 0) at distance ``band`` to (1/2, 1/2) at the
    midpoint, so the weights are continuous in x. ``band = 0``: nearest only.
    """
    g = grid if isinstance(grid, list) else [float(v) for v in grid]
    i = nearest_index(g, x)
    if band <= 0.0 or len(g) == 1:
        return [(i, 1.0)]
    j = i + 1 if x > g[i] else i - 1
    if j < 0 or j >= len(g):
        return [(i, 1.0)]
    dist = abs(x - 0.5 * (g[i] + g[j]))
    if dist >= band:
        return [(i, 1.0)]
    wi = 0.5 + 0.5 * dist / band
    return [(i, wi), (j, 1.0 - wi)]


def vx_cells(grid: tuple[float, ...]) -> list[tuple[float, float]]:
    """The speed cell [m/s] of each grid speed under nearest-point selection: from the midpoint
    with the lower neighbour to the midpoint with the upper one; the end cells extend by the
    same half spacing beyond the end points (a single point: +-25 %)."""
    g = list(grid)
    if len(g) == 1:
        return [(0.75 * g[0], 1.25 * g[0])]
    mids = [0.5 * (a + b) for a, b in itertools.pairwise(g)]
    lo = [g[0] - (mids[0] - g[0]), *mids]
    hi = [*mids, g[-1] + (g[-1] - mids[-1])]
    return [(max(a, 1e-3), b) for a, b in zip(lo, hi, strict=True)]


def _grid_row(spec: DesignSpec, i: int, front: TireEnvelope, rear: TireEnvelope,
              cell: tuple[float, float]) -> list[GridPoint]:
    """The grid points of the design speed ``spec.design_vx_grid[i]`` [m/s] (its speed cell
    ``cell``), one per rear-slip grid value."""
    vx = spec.design_vx_grid[i]
    d = None if spec.slip_window_deg is None else math.radians(spec.slip_window_deg)
    row = []
    for a_deg in spec.alpha_grid_deg:
        ah = math.radians(a_deg)
        win = None if d is None else slip_window(rear, ah, d)
        cons = envelope_constraints(spec.params, front, rear, vx, spec.force_scale,
                                    spec.r_max_form, win)
        system = augmented_system(spec.params, front, rear, vx, ah, spec.Ts,
                                  spec.force_scale, spec.rear_slip, spec.uncertain, win,
                                  cell if spec.vx_cell else None, spec.box.additive)
        try:
            row.append(GridPoint(vx, ah, system, cons, compute_design(spec, system, cons)))
        except GCMPCError as exc:
            row.append(GridPoint(vx, ah, system, cons, None, str(exc)))
    return row


def design_jobs(jobs: int | None = None) -> int:
    """The number of processes that compute the designs of one schedule: ``jobs``, else
    ``$GCMPC_DESIGN_JOBS`` (default 1: in process). More than one uses a process pool of the
    "spawn" start method, so a script that builds a schedule needs the usual
    ``if __name__ == "__main__":`` guard."""
    if jobs is None:
        env = os.environ.get(DESIGN_JOBS_ENV, "1").strip()
        try:
            jobs = int(env)
        except ValueError:
            raise ValueError(f"${DESIGN_JOBS_ENV} must be a positive integer, "
                             f"got {env!r}") from None
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"design jobs must be a positive integer, got {jobs!r}")
    return jobs


def _one_blas_thread() -> None:
    """Pool initializer: the designs' small matrices on one BLAS thread per process (as
    :func:`gcmpc_fmu.threads.single_blas_thread` in process), so that a design's arithmetic
    does not depend on the number of jobs."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def build_schedule(spec: DesignSpec, jobs: int | None = None) -> GainSchedule:
    """Compute every design of ``spec`` (no cache), one speed row of the grid per task on
    :func:`design_jobs` processes. Each design is computed by the same code in either case, so
    the schedule does not depend on ``jobs`` (``tests/test_schedule.py``)."""
    front, rear = axle_envelopes(spec.params, spec.box)
    t0 = time.perf_counter()
    grid = spec.design_vx_grid
    cells = vx_cells(grid)
    jobs = min(design_jobs(jobs), len(grid))
    rows = range(len(grid))
    if jobs > 1 and len(grid) * len(spec.alpha_grid_deg) >= _POOL_MIN_DESIGNS:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_one_blas_thread) as ex:
            points = list(ex.map(_grid_row, itertools.repeat(spec), rows,
                                 itertools.repeat(front), itertools.repeat(rear), cells))
    else:  # on one BLAS thread as in the pool's processes
        with single_blas_thread():
            points = [_grid_row(spec, i, front, rear, cells[i]) for i in rows]
    if all(gp.design is None for r in points for gp in r):
        raise GCMPCError(f"no feasible design on the grid; first error: {points[0][0].error}")
    n = len(grid) * len(spec.alpha_grid_deg)
    return GainSchedule(spec, front, rear, points, time.perf_counter() - t0, n)


def load_schedule(spec: DesignSpec, directory: Path | None = None,
                  use_cache: bool = True, jobs: int | None = None) -> GainSchedule:
    """The schedule of ``spec`` from the disk cache, computing and storing it when missing
    (``jobs``: :func:`design_jobs`).

    A loaded schedule has ``n_designs == 0`` and ``build_time == 0``. An unreadable cache file is
    recomputed (and overwritten). Processes that miss the same schedule at once compute it once:
    the first takes a lock file next to the cache file, the others wait for it and load its
    result.
    """
    _refuse_in_spawn_bootstrap()
    if not use_cache:
        return build_schedule(spec, jobs)
    d = Path(directory) if directory is not None else cache_dir()
    path = d / f"schedule-{spec.key()[:32]}.pkl"
    sched = _read_cached(path, spec)
    if sched is not None:
        return sched
    d.mkdir(parents=True, exist_ok=True)
    with _exclusive(path.with_suffix(".lock")):
        sched = _read_cached(path, spec)  # written by the process that held the lock
        if sched is not None:
            return sched
        sched = build_schedule(spec, jobs)
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(sched, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)  # atomic: a reader sees no file or one complete file
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return sched


def _refuse_in_spawn_bootstrap() -> None:
    """Refuse a schedule load while a "spawn" process imports its parent's main module (a
    script without the ``if __name__ == "__main__":`` guard that builds a schedule on a pool,
    :func:`design_jobs`): such a child would wait for the lock its parent holds, and the
    parent for the child, forever. The check is multiprocessing's own
    (``spawn._check_not_importing_main``); the child's error breaks the parent's pool, which
    then raises instead of hanging."""
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError("load_schedule was called while a spawned process imports its "
                           "parent's main module: guard the script's top level with "
                           "`if __name__ == \"__main__\":` (the schedule is built on a "
                           f"process pool when ${DESIGN_JOBS_ENV} > 1)")


def _read_cached(path: Path, spec: DesignSpec) -> GainSchedule | None:
    """The schedule of ``spec`` in ``path``; None when missing, unreadable or of another spec."""
    if not path.exists():
        return None
    try:
        with path.open("rb") as fh:
            sched = pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
        return None
    if not (isinstance(sched, GainSchedule) and sched.spec == spec):
        return None
    sched.n_designs, sched.build_time = 0, 0.0
    return sched


@contextlib.contextmanager
def _exclusive(lock: Path) -> Iterator[None]:
    """Hold an exclusive advisory lock on the file ``lock`` (POSIX ``flock``; released when the
    process ends, so a killed build leaves no stale lock). Without ``fcntl`` (Windows): no
    lock, and concurrent misses each compute the schedule."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with lock.open("a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
