"""A GCMPC_DAS controller FMU (``GCMPC_DAS``, FMI 2.0 or 3.0, built by ``python -m
fmu_build.controller``) as a steering controller, stepped through fmpy like the plant FMU.

``FmuController(path, expected_key=, deadline=, deadline_clock=)``: the FMU at ``path``, its
schedule key (a string variable of its model description) compared with ``expected_key``
when given; ``deadline`` [s] (None: no budget) and ``deadline_clock`` ("cpu" / "wall") set its
parameters. By name, ``make_controller("fmu:<path>", vehicle=, box=, Ts=, **settings)`` builds
one through :mod:`fmu_build.controller.fmu_plugin`, which also checks its data against the
controller those settings give.

Each :meth:`FmuController.step` sets the inputs (vx, vy, r, delta_driver) at t, calls
doStep(t, Ts) and reads the command for [t, t + Ts] (the order of the Python bench). The FMU's
outputs are never NaN; the fields a step does not define (pass-through, rejected input) come back
as NaN in the :class:`SteeringCommand`, as from the Python controller.
"""

from __future__ import annotations

import contextlib
import math
import shutil
from pathlib import Path
from typing import Any

from gcmpc_fmu import das
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement

__all__ = ["FmuController"]

_VR = {"vx": 1, "vy": 2, "r": 3, "delta_driver": 4, "delta": 10, "Fyf_des": 11, "status": 12,
       "reason": 13, "slack": 14, "r_max": 15, "alpha_r_max": 16, "Fyf_max": 17,
       "cost_bound": 18, "solve_time": 19, "iterations": 20, "deadline": 30,
       "deadline_clock": 31}
_OUT_REAL = [_VR[k] for k in ("delta", "Fyf_des", "slack", "r_max", "alpha_r_max", "Fyf_max",
                              "cost_bound", "solve_time")]
_OUT_INT = [_VR["status"], _VR["reason"]]
_LOW = vocabulary.code_of(das.LOW_SPEED)


class FmuController:
    """A ``GCMPC_DAS`` FMU as a :class:`~gcmpc_fmu.controller.SteeringController`."""

    def __init__(self, path: str | Path, *, expected_key: str | None = None,
                 deadline: float | None = None, deadline_clock: str = "cpu") -> None:
        from fmpy import extract, read_model_description

        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"no controller FMU at {self.path} (build it: python -m "
                             "fmu_build.controller)")
        md = read_model_description(str(self.path))
        if md.modelName != "GCMPC_DAS" or md.coSimulation is None:
            raise ValueError(f"{self.path}: not a GCMPC_DAS co-simulation FMU")
        start = {v.name: v.start for v in md.modelVariables}
        self.schedule_key = str(start.get("schedule_key", ""))
        self.data_sha256 = str(start.get("data_sha256", ""))
        self.built_with: dict[str, Any] = {}  # the settings it was built with, as the run says
        if expected_key is not None and self.schedule_key != expected_key:
            raise ValueError(f"{self.path} holds the schedule {self.schedule_key[:16]}..., the run "
                             f"asks for {expected_key[:16]}... (another vehicle, box, period or "
                             "design field such as horizon): rebuild the FMU for it, or give "
                             "it the settings it was built with (e.g. --set horizon=7)")
        if deadline_clock not in ("cpu", "wall"):
            raise ValueError(f"deadline_clock must be 'cpu' or 'wall', got {deadline_clock!r}")
        if deadline is not None and not (math.isfinite(deadline) and 0 < deadline < 1):
            raise ValueError(f"deadline must be None or in (0, 1) s, got {deadline!r}")
        self.period = float(start["Ts"])
        self.name = f"fmu:{self.path}"
        self._deadline, self._clock = deadline, deadline_clock
        self._fmi3 = md.fmiVersion.startswith("3")
        self._dir = extract(str(self.path))
        kw = dict(guid=md.guid, unzipDirectory=self._dir,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="gcmpc_das")
        if self._fmi3:
            from fmpy.fmi3 import FMU3Slave

            self._fmu: Any = FMU3Slave(**kw)
            self._fmu.instantiate()
        else:
            from fmpy.fmi2 import FMU2Slave

            self._fmu = FMU2Slave(**kw)
            self._fmu.instantiate()
        self._init()

    def _init(self) -> None:
        f = self._fmu
        dl = 0.0 if self._deadline is None else float(self._deadline)
        clk = 1 if self._clock == "wall" else 0
        if self._fmi3:
            f.enterInitializationMode(startTime=0.0)
            f.setFloat64([_VR["deadline"]], [dl])
            f.setInt32([_VR["deadline_clock"]], [clk])
        else:
            f.setupExperiment(startTime=0.0)
            f.setReal([_VR["deadline"]], [dl])
            f.setInteger([_VR["deadline_clock"]], [clk])
            f.enterInitializationMode()
        f.exitInitializationMode()
        self._t = 0.0

    def reset(self) -> None:
        """A new run: the FMU reset and initialized again (its state forgotten)."""
        self._fmu.reset()
        self._init()

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        f = self._fmu
        try:
            u = [float(meas.vx), float(meas.vy), float(meas.r), float(delta_driver)]
        except (AttributeError, TypeError, ValueError):  # not a measurement: NaN, rejected
            u = [math.nan] * 4
        if self._fmi3:
            f.setFloat64([1, 2, 3, 4], u)
            f.doStep(currentCommunicationPoint=self._t, communicationStepSize=self.period)
            d, F, sl, rm, am, fm, cb, ts = f.getFloat64(_OUT_REAL)
            code, reason = f.getInt32(_OUT_INT)
        else:
            f.setReal([1, 2, 3, 4], u)
            f.doStep(currentCommunicationPoint=self._t, communicationStepSize=self.period)
            d, F, sl, rm, am, fm, cb, ts = f.getReal(_OUT_REAL)
            code, reason = f.getInteger(_OUT_INT)
        self._t += self.period
        why = das.REASONS[reason - 1] if reason > 0 else ""
        if code == _LOW or why == das.INVALID:  # no force, bounds or cost at such a step
            F = rm = am = fm = cb = math.nan
        return SteeringCommand(delta=d, Fyf_des=F, status=vocabulary.name_of(code), slack=sl,
                               r_max=rm, alpha_r_max=am, Fyf_max=fm, cost_bound=cb,
                               solve_time=ts, reason=why)

    def close(self) -> None:
        if getattr(self, "_fmu", None) is not None:
            try:
                try:  # Terminate is refused outside Step Mode (e.g. a failed initialization)
                    self._fmu.terminate()
                finally:
                    self._fmu.freeInstance()
            finally:
                self._fmu = None
                shutil.rmtree(self._dir, ignore_errors=True)

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()
