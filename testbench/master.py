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
force) to the streamed CSV. Whatever happens, the summary JSON is written, with ``error`` naming
what failed; the rows written so far stay on disk.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gcmpc_fmu.afi import reference_step
from gcmpc_fmu.controller import SteeringController, VehicleMeasurement
from gcmpc_fmu.friction import FrictionEstimator, summarize_estimates
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.calibrate.design_report import infeasible_cells
from testbench.control_path import ControlPath, DirectPath, PathResult, SensorFrame
from testbench.driver import Driver
from testbench.limits import robust_limits, true_limits
from testbench.model_validity import ModelValidity, OneStepModel
from testbench.plant import FmuPlant, PlantError, open_plant
from testbench.results import RowRecorder, TimeSeriesWriter, summarize, write_json
from testbench.robustness import robustness
from testbench.run_setup import (
    RunSetup,
    SetupError,
    check_period,
    controller_period,
    make_controller_for,
)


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
    tracking-error figures.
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
    anything is written when a part cannot run as set up (the plant FMU cannot be opened, a
    period differs from the step). Never raises for a failure of the plant or the controller
    mid-run: the summary says what failed (``completed`` false); the rows written so far stay
    on disk. ``step_hook(k, plant)`` (tests) runs right before step ``k``. ``timeseries=False``:
    no ``timeseries.csv`` (the rows stay in memory for the summary: campaign runs whose traces
    are not kept)."""
    sc, h, p = setup.scenario, setup.step, setup.vehicle
    ctrl, driver, plant = _parts(setup, controller, path_factory)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = _summary_head(setup, plant, ctrl)
    writer = TimeSeriesWriter(out_dir / "timeseries.csv") if timeseries else RowRecorder()
    path: ControlPath | None = None
    validity: ModelValidity | None = None
    timing = {"fmu": 0.0, "controller": 0.0, "total": 0.0}
    wall0 = time.perf_counter()
    try:
        path = path_factory(ctrl, out_dir, h) if path_factory else DirectPath(ctrl)
        summary["control_path"] = type(path).__name__
        tires = sc.tires(setup.seed)
        intent = DriverIntent(p, h)
        # the online friction estimate (gcmpc_fmu.friction) on what the controller measures,
        # with the controller's tire model and box; judged against the plant's friction
        fric = FrictionEstimator(setup.design_vehicle, setup.box, h) if "ay" in \
            plant.output_roles else None
        fric_log: dict[str, list[float]] = {k: [] for k in ("t", "est", "lo", "hi", "tf", "tr")}
        prepare = getattr(ctrl, "prepare", None)
        if callable(prepare):  # set up every online problem before the clock starts
            prepare()
        ctrl.reset()
        # the one-step prediction set check (testbench.model_validity), for controllers that
        # expose the model of each step
        one_step = getattr(ctrl, "one_step_model", None)
        validity = ModelValidity() if callable(one_step) else None
        pending: OneStepModel | None = None
        t0 = 0.0
        # the outputs at t_k come from the tire in force over [t_{k-1}, t_k): the limits of row k
        # use those scales (at k = 0, the ones set before initialization)
        in_force = tires.scales(t0)
        for role, v in in_force.items():
            plant.set_input(role, v)
        plant.start(t0, dict(setup.plant_roles))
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
            if validity is not None and pending is not None:
                validity.check(pending, np.array([y[name] for name in pending.names]))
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
                m = one_step()
                pending = OneStepModel(**m) if m is not None else None
            if not math.isfinite(res.delta_applied):
                raise RuntimeError(f"control path returned a non-finite steering angle at t={t}")
            vy_ref, r_ref = intent.step(y["vx"], delta_driver)
            if fric is not None:
                fric.update(y["vx"], y["vy"], y["r"], y["ay"],
                            y.get("delta", prev_delta))
                lo, hi = fric.bound
                for key, val in (("t", t), ("est", fric.estimate), ("lo", lo), ("hi", hi),
                                 ("tf", p.mu * in_force.get("mu_f_scale", 1.0)),
                                 ("tr", p.mu * in_force.get("mu_r_scale", 1.0))):
                    fric_log[key].append(val)
            prev_delta = res.delta_applied
            row = _row(t, y, hw, delta_driver, res, p, setup.box, in_force, vy_ref, r_ref)
            plant.set_input("steering", res.delta_applied)
            row["ax_cmd"] = ax_cmd = sc.traction_demand(t, y["vx"])
            plant.set_input("accel", ax_cmd)
            scales = tires.scales(t)
            for role, v in scales.items():
                plant.set_input(role, v)
            if step_hook is not None:
                step_hook(k, plant)
            tic = time.perf_counter()
            plant.step(t, h)
            in_force = scales
            t_fmu += time.perf_counter() - tic
            row["t_ctrl"], row["t_fmu"] = t_ctrl, t_fmu
            writer.write(row)
            timing["fmu"] += t_fmu
            timing["controller"] += t_ctrl
            if realtime:
                lag = wall0 + (k + 1) * h - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
        summary["completed"] = True
        if fric is not None:
            summary["friction_estimate"] = summarize_estimates(
                fric_log["t"], fric_log["est"], fric_log["lo"], fric_log["hi"], fric_log["tf"],
                fric_log["tr"])
    except Exception as exc:  # record any failure (PlantError included), keep what was written
        summary["error"] = f"{type(exc).__name__}: {exc}"
        summary["traceback"] = traceback.format_exc(limit=6)
        summary["plant_messages"] = plant.messages[-20:]
    finally:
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
        summary.update(summarize(writer.rows))
        summary["robustness"] = robustness(writer.rows, summary.get("regulation"))
        if validity is not None:
            summary["model_validity"] = validity.summary()
        timing["total"] = time.perf_counter() - wall0
        timing["rest"] = timing["total"] - timing["fmu"] - timing["controller"]
        summary["wall_time_s"] = timing
        write_json(out_dir / "summary.json", summary)
    return RunResult(out_dir=out_dir, summary=summary)


def _parts(setup: RunSetup, controller: SteeringController | None,
           path_factory: PathFactory | None) -> tuple[SteeringController, Driver, FmuPlant]:
    """The controller (checked against the step), the driver and the opened plant; refuses
    with a :class:`SetupError` a part that cannot run as set up."""
    ctrl = controller if controller is not None else make_controller_for(setup)
    check_period(f"controller {ctrl.name!r}", controller_period(ctrl), setup.step)
    if path_factory is not None:
        path_factory.check(setup.step)
    try:
        driver = setup.scenario.driver(setup.vehicle.steering_ratio)
        plant = open_plant(setup.plant_path, interface=setup.interface,
                           parameters=setup.scenario.plant_parameters, kind=setup.plant_kind)
    except (PlantError, ValueError) as exc:
        raise SetupError(str(exc)) from None
    return ctrl, driver, plant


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
    design = infeasible_cells(ctrl)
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


def _row(t: float, y: dict[str, float], hw: float, delta_driver: float, res: PathResult,
         p: VehicleParams, box: UncertaintyBox, in_force: dict[str, float], vy_ref: float,
         r_ref: float) -> dict[str, Any]:
    """One time-series row: outputs at ``t``, the command, the limits in force."""
    cmd = res.command
    lt = true_limits(y["vx"], p, in_force)
    lr = robust_limits(y["vx"], p, box)  # the box the controller designs for
    return {"t": t, **y, "handwheel": hw, "delta_driver": delta_driver,
            "delta_cmd": cmd.delta, "delta_applied": res.delta_applied,
            "Fyf_des": cmd.Fyf_des, "status": cmd.status,
            "slack": cmd.slack, "cost_bound": cmd.cost_bound,
            "r_max_ctrl": cmd.r_max, "alpha_r_max_ctrl": cmd.alpha_r_max,
            "Fyf_max_ctrl": cmd.Fyf_max,
            "r_max_true": lt.r_max, "alpha_r_peak_true": lt.alpha_r_peak,
            "alpha_f_peak_true": lt.alpha_f_peak, "Fyf_peak_true": lt.Fyf_peak,
            "r_max_robust": lr.r_max, "alpha_r_peak_robust": lr.alpha_r_peak,
            "alpha_f_peak_robust": lr.alpha_f_peak, "Fyf_peak_robust": lr.Fyf_peak,
            "vy_ref": vy_ref, "r_ref": r_ref, **in_force,
            **{f"path_{k}": v for k, v in res.info.items()}}
