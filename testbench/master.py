"""The fixed-step co-simulation master: the controller steps the plant FMU every 20 ms.

At each communication point ``t_k = t0 + k h`` the master

1. reads the plant's outputs (SI, through the plant interface),
2. asks the driver for the handwheel angle and the scenario for the traction demand,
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
from typing import Any

import numpy as np

from gcmpc_fmu.afi import reference_step
from gcmpc_fmu.controller import SteeringController, VehicleMeasurement, make_controller
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.vehicle import VehicleParams
from testbench.control_path import ControlPath, DirectPath, SensorFrame
from testbench.limits import robust_limits, true_limits
from testbench.model_validity import ModelValidity, OneStepModel
from testbench.plant import FmuPlant, open_plant
from testbench.plant_interface import PlantInterface
from testbench.results import TimeSeriesWriter, summarize, write_json
from testbench.scenario import Scenario

PathFactory = Callable[[SteeringController, Path], ControlPath]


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
    scenario: Scenario,
    out_dir: Path,
    plant_path: Path,
    controller: str | SteeringController = "gcmpc",
    seed: int = 0,
    interface: PlantInterface | None = None,
    vehicle: VehicleParams | None = None,
    path_factory: PathFactory | None = None,
    realtime: bool = False,
    progress: bool = False,
    controller_config: dict[str, Any] | None = None,
    step_hook: Callable[[int, FmuPlant], None] | None = None,
    plant_kind: str = "auto",
    controller_vehicle: VehicleParams | None = None,
) -> RunResult:
    """Run one scenario; results go to ``out_dir`` (created). Never raises for a failure of the
    plant or the controller mid-run: the summary says what failed (``completed`` false).
    Runs with one BLAS thread (see :mod:`gcmpc_fmu.threads`).

    ``vehicle``: the nominal vehicle the limits (and, unless ``controller_vehicle`` is given, a
    model-based controller) assume; default: the plant interface's ``[vehicle]`` table."""
    out_dir.mkdir(parents=True, exist_ok=True)
    p = vehicle or VehicleParams()
    h = scenario.step
    summary: dict[str, Any] = {
        "scenario": scenario.name, "scenario_file": scenario.source, "seed": seed,
        "step_s": h, "duration_s": scenario.duration, "completed": False, "error": None,
        "tire_variation": scenario.tire_variation,
        "uncertainty_box": {"C": scenario.box.C, "mu": scenario.box.mu, "Rmu": scenario.box.R_mu},
        "r_max_definition": "sustainable: mu g / vx (true: lower axle mu in force; robust: "
                            "smallest mu in the box)",
    }
    writer = TimeSeriesWriter(out_dir / "timeseries.csv")
    plant: FmuPlant | None = None
    path: ControlPath | None = None
    validity: ModelValidity | None = None
    timing = {"fmu": 0.0, "controller": 0.0, "total": 0.0}
    wall0 = time.perf_counter()
    try:
        plant = open_plant(plant_path, interface=interface, parameters=scenario.plant_parameters,
                           kind=plant_kind)
        summary["plant"] = plant.info.as_dict()
        if vehicle is None:  # the nominal vehicle the plant's interface declares
            p = plant.interface.vehicle_params()
        ctrl = (controller if not isinstance(controller, str)
                else make_controller(controller, vehicle=controller_vehicle or p,
                                     **(controller_config or {})))
        summary["controller"] = ctrl.name
        if not plant.has_tire_inputs and scenario.tire_variation != "nominal":
            summary["warnings"] = ["the plant has no tire-parameter inputs: tire variation is not "
                                   "applied, limits are those of the nominal tire"]
        path = path_factory(ctrl, out_dir) if path_factory else DirectPath(ctrl)
        summary["control_path"] = type(path).__name__
        driver = scenario.driver()
        tires = scenario.tires(seed)
        intent = DriverIntent(p, h)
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
        plant.start(t0, {"vx0": scenario.vx0, "vy0": scenario.vy0, "r0": scenario.r0})
        wall0 = time.perf_counter()
        steps: Any = range(scenario.n_steps)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc=f"{scenario.name}/{ctrl.name}", unit="step", leave=False)
        for k in steps:
            t = t0 + k * h
            tic = time.perf_counter()
            y = plant.outputs()
            t_fmu = time.perf_counter() - tic
            if validity is not None and pending is not None:
                validity.check(pending, np.array([y[name] for name in pending.names]))
            hw, hw_rate = driver.handwheel(t, y)
            delta_driver = hw / driver.steering_ratio
            meas = VehicleMeasurement(t=t, vx=y["vx"], vy=y["vy"], r=y["r"])
            frame = SensorFrame(meas=meas, ay=y.get("ay", math.nan), delta_driver=delta_driver,
                                handwheel_angle=hw, handwheel_rate=hw_rate,
                                delta_actual=y.get("delta", math.nan))
            tic = time.perf_counter()
            res = path.exchange(t, frame)
            t_ctrl = time.perf_counter() - tic
            cmd = res.command
            if validity is not None:
                m = one_step()
                pending = OneStepModel(**m) if m is not None else None
            scales = tires.scales(t)
            lt = true_limits(y["vx"], p, in_force)
            lr = robust_limits(y["vx"], p, scenario.box)
            vy_ref, r_ref = intent.step(y["vx"], delta_driver)
            row: dict[str, Any] = {"t": t, **y, "handwheel": hw, "delta_driver": delta_driver,
                                   "delta_cmd": cmd.delta, "delta_applied": res.delta_applied,
                                   "Fyf_des": cmd.Fyf_des, "status": cmd.status,
                                   "slack": cmd.slack, "cost_bound": cmd.cost_bound,
                                   "r_max_ctrl": cmd.r_max, "alpha_r_max_ctrl": cmd.alpha_r_max,
                                   "Fyf_max_ctrl": cmd.Fyf_max,
                                   "r_max_true": lt.r_max, "alpha_r_peak_true": lt.alpha_r_peak,
                                   "alpha_f_peak_true": lt.alpha_f_peak,
                                   "Fyf_peak_true": lt.Fyf_peak,
                                   "r_max_robust": lr.r_max,
                                   "alpha_r_peak_robust": lr.alpha_r_peak,
                                   "alpha_f_peak_robust": lr.alpha_f_peak,
                                   "Fyf_peak_robust": lr.Fyf_peak,
                                   "vy_ref": vy_ref, "r_ref": r_ref,
                                   **in_force,
                                   **{f"path_{k2}": v for k2, v in res.info.items()}}
            if not math.isfinite(res.delta_applied):
                raise RuntimeError(f"control path returned a non-finite steering angle at t={t}")
            plant.set_input("steering", res.delta_applied)
            ax_cmd = scenario.traction_demand(t, y["vx"])
            row["ax_cmd"] = ax_cmd
            plant.set_input("accel", ax_cmd)
            for role, v in scales.items():
                plant.set_input(role, v)
            if step_hook is not None:  # tests: inject faults right before the step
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
    except Exception as exc:  # record any failure (PlantError included), keep what was written
        summary["error"] = f"{type(exc).__name__}: {exc}"
        summary["traceback"] = traceback.format_exc(limit=6)
        if plant is not None:
            summary["plant_messages"] = plant.messages[-20:]
    finally:
        writer.close()
        if path is not None:
            try:
                path.close()
            except Exception as exc:  # a failing close must not hide the run's own error
                summary.setdefault("warnings", []).append(f"closing the control path: {exc}")
        if plant is not None:
            plant.close()
        summary.update(summarize(writer.rows))
        if validity is not None:
            summary["model_validity"] = validity.summary()
        timing["total"] = time.perf_counter() - wall0
        timing["rest"] = timing["total"] - timing["fmu"] - timing["controller"]
        summary["wall_time_s"] = timing
        write_json(out_dir / "summary.json", summary)
    return RunResult(out_dir=out_dir, summary=summary)
