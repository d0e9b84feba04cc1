"""The "gcmpc-c" controller: the GCMPC DAS stepped in process by its exported, compiled C.

``make_controller("gcmpc-c", vehicle=, box=, Ts=, **settings)`` (a plugin of
:mod:`gcmpc_fmu.controllers`, declared in ``pyproject.toml``) builds the Python controller the
C export mirrors (``make_gcmpc(..., **C_SETTINGS)``: no backup solver, no terminal set; a
setting the C step does not implement is refused by name), exports its online data
(:func:`.export.export_controller`) and loads ``libgcmpc_das.so`` compiled for them from the
cache (:func:`.clib.cached_library`: ``<cache>/clib/<data sha256>/...``, the schedule cache's
folder; compiled once per schedule and build, reused by every later construction and by
concurrent workers). Each :meth:`GcmpcCController.step` is one ``gcmpc_das_step`` call through
ctypes on preallocated input / output structures: the same per-step algorithm as the Python
controller (equal within the solver's tolerance, ``docs/controller_fmu.md``), at C speed.

What the bench reads from the Python controller, it reads here too: ``name``, ``period``,
``schedule`` (the design report), ``settings``, ``spec``, ``prepare`` / ``reset``, the
:class:`~gcmpc_fmu.controller.SteeringCommand` (status, reason, slack, bounds, cost bound,
solve time on the deadline clock), ``reasons`` (count per reason since the reset, the deadline
rule's and the invalid-measurement rejection's included), ``last_design`` (the C design index
of the last step and its grid point, :meth:`design_point`) and :meth:`one_step_model` (the
design model of the last step for ``testbench.model_validity``; the driver-reference state it
needs is read from the C instance, ``gcmpc_das_xref``, before each step). Not available:
``rate_stats`` (the C step does not count its last guard's moves; asking raises an
AttributeError naming it) and a Clarabel backup / terminal sets (refused).
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

import numpy as np

from fmu_build.build import FmuBuildError
from fmu_build.controller.clib import CachedLibrary, CController, cached_library
from fmu_build.controller.export import ControllerData, export_controller, over_c_settings
from gcmpc_fmu import das
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement
from gcmpc_fmu.schedule import GridPoint, cache_dir

__all__ = ["NAME", "GcmpcCController", "make_gcmpc_c"]

NAME = "gcmpc-c"
_INVALID = das.REASONS.index(das.INVALID) + 1  # the C reason code (das.REASONS order, from 1)
_LOW = int(vocabulary.SolverStatus.PASSTHROUGH_LOW_SPEED)


class GcmpcCController:
    """A loaded ``libgcmpc_das`` of ``data`` (exported from ``twin``) as a
    :class:`~gcmpc_fmu.controller.SteeringController`. Units and signs as the Python controller
    (SI, ISO 8855; ``Fyf_des`` [N], bounds r_max [rad/s], alpha_r_max [rad], Fyf_max [N]).
    ``library.built`` says whether this construction compiled it."""

    name = NAME

    def __init__(self, twin: das.GCMPCController, data: ControllerData,
                 library: CachedLibrary) -> None:
        self.spec, self.settings, self.schedule = twin.spec, twin.settings, twin.schedule
        self.period: float = twin.period
        self.library = library
        self.terminal_missing: dict[tuple[float, float], str] = {}  # no terminal sets
        # the C design index -> its grid point (the exporter's order: feasible points, row-wise)
        self._points: list[GridPoint] = [gp for row in self.schedule.points for gp in row
                                         if gp.design is not None]
        sc = data.scalars
        self._s_F = float(sc["force_scale"])
        self._status = {int(s): vocabulary.name_of(s) for s in vocabulary.SolverStatus}
        self._reason = ("", *das.REASONS)
        self._c = CController(library.path)
        if self._c.data_sha256 != data.strings["data_sha256"]:
            raise FmuBuildError(f"{library.path} holds the data {self._c.data_sha256[:16]}..., "
                                f"not {data.strings['data_sha256'][:16]}...")
        self._c.set_deadline(self.settings.deadline, self.settings.deadline_clock)
        self.reset()

    @property
    def rate_stats(self) -> dict[str, Any]:
        raise AttributeError("gcmpc-c has no rate_stats: the C step does not count its rate "
                             "guard's moves (the Python controller 'gcmpc' does)")

    @property
    def cold_restarts(self) -> int:
        """Warm-started DAQP solves that failed and were solved again from the cold start since
        the last :meth:`reset` (``gcmpc_das_cold_restarts``; the Python controller's
        ``cold_restarts``)."""
        return self._c.cold_restarts

    def prepare(self) -> None:
        """Set every design's DAQP workspace up now (``gcmpc_das_prepare``), so that no step
        allocates or factorizes; the steps are the same as without it (a design's workspace is
        otherwise set up on its first solve)."""
        self._c.prepare()

    def reset(self) -> None:
        """A new run: the C instance reset (reference state, previous command, every warm
        start), ``reasons`` zeroed."""
        self._c.reset()
        self._model: tuple[int, tuple[float, ...], float] | None = None
        self.last_design = -1
        self.reasons: dict[str, int] = {}

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        """One control period (``gcmpc_das_step``); never raises on a measurement: a bad one
        (not a number, NaN, infinite, out of ``DasSettings``' ranges) is rejected by the C
        step (status "fallback", reason "invalid-measurement")."""
        try:
            vx, vy, r, dd = float(meas.vx), float(meas.vy), float(meas.r), float(delta_driver)
        except (AttributeError, TypeError, ValueError):  # not a measurement: NaN, rejected
            vx = vy = r = dd = math.nan
        xr0, xr1 = self._c.xref()  # the driver-reference state this step starts from (C's)
        o = self._c.step(vx, vy, r, dd)
        code, why = o.status, o.reason
        reason = self._reason[why]
        if why:
            self.reasons[reason] = self.reasons.get(reason, 0) + 1
        self.last_design = o.design
        if why == _INVALID or code == _LOW:  # no model step (C: no state update / the driver)
            self._model = None
        else:
            self._model = (o.design, (xr0, xr1, dd, vy, r, 1.0), o.Fyf_des / self._s_F)
        return SteeringCommand(delta=o.delta, Fyf_des=o.Fyf_des, status=self._status[code],
                               slack=o.slack, r_max=o.r_max, alpha_r_max=o.alpha_r_max,
                               Fyf_max=o.Fyf_max, cost_bound=o.cost_bound,
                               solve_time=o.solve_time, reason=reason)

    def design_point(self, index: int) -> GridPoint:
        """The grid point of C design ``index`` (e.g. :attr:`last_design`)."""
        return self._points[index]

    def one_step_model(self) -> dict[str, Any] | None:
        """The model of the last step's prediction, as
        :meth:`gcmpc_fmu.das.GCMPCController.one_step_model` (None after a pass-through or a
        rejected step, and after a reset)."""
        if self._model is None:
            return None
        di, x, u = self._model
        gp = self._points[di]
        assert gp.design is not None
        s = gp.design.system
        return {"F": s.F, "G": s.G, "H": s.H, "Ex": s.Ex, "Eu": s.Eu, "x": np.array(x),
                "u": np.array([u]), "rows": (3, 4), "names": ("vy", "r"),
                "W_box": gp.system.W_box}

    def close(self) -> None:
        self._c.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()


def make_gcmpc_c(vehicle: Any = None, box: Any = None, Ts: float | None = None,
                 **config: Any) -> GcmpcCController:
    """Factory of "gcmpc-c": the keywords of "gcmpc" (:func:`gcmpc_fmu.das.make_gcmpc`), the
    Python controller built with :data:`.export.C_SETTINGS` (a conflicting value, or a
    setting the exporter refuses, is a ``ValueError`` naming it); ``deadline`` /
    ``deadline_clock`` are the C step's compute budget. Compiles its library into
    ``<cache>/clib/`` on first use (``DasSettings.cache_dir``, else the schedule cache)."""
    try:
        merged = over_c_settings(config)
    except ValueError as exc:
        raise ValueError(f"gcmpc-c: {exc}") from None
    twin = das.make_gcmpc(vehicle, box, Ts, **merged)
    try:
        data = export_controller(twin)
    except ValueError as exc:
        raise ValueError(f"gcmpc-c: {exc}") from None
    st = twin.settings
    root = (Path(st.cache_dir) if st.cache_dir else cache_dir()) / "clib"
    return GcmpcCController(twin, data, cached_library(data, root))


make_gcmpc_c.takes_vehicle = True  # type: ignore[attr-defined]  # the registry's flag
