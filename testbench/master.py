"""The fixed-step co-simulation master: the controller steps the plant FMU every step ``h``
(the run setup's, :mod:`testbench.run_setup`; 20 ms in the bundled scenarios).

At each communication point ``t_k = t0 + k h`` the master

1. reads the plant's outputs (SI, through the plant interface),
2. asks the driver for the handwheel angle (the road-wheel request is it divided by the
   vehicle's steering ratio) and the scenario for the traction demand,
3. hands a :class:`~testbench.control_path.SensorFrame` to the control path (the controller
   in-process, or the ECU over CAN) and gets the road-wheel angle to apply,
4. sets the steering, traction and tire-scale inputs and calls ``doStep(t_k, h)``,

and records one row (outputs at ``t_k``, the command applied on ``[t_k, t_k + h)``, the limits in
force) to the streamed CSV, 50 rows at a time (the driver intent of those rows computed in one
batch just before, :class:`DriverIntent`). Whatever happens, the summary JSON is written,
with ``error`` naming what failed; the rows written so far stay on disk.

A run stopped by SIGINT (Ctrl-C) or SIGTERM (``kill``, ``timeout``, a CI job's or a scheduler's
time limit) ends the same way once :func:`stop_on_signals` is in force (``gcmpc-bench`` installs
it; a campaign's worker processes do too, :func:`worker_signals`): the signal is raised as
:class:`Stopped` in the main thread, the run's ``finally`` closes the time series and the bus
logs and writes the summary, whose ``error`` names it (``"terminated (SIGTERM)"``,
``"interrupted (SIGINT)"``), and the exception goes on to the caller (exit status 128 + the
signal's number). A second signal while the run cleans up is not raised (SIGKILL still kills).
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy.linalg import expm

from gcmpc_fmu.afi import linear_bicycle, reference_step
from gcmpc_fmu.can.realtime import (
    BENCH_PRIORITY,
    collect_in_slack,
    raise_thread_priority,
    realtime_process,
    restore_thread_priority,
)
from gcmpc_fmu.controller import SteeringController, VehicleMeasurement
from gcmpc_fmu.friction import FrictionEstimator, summarize_estimates
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.calibrate.design_report import infeasible_cells
from testbench.control_path import ControlPath, DirectPath, PathResult, SensorFrame
from testbench.driver import Driver
from testbench.interface_consistency import watch as watch_interface
from testbench.limits import robust_constants, true_limits
from testbench.model_validity import ModelValidity
from testbench.plant import FmuPlant, PlantError, open_plant
from testbench.regulation.judge import judge_run
from testbench.results import Columns, TimeSeriesWriter, clean_json, summarize, write_json
from testbench.robustness import robustness
from testbench.run_setup import (
    RunSetup,
    SetupError,
    check_period,
    controller_period,
    make_controller_for,
)

# ---------------------------------------------------------------------------------------------
# Stop signals: SIGINT and SIGTERM end a run like an exception, with its summary written
# ---------------------------------------------------------------------------------------------
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STOP_WORDS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}


class Stopped(KeyboardInterrupt):
    """A stop signal raised in the main thread (a :class:`KeyboardInterrupt`, so every
    ``except KeyboardInterrupt`` of the CLIs treats SIGTERM as it treats Ctrl-C).
    ``out_dirs``: the run folders it stopped (their summaries say so)."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.out_dirs: list[Path] = []
        super().__init__(stop_reason(self))

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def stop_reason(exc: BaseException) -> str:
    """The summary's ``error`` of a run stopped by ``exc`` (a plain KeyboardInterrupt: SIGINT
    with Python's own handler)."""
    signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    return f"{_STOP_WORDS.get(signum, 'stopped')} ({name})"


class _StopState:
    """What :func:`stop_on_signals` has received: ``signum`` (the first signal, None if none),
    whether it was raised, and the one held back while :meth:`held` is in force."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.signum: int | None = None
        self.raised = False
        self._hold = 0
        self._pending: int | None = None

    def handler(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        if self.raised:  # the run is already stopping: let it finish its clean-up
            return
        if self._hold:
            self._pending = signum
            return
        self.raised = True
        raise Stopped(signum)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """Hold a stop signal back while the body runs (a run's clean-up: its files closed, its
        summary written), then raise it; nested, the outermost raises it."""
        self._hold += 1
        try:
            yield
        finally:
            self._hold -= 1
            if not self._hold:
                pending, self._pending = self._pending, None
                if pending is not None and not self.raised:
                    self.raised = True
                    raise Stopped(pending)


STOP = _StopState()


@contextlib.contextmanager
def stop_on_signals() -> Iterator[_StopState]:
    """SIGINT and SIGTERM raise :class:`Stopped` in the main thread while the body runs (then
    the previous handlers are back); yields the state (``signum``: the signal received).
    Outside the main thread (a caller's thread): nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield STOP
        return
    STOP.reset()
    before = {s: signal.signal(s, STOP.handler) for s in STOP_SIGNALS}
    try:
        yield STOP
    finally:
        for s, h in before.items():
            signal.signal(s, h)
        STOP.reset()


def worker_signals() -> None:
    """The initializer of a campaign's / a falsification's worker processes: a stop signal
    during a run stops it as in :func:`stop_on_signals` (:func:`in_worker_run` then ends the
    process once the run's files are closed); between runs it ends the process at once."""
    def handler(signum: int, frame: Any) -> None:
        if not _WORKER_RUN[0]:
            os._exit(128 + signum)
        STOP.handler(signum, frame)

    STOP.reset()
    for s in STOP_SIGNALS:
        signal.signal(s, handler)


_WORKER_RUN = [False]  # a worker process is inside in_worker_run


def in_worker_run(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a worker process set up by :func:`worker_signals`: a stop signal ends
    the process (exit status 128 + its number) once ``fn`` has cleaned up after it."""
    _WORKER_RUN[0] = True
    try:
        return fn(*args)
    except KeyboardInterrupt as exc:
        os._exit(exc.exit_code if isinstance(exc, Stopped) else 128 + signal.SIGINT)
    finally:
        _WORKER_RUN[0] = False


class PathFactory(Protocol):
    """Builds the control path of a run (e.g. over CAN); ``check`` refuses a step the path
    cannot run at (with a :class:`~testbench.run_setup.SetupError` naming the part) before
    anything is written."""

    def check(self, step: float) -> None: ...

    def __call__(self, controller: SteeringController, out_dir: Path, step: float
                 ) -> ControlPath: ...


@dataclass
class RunResult:
    out_dir: Path
    summary: dict[str, Any]

    @property
    def ok(self) -> bool:
        return bool(self.summary.get("completed"))


class DriverIntent:
    """The driver's intended (vy, r): the linear bicycle (nominal tires) driven by the request.

    Discretized exactly (zero-order hold, ``gcmpc_fmu.afi.reference_step``) at the current speed
    each step; the bench keeps its own state of it, independent of any controller's, for the
    tracking-error figures. :meth:`step` is one step (the reference); :meth:`steps` advances
    over a batch of steps with the same operations (the exponentials of the whole batch in one
    ``expm`` call, which runs the same algorithm on every slice): the same numbers, bit for bit
    (``tests/test_bench_speed.py``), at a fraction of the cost. Nothing in a step depends on
    the intent, so the master computes it in batches, before it writes the rows.
    """

    def __init__(self, p: VehicleParams, h: float) -> None:
        self.p, self.h = p, h
        self.x = np.zeros(2)

    def step(self, vx: float, delta: float) -> tuple[float, float]:
        """Advance one step with request ``delta`` [rad] at speed ``vx``; return (vy_ref, r_ref)
        at the start of the step."""
        F, G = reference_step(self.p, max(vx, self.p.vx_min), self.h)
        out = (float(self.x[0]), float(self.x[1]))
        self.x = F @ self.x + G[:, 0] * delta
        return out

    def check_speed(self, vx: float) -> None:
        """Raise (as :meth:`step` would) when the speed ``vx`` cannot discretize the bicycle."""
        v = max(vx, self.p.vx_min)
        if not (math.isfinite(v) and v > 0.0):
            reference_step(self.p, v, self.h)  # raises its own ValueError

    def steps(self, vx: list[float], delta: list[float]) -> list[tuple[float, float]]:
        """:meth:`step` over the batch (``vx[k]``, ``delta[k]``); every speed already passed
        :meth:`check_speed`."""
        n = len(vx)
        if n == 0:
            return []
        p = self.p
        M = np.zeros((n, 3, 3))
        vmin = p.vx_min
        for k, v in enumerate(vx):  # the continuous [A B] of each step, one expm for all
            A, B = linear_bicycle(p, max(v, vmin))
            M[k, :2, :2] = A
            M[k, :2, 2] = B[:, 0]
        E = expm(self.h * M)  # gcmpc_fmu.afi.discretize_zoh, per slice
        x = self.x
        out = []
        for k in range(n):
            Ek = E[k]
            out.append((float(x[0]), float(x[1])))
            x = Ek[:2, :2] @ x + Ek[:2, 2:3][:, 0] * delta[k]
        self.x = x
        return out


class _Pending:
    """The rows of the steps not yet written and what the driver intent of each needs (the
    speed and the request): :meth:`flush` fills their ``vy_ref`` / ``r_ref`` (a batch of
    :meth:`DriverIntent.steps`) and writes them, every ``every`` steps and at the end."""

    def __init__(self, intent: DriverIntent, writer: TimeSeriesWriter, every: int = 50) -> None:
        self.intent, self.writer, self.every = intent, writer, every
        self.rows: list[dict[str, Any]] = []
        self.vx: list[float] = []
        self.delta: list[float] = []

    def add(self, row: dict[str, Any], vx: float, delta: float) -> None:
        self.rows.append(row)
        self.vx.append(vx)
        self.delta.append(delta)
        if len(self.rows) >= self.every:
            self.flush()

    def flush(self) -> None:
        # a stop signal waits until the batch is in the file: the summary is computed from the
        # writer's rows, which must be the rows timeseries.csv holds
        with STOP.held():
            rows, refs = self.rows, self.intent.steps(self.vx, self.delta)
            self.rows, self.vx, self.delta = [], [], []
            for row, (vy_ref, r_ref) in zip(rows, refs, strict=True):
                row["vy_ref"], row["r_ref"] = vy_ref, r_ref
            self.writer.write_many(rows)


@single_blas_thread()
def run_scenario(
    setup: RunSetup,
    out_dir: Path,
    *,
    controller: SteeringController | None = None,
    path_factory: PathFactory | None = None,
    realtime: bool = False,
    progress: bool = False,
    step_hook: Callable[[int, FmuPlant], None] | None = None,
    timeseries: bool = True,
) -> RunResult:
    """Run ``setup`` into ``out_dir`` (created). Runs with one BLAS thread
    (:mod:`gcmpc_fmu.threads`).

    ``controller``: an already built controller (e.g. reused across the runs of a campaign
    worker), else the setup's is built. Raises :class:`~testbench.run_setup.SetupError` before
    anything is written (``out_dir`` is left as it was) when a part cannot run as set up (the
    plant FMU cannot be opened or refuses the start values, a period differs from the step, a
    negative seed, an unknown CAN interface). Never raises for a failure of the plant or the
    controller mid-run: the summary says what failed (``completed`` false); the rows written so
    far stay on disk. A ``KeyboardInterrupt`` (SIGINT, or SIGTERM as :class:`Stopped`) is
    passed on after the same clean-up, the summary's ``error`` naming it. Opening ``out_dir``
    removes an earlier run's files (:data:`RUN_FILES`). ``step_hook(k, plant)`` (tests) runs
    right before step ``k``. ``timeseries``
    False: no ``timeseries.csv`` (a campaign that keeps no time series; the summary is the
    same)."""
    sc, h, p = setup.scenario, setup.step, setup.vehicle
    ctrl, driver, plant, tires = _parts(setup, controller, path_factory)
    # kinematic identities of the outputs, checked from the plant's start on; the checks'
    # summary goes into the run summary once that exists
    plant = watch_interface(plant, setup, {})
    t0 = 0.0
    try:
        # the outputs at t_k come from the tire in force over [t_{k-1}, t_k): the limits of row
        # k use those scales (at k = 0, the ones set before initialization)
        in_force = tires.scales(t0)
        _start_plant(plant, setup, in_force, t0)
        summary = _summary_head(setup, plant, ctrl)
        plant.report_into(summary)
        _open_out(out_dir)
    except BaseException:
        plant.close()
        raise
    writer = TimeSeriesWriter(out_dir / "timeseries.csv" if timeseries else None)
    pending: _Pending | None = None
    path: ControlPath | None = None
    validity: ModelValidity | None = None
    timing = {"fmu": 0.0, "controller": 0.0, "total": 0.0}
    wall0 = time.perf_counter()
    rt_stack = contextlib.ExitStack()
    try:
        prepare = getattr(ctrl, "prepare", None)
        if callable(prepare):  # set up every online problem before any clock starts (an ECU
            prepare()  # thread of the CAN path ticks from its creation on)
        ctrl.reset()
        path = path_factory(ctrl, out_dir, h) if path_factory else DirectPath(ctrl)
        summary["control_path"] = type(path).__name__
        intent = DriverIntent(p, h)
        pending = _Pending(intent, writer)
        limits = _Limits(p, setup.box)
        # the online friction estimate (gcmpc_fmu.friction) on what the controller measures,
        # with the controller's tire model and box; judged against the plant's friction
        fric = FrictionEstimator(setup.design_vehicle, setup.box, h) if "ay" in \
            plant.output_roles else None
        fric_log: dict[str, list[float]] = {k: [] for k in ("t", "est", "lo", "hi", "tf", "tr")}
        # the one-step prediction set check (testbench.model_validity), for controllers that
        # expose the model of each step
        one_step = getattr(ctrl, "one_step_model", None)
        validity = ModelValidity() if callable(one_step) else None
        model: dict[str, Any] | None = None  # the last step's one-step model
        if realtime:  # the wall-clock loop: collector, switch interval, thread priority
            rt_stack.enter_context(realtime_process())
            summary["realtime_priority"] = raise_thread_priority(BENCH_PRIORITY)
            if summary["realtime_priority"].startswith("SCHED_FIFO"):
                rt_stack.callback(restore_thread_priority)
        wall0 = time.perf_counter()
        prev_delta = 0.0
        steps: Any = range(sc.n_steps)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc=f"{sc.name}/{ctrl.name}", unit="step", leave=False)
        for k in steps:
            t = t0 + k * h
            tic = time.perf_counter()
            y = plant.outputs()
            t_fmu = time.perf_counter() - tic
            if model is not None:
                validity.check_parts(**model, x_next_rows=[y[name] for name in model["names"]])
            hw, hw_rate = driver.handwheel(t, y)
            delta_driver = hw / p.steering_ratio  # the road-wheel request of the handwheel
            meas = VehicleMeasurement(t=t, vx=y["vx"], vy=y["vy"], r=y["r"])
            frame = SensorFrame(meas=meas, ay=y.get("ay", math.nan), delta_driver=delta_driver,
                                handwheel_angle=hw, handwheel_rate=hw_rate,
                                delta_actual=y.get("delta", math.nan))
            tic = time.perf_counter()
            res = path.exchange(t, frame)
            t_ctrl = time.perf_counter() - tic
            if validity is not None:
                model = one_step()
            if not math.isfinite(res.delta_applied):
                raise RuntimeError(f"control path returned a non-finite steering angle at t={t}")
            intent.check_speed(y["vx"])  # (vy_ref, r_ref): computed in batches (_Pending)
            if fric is not None:
                fric.update(y["vx"], y["vy"], y["r"], y["ay"],
                            y.get("delta", prev_delta))
                lo, hi = fric.bound
                for key, val in (("t", t), ("est", fric.estimate), ("lo", lo), ("hi", hi),
                                 ("tf", p.mu * in_force.get("mu_f_scale", 1.0)),
                                 ("tr", p.mu * in_force.get("mu_r_scale", 1.0))):
                    fric_log[key].append(val)
            prev_delta = res.delta_applied
            row = _row(t, y, hw, delta_driver, res, limits, in_force)
            plant.set_input("steering", res.delta_applied)
            row["ax_cmd"] = ax_cmd = sc.traction_demand(t, y["vx"])
            plant.set_input("accel", ax_cmd)
            scales = tires.scales(t)
            plant.set_inputs(scales)
            if step_hook is not None:
                step_hook(k, plant)
            tic = time.perf_counter()
            plant.step(t, h)
            in_force = scales
            t_fmu += time.perf_counter() - tic
            row["t_ctrl"], row["t_fmu"] = t_ctrl, t_fmu
            pending.add(row, y["vx"], delta_driver)
            timing["fmu"] += t_fmu
            timing["controller"] += t_ctrl
            if realtime:
                collect_in_slack(k)
                lag = wall0 + (k + 1) * h - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
        pending.flush()
        summary["completed"] = True
        if fric is not None:
            summary["friction_estimate"] = summarize_estimates(
                fric_log["t"], fric_log["est"], fric_log["lo"], fric_log["hi"], fric_log["tf"],
                fric_log["tr"])
    except Exception as exc:  # record any failure (PlantError included), keep what was written
        summary["error"] = f"{type(exc).__name__}: {exc}"
        summary["traceback"] = traceback.format_exc(limit=6)
        summary["plant_messages"] = plant.messages[-20:]
    except KeyboardInterrupt as exc:  # SIGINT / SIGTERM (Stopped): named, then passed on
        summary["error"] = stop_reason(exc)
        if isinstance(exc, Stopped):
            exc.out_dirs.append(out_dir)
        raise
    finally:
        with STOP.held():  # a stop signal now waits until the files are closed
            _close_run(setup, summary, out_dir, writer, pending, path, plant, ctrl, validity,
                       rt_stack, timing, wall0)
    return RunResult(out_dir=out_dir, summary=summary)


def _close_run(setup: RunSetup, summary: dict[str, Any], out_dir: Path,
               writer: TimeSeriesWriter, pending: _Pending | None, path: ControlPath | None,
               plant: FmuPlant, ctrl: SteeringController, validity: ModelValidity | None,
               rt_stack: contextlib.ExitStack, timing: dict[str, float], wall0: float) -> None:
    """The end of every run, whatever ended it: the last rows written, the time series, the
    control path (its bus logs) and the plant closed, the summary completed and written."""
    rt_stack.close()
    if pending is not None and pending.rows:  # a failed run: the rows before the failure
        try:
            pending.flush()
        except Exception as exc:
            summary.setdefault("warnings", []).append(f"writing the last rows: {exc}")
    writer.close()
    if path is not None:
        try:
            path.close()
        except Exception as exc:  # a failing close must not hide the run's own error
            summary.setdefault("warnings", []).append(f"closing the control path: {exc}")
        path_summary = getattr(path, "summary", None)
        if callable(path_summary):  # the CAN path: faults injected, E2E and node counts
            summary["can"] = path_summary()
    plant.close()
    cols = Columns(writer.rows)  # each column extracted once for both
    summary.update(summarize(writer.rows, cols))
    if summary.get("regulation") is None:  # a sine-with-dwell run judged as FMVSS 126 judges
        # (its margins enter the score); as the file will hold it (an invalid run's NaN
        # figures null), so that the returned summary equals the one on disk
        summary["regulation"] = clean_json(judge_run(setup, cols, bool(summary["completed"]),
                                                     summary.get("error")))
    summary["robustness"] = robustness(writer.rows, summary.get("regulation"), cols)
    reasons = getattr(ctrl, "reasons", None)
    if isinstance(reasons, dict):  # the controller's steps per reason since its reset
        summary["controller_reasons"] = dict(reasons)
    if validity is not None:
        summary["model_validity"] = validity.summary()
    setups = getattr(ctrl, "setups_in_step", None)
    if isinstance(setups, int):  # set-ups inside the run's steps (lockstep: on first use)
        summary["controller_setups_in_step"] = setups
    timing["total"] = time.perf_counter() - wall0
    timing["rest"] = timing["total"] - timing["fmu"] - timing["controller"]
    summary["wall_time_s"] = timing
    write_json(out_dir / "summary.json", summary)


def _parts(setup: RunSetup, controller: SteeringController | None,
           path_factory: PathFactory | None
           ) -> tuple[SteeringController, Driver, FmuPlant, Any]:
    """The controller (checked against the step), the driver, the tire variation (of the
    setup's seed) and the opened plant; refuses with a :class:`SetupError` a part that cannot
    run as set up, before anything is written (a refused run leaves ``out_dir`` as it was)."""
    seed = setup.seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SetupError(f"the seed must be an integer >= 0, got {seed!r}")
    ctrl = controller if controller is not None else make_controller_for(setup)
    check_period(f"controller {ctrl.name!r}", controller_period(ctrl), setup.step)
    if path_factory is not None:
        path_factory.check(setup.step)
        _check_bus_name(getattr(path_factory, "bus", None))
    try:
        tires = setup.scenario.tires(seed)
        driver = setup.scenario.driver(setup.vehicle.steering_ratio)
        plant = open_plant(setup.plant_path, interface=setup.interface,
                           parameters=setup.scenario.plant_parameters, kind=setup.plant_kind)
    except (PlantError, ValueError) as exc:
        raise SetupError(str(exc)) from None
    return ctrl, driver, plant, tires


def _start_plant(plant: FmuPlant, setup: RunSetup, in_force: dict[str, float], t0: float
                 ) -> None:
    """Initialize the plant (the tire scales of ``t0`` set first) before the run's folder is
    opened: a plant that refuses the scenario's start values (a NaN speed, ...) is a
    :class:`SetupError` (with what the FMU said), not a failed run."""
    try:
        plant.set_inputs(in_force)
        plant.start(t0, dict(setup.plant_roles))
    except PlantError as exc:
        raise SetupError(str(exc)) from None


def _check_bus_name(bus: Any) -> None:
    """Refuse a CAN path on an interface python-can does not know (as the bus would, once the
    run's folder is open)."""
    if not isinstance(bus, str):
        return
    import can

    from gcmpc_fmu.can.transport import LOCAL, available_interfaces

    if bus != LOCAL and bus not in can.interfaces.VALID_INTERFACES:
        raise SetupError(f"unknown python-can interface {bus!r}; available: "
                         f"{', '.join(available_interfaces())}")


# the files a run writes into its folder (the figures: gcmpc-bench run's, from them): an
# earlier run's are removed when a run opens the folder, so it never mixes two runs
RUN_FILES = ("summary.json", "timeseries.csv", "sbw.log", "sbw.blf", "figure3.png",
             "figure3-vs-*.png")


def _open_out(out_dir: Path) -> None:
    """Create the run's folder; remove an earlier run's :data:`RUN_FILES` from it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for pattern in RUN_FILES:
        for f in out_dir.glob(pattern):
            if f.is_file():
                f.unlink()


# id(schedule) -> (the schedule, its infeasible_cells report): a campaign worker's controller
# keeps its schedule for all its runs; the report of ~350 cells is computed once
_DESIGN_REPORTS: dict[int, tuple[Any, dict[str, Any] | None]] = {}


def _design_report(ctrl: SteeringController) -> dict[str, Any] | None:
    """:func:`~testbench.calibrate.design_report.infeasible_cells` of ``ctrl``, once per schedule
    object (a fresh copy each call: the summary owns it)."""
    sched = getattr(ctrl, "schedule", None)
    if sched is None or getattr(sched, "points", None) is None:
        return infeasible_cells(ctrl)
    hit = _DESIGN_REPORTS.get(id(sched))
    if hit is None or hit[0] is not sched:
        if len(_DESIGN_REPORTS) >= 16:
            _DESIGN_REPORTS.pop(next(iter(_DESIGN_REPORTS)))
        hit = (sched, infeasible_cells(ctrl))
        _DESIGN_REPORTS[id(sched)] = hit
    return copy.deepcopy(hit[1])


def _summary_head(setup: RunSetup, plant: FmuPlant, ctrl: SteeringController) -> dict[str, Any]:
    """The summary's entries known before the first step."""
    sc = setup.scenario
    head: dict[str, Any] = {
        "scenario": sc.name, "scenario_file": sc.source, "seed": setup.seed,
        "step_s": setup.step, "duration_s": sc.duration, "completed": False, "error": None,
        "tire_variation": sc.tire_variation,
        "uncertainty_box": {"C": setup.box.C, "mu": setup.box.mu, "Rmu": setup.box.R_mu},
        "uncertainty_file": setup.uncertainty.source if setup.uncertainty is not None else None,
        "r_max_definition": "sustainable: mu g / vx (true: lower axle mu in force; robust: "
                            "smallest mu in the box)",
        "plant": plant.info.as_dict(), "controller": ctrl.name, "setup": setup.as_dict(),
    }
    if setup.warnings:  # said at set-up (e.g. another plant's calibration, opted in)
        head.setdefault("warnings", []).extend(setup.warnings)
    if getattr(ctrl, "data_sha256", None):  # a controller FMU: which data it steered with
        head["controller_data"] = {"schedule_key": ctrl.schedule_key,
                                   "data_sha256": ctrl.data_sha256}
    design = _design_report(ctrl)
    if design is not None:
        head["design"] = design
        if design["infeasible"]:
            head.setdefault("warnings", []).append(
                f"{len(design['infeasible'])} of {design['cells']} schedule cells have no "
                "feasible design on this uncertainty set (the nearest feasible cell is used): "
                + ", ".join(f"{c['vx_m_s']:g} m/s / {c['alpha_hat_r_deg']:g} deg"
                            for c in design["infeasible"]))
    if not plant.has_tire_inputs and sc.tire_variation != "nominal":
        head.setdefault("warnings", []).append(
            "the plant has no tire-parameter inputs: tire variation is not applied, limits are "
            "those of the nominal tire")
    return head


class _Limits:
    """The limits of one row (:mod:`testbench.limits`) with the run's constants bound once: the
    robust ones depend on the speed alone (the box is the run's): the same values as
    :func:`~testbench.limits.robust_limits` without building its record per step. The true
    ones (the tire in force) are :func:`~testbench.limits.true_limits` of ``p``."""

    def __init__(self, p: VehicleParams, box: UncertaintyBox) -> None:
        self.p = p
        mu_lo, a_r, a_f, F_f = robust_constants(p, box)
        self.mu_lo_g = mu_lo * p.g
        self.robust = {"alpha_r_peak_robust": a_r, "alpha_f_peak_robust": a_f,
                       "Fyf_peak_robust": F_f}

    def r_max_robust(self, vx: float) -> float:
        return self.mu_lo_g / max(vx, 1e-3)


def _row(t: float, y: dict[str, float], hw: float, delta_driver: float, res: PathResult,
         limits: _Limits, in_force: dict[str, float]) -> dict[str, Any]:
    """One time-series row: outputs at ``t``, the command, the limits in force (``vy_ref`` /
    ``r_ref`` placeholders until :class:`_Pending` fills them)."""
    cmd = res.command
    vx = y["vx"]
    lt = true_limits(vx, limits.p, in_force)
    rob = limits.robust
    row = {"t": t, **y, "handwheel": hw, "delta_driver": delta_driver,
           "delta_cmd": cmd.delta, "delta_applied": res.delta_applied,
           "Fyf_des": cmd.Fyf_des, "status": cmd.status,
           "slack": cmd.slack, "cost_bound": cmd.cost_bound,
           "r_max_ctrl": cmd.r_max, "alpha_r_max_ctrl": cmd.alpha_r_max,
           "Fyf_max_ctrl": cmd.Fyf_max,
           "r_max_true": lt.r_max, "alpha_r_peak_true": lt.alpha_r_peak,
           "alpha_f_peak_true": lt.alpha_f_peak, "Fyf_peak_true": lt.Fyf_peak,
           "r_max_robust": limits.r_max_robust(vx),
           "alpha_r_peak_robust": rob["alpha_r_peak_robust"],
           "alpha_f_peak_robust": rob["alpha_f_peak_robust"],
           "Fyf_peak_robust": rob["Fyf_peak_robust"],
           "vy_ref": math.nan, "r_ref": math.nan, **in_force}
    if res.info:
        for k, v in res.info.items():
            row[f"path_{k}"] = v
    return row
