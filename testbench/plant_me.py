"""A Model Exchange plant FMU (FMI 2.0 or 3.0), integrated by the bench between communication
points.

Same interface as :class:`~testbench.plant.FmuPlant` (``start``, ``outputs``, ``set_input``,
``step(t, h)``, ``close``, ``info``, ``messages``, ``has_tire_inputs``, ``output_roles``); the
difference is who integrates: here the bench does, with SUNDIALS CVode (BDF, dense Jacobian by
finite differences, through ``fmpy.sundials``) at relative tolerance ``rtol`` and absolute
tolerance ``rtol * nominal`` per state.

One ``step(t, h)``:

1. the queued inputs are set (zero-order hold over the step, as for co-simulation) and, since an
   input jump is a discontinuity of the right-hand side, the integrator is restarted at ``t``;
2. CVode integrates towards ``min(t + h, next time event)``, stopping at a root of any event
   indicator (a **state event**);
3. after each return ``completedIntegratorStep`` may ask for a **step event**; at
   ``t >= nextEventTime`` a **time event** is due;
4. on any event the FMU goes to event mode, ``newDiscreteStates`` (FMI 2) /
   ``updateDiscreteStates`` (FMI 3) is iterated until it needs no more (``terminateSimulation`` is
   an error), the continuous states are re-read when the FMU says they changed, and the
   integrator is restarted from the new state;
5. the loop ends exactly on ``t + h`` (``setTime(t + h)``) and the FMU stays in continuous-time
   mode, where the outputs are read.

The inputs are set and the outputs read through the same preallocated ctypes calls as the
co-simulation plant (:class:`testbench.plant_cs.FmuCalls`). This module imports the
co-simulation plant it extends, never the registry :mod:`testbench.plant`.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from fmpy.sundials import CVodeSolver

from testbench.plant_cs import FmuPlant, PlantError, fmi2_callbacks
from testbench.plant_interface import PlantInterface

MAX_EVENT_ITERATIONS = 100
MAX_EVENTS_PER_STEP = 1000


class _HeldInputs:
    """fmpy's CVode wrapper re-applies an input signal in its root function; the bench holds its
    inputs over the step (already set in the FMU), so there is nothing to apply."""

    def apply(self, t: float) -> None:
        return None


class MePlant(FmuPlant):
    """One instance of an FMI 2.0 or 3.0 Model Exchange FMU, integrated with CVode by the
    bench."""

    kind = "model exchange"

    def __init__(
        self,
        path: str | Path,
        interface: PlantInterface | None = None,
        parameters: dict[str, float | bool] | None = None,
        instance_name: str = "plant",
        validate: bool = True,
        rtol: float = 1e-8,
        max_step: float = float("inf"),
    ) -> None:
        if not (0.0 < rtol < 1.0):
            raise ValueError(f"rtol = {rtol}: must be in (0, 1)")
        self.rtol = rtol
        self.max_step = max_step
        self._solver: Any = None
        self._discrete_update: Any = None  # newDiscreteStates / updateDiscreteStates
        self._next_time_event: float | None = None
        self.event_counts = {"state": 0, "step": 0, "time": 0}
        super().__init__(path, interface=interface, parameters=parameters,
                         instance_name=instance_name, validate=validate)

    def _check_kind(self) -> None:
        if self.md.modelExchange is None:
            raise PlantError(f"{self.path} has no Model Exchange interface")

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self, t0: float = 0.0, role_parameters: dict[str, float] | None = None) -> None:
        """Instantiate, set parameters and inputs, initialize, run the initial event iteration
        and set up the integrator at ``t0``."""
        md = self.md
        fmi3 = not md.fmiVersion.startswith("2")
        self.t = t0
        try:
            kwargs = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                          modelIdentifier=md.modelExchange.modelIdentifier,
                          instanceName=self.instance_name)
            if fmi3:
                from fmpy.fmi3 import FMU3Model

                def log3(env: Any, status: int, cat: bytes, msg: bytes) -> None:
                    self._log(status, cat, msg)

                fmu: Any = FMU3Model(**kwargs)
                fmu.instantiate(logMessage=log3, loggingOn=False)
                self._fmu = fmu
                self._set_parameters(role_parameters)
                fmu.enterInitializationMode(startTime=t0)
                fmu.setFloat64(self._in_vr, self._c_in[:])
                self._discrete_update = fmu.updateDiscreteStates
                get_dx = fmu.getContinuousStateDerivatives
            else:
                from fmpy.fmi2 import FMU2Model

                cb = self._callbacks = fmi2_callbacks(self._log)
                fmu = FMU2Model(**kwargs)
                fmu.instantiate(callbacks=cb, loggingOn=False)
                self._fmu = fmu
                fmu.setupExperiment(startTime=t0)
                self._set_parameters(role_parameters)
                fmu.enterInitializationMode()
                fmu.setReal(self._in_vr, self._c_in[:])
                self._discrete_update = fmu.newDiscreteStates
                get_dx = fmu.getDerivatives
            fmu.exitInitializationMode()
            self._event_iteration(t0)  # exitInitializationMode leaves the FMU in event mode
            fmu.enterContinuousTimeMode()
            self._bind_calls(fmu)
            self._solver = CVodeSolver(
                nx=md.numberOfContinuousStates, nz=md.numberOfEventIndicators,
                get_x=fmu.getContinuousStates, set_x=fmu.setContinuousStates,
                get_dx=get_dx, get_z=fmu.getEventIndicators,
                get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
                input=_HeldInputs(), startTime=t0, maxStep=self.max_step,
                relativeTolerance=self.rtol, maxNumSteps=100_000)
        except PlantError:
            raise
        except Exception as exc:
            raise PlantError(self._describe(f"initialization of {md.modelName} failed", exc)) \
                from exc

    def _event_iteration(self, t: float) -> None:
        """Iterate the discrete-state update in event mode until the FMU needs no more."""
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, _, _, time_defined, time_next = self._discrete_update()
            if terminate:
                raise PlantError(self._describe("the FMU asked to terminate the simulation",
                                                RuntimeError(f"in an event at t = {t:.6f} s")))
            if not needed:
                self._next_time_event = time_next if time_defined else None
                return
        raise PlantError(self._describe("event iteration did not converge",
                                        RuntimeError(f"{MAX_EVENT_ITERATIONS} iterations at "
                                                     f"t = {t:.6f} s")))

    def _handle_event(self, t: float) -> None:
        self._fmu.enterEventMode()
        self._event_iteration(t)
        self._fmu.enterContinuousTimeMode()
        self._solver.reset(t)  # re-reads the (possibly changed) continuous states

    # -- exchange ----------------------------------------------------------------------------
    def step(self, t: float, h: float) -> None:
        """Set the queued inputs and integrate from ``t`` to ``t + h`` handling every event."""
        if not h > 0.0:
            raise PlantError(f"communication step size {h} s must be > 0")
        t_end = t + h
        self.t = t
        fmu, solver, calls = self._fmu, self._solver, self._c_calls
        if solver is None or calls is None:
            raise PlantError("integration failed: the plant is not started")
        try:
            fmu.setTime(t)
            status = calls.set_inputs()
            if status > 1:
                raise self._failed("setting inputs failed", status)
            solver.reset(t)  # the inputs jumped: restart the integrator
            time = t
            for _ in range(MAX_EVENTS_PER_STEP):
                if time >= t_end:
                    break
                te = self._next_time_event
                t_next = min(t_end, te) if te is not None and te > time else t_end
                state_event, _, time = solver.step(time, t_next)
                if time >= t_end - 1e-14 * max(1.0, abs(t_end)):
                    time = t_end  # CVode returns tout up to rounding
                fmu.setTime(time)
                step_event, terminate = fmu.completedIntegratorStep()
                if terminate:
                    raise PlantError(self._describe("the FMU asked to terminate the simulation",
                                                    RuntimeError(f"at t = {time:.6f} s")))
                time_event = te is not None and time >= te
                if state_event or step_event or time_event:
                    self.event_counts["state"] += bool(state_event)
                    self.event_counts["step"] += bool(step_event)
                    self.event_counts["time"] += bool(time_event)
                    self._handle_event(time)
            else:
                raise PlantError(self._describe("too many events in one step",
                                                RuntimeError(f"{MAX_EVENTS_PER_STEP} events in "
                                                             f"[{t}, {t_end}] s")))
        except PlantError:
            raise
        except Exception as exc:
            raise PlantError(self._describe("integration failed", exc)) from exc
        self.t = t_end

    def close(self) -> None:
        self._solver = None  # frees the CVode memory before the instance goes
        self._c_calls = None
        if self._fmu is not None:
            with contextlib.suppress(Exception):
                self._fmu.terminate()
            with contextlib.suppress(Exception):
                self._fmu.freeInstance()
            self._fmu = None
        super().close()
