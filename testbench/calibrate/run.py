"""``gcmpc-bench calibrate``: excite a plant FMU, record one-step transitions, fit the
uncertainty set of the controller's model, check it on held-out data, write the file.

See ``docs/calibration.md``. Figures of the run: ``Calibration.coverage`` and
``Calibration.calibration`` (wall time included).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.calibrate.actuator_fit import check_actuator, fit_actuator
from testbench.calibrate.calfile import Calibration
from testbench.calibrate.excitation import ExcitationSettings, make_program
from testbench.calibrate.fit import coverage, evaluate, fit, fit_additive, operating_range
from testbench.calibrate.record import Transitions, record
from testbench.plant_interface import PlantInterface


def _rel(p: Path) -> str:
    """``p`` relative to the working directory when it is under it (portable file)."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def calibrate(plant_path: Path, interface: PlantInterface, box: UncertaintyBox, h: float, *,
              seeds: tuple[int, int] = (0, 1), settings: ExcitationSettings | None = None,
              speeds: tuple[float, ...] | None = None, kind: str = "auto",
              progress: bool = False, command: str = "",
              figure: Path | None = None, additive: bool = True,
              actuator: bool = True) -> Calibration:
    """The calibration of the plant at ``plant_path`` (module docstring). ``box``: the
    scenario's uncertainty box (the excitation's tire spread and the fit's floor); ``h`` [s]:
    the run's step; ``seeds``: (training, held-out) excitation seeds; ``speeds``: default the
    schedule's grid (:class:`gcmpc_fmu.schedule.DesignSpec`); ``figure``: a PNG of the
    residuals (:mod:`testbench.calibrate.residual_figure`); ``additive=False``: the file's box
    without the fitted additive channel (recorded in ``[additive]`` only); ``actuator=False``:
    no steering-actuator identification (the model takes the command as the tire's angle)."""
    t0 = time.perf_counter()
    vehicle = interface.vehicle_params()
    spec = replace(DesignSpec(params=vehicle, box=box), Ts=h)
    settings = settings or ExcitationSettings()
    grid = tuple(speeds) if speeds is not None else spec.vx_grid
    programs = [make_program(vehicle, grid, h, box, s, settings) for s in seeds]
    n_steps = sum(seg.steering.size for prog in programs for seg in prog)
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, desc="calibrate: excite", unit="step", leave=False)
    with single_blas_thread():
        recs: list[Transitions] = []
        info: dict[str, str] = {}
        for prog in programs:
            tr, info = record(plant_path, interface, prog, h, kind, bar)
            recs.append(tr)
        if bar is not None:
            bar.close()
            bar = tqdm(desc="calibrate: fit", unit="box", leave=False)
        tick: Callable[[], None] | None = (lambda: bar.update(1)) if bar is not None else None
        train_all, held_all = recs
        # the steering actuator first: the model's input is then the step-average angle the
        # compensating controller plans for (docs/calibration.md)
        act, act_fit = fit_actuator(train_all, h) if actuator else (None, {
            "identified": False, "reason": "not fitted (--no-actuator)"})
        if act is not None:
            act_fit["held_out"] = check_actuator(act, held_all, h)
        train_all, held_all = train_all.with_actuator(act, h), held_all.with_actuator(act, h)
        train = train_all.select(operating_range(spec, train_all))
        held = held_all.select(operating_range(spec, held_all))
        best, q_max = fit(spec, train, box, progress=tick)
        if bar is not None:
            bar.close()
        scen = evaluate(spec, box, train)
        fitted, w_eq, direction = fit_additive(spec, best.box, train)
        cov_train = coverage(spec, fitted, train)
        cov_held = coverage(spec, fitted, held)
        cov_scen = coverage(spec, box, held)
        if figure is not None:
            from testbench.calibrate.residual_figure import residual_figure

            residual_figure(spec, fitted, w_eq, direction, train, held, figure)
    wall = time.perf_counter() - t0
    plant = {"model_name": info.get("model_name", ""), "guid": info.get("guid", ""),
             "fmi_version": info.get("fmi_version", ""), "path": _rel(plant_path),
             "interface": _rel(Path(interface.source)),
             "generation_tool": info.get("generation_tool", "")}
    cal_info = {
        "step_s": h, "seeds": list(seeds), "speeds_m_s": list(grid),
        "segment_s": settings.duration, "steps_recorded": n_steps,
        "transitions_train": len(train), "transitions_held_out": len(held),
        "scenario_box": {"C": box.C, "mu": box.mu, "Rmu": box.R_mu},
        "best_box_coverage_train": q_max, "wall_time_s": round(wall, 2),
        "command": command,
    }
    coverage_t = {"train": cov_train, "held_out": cov_held,
                  "scenario_box_held_out": {k: v for k, v in cov_scen.items()
                                            if k.startswith(("box_inside", "box_fraction",
                                                             "box_max", "box_unex",
                                                             "transitions"))},
                  "scenario_box_additive_N": [round(scen.w_r, 1), round(scen.w_f, 1)]}
    return Calibration(box=fitted if additive else replace(fitted, add_vy=0.0, add_r=0.0),
                       plant=plant,
                       additive_N=(round(best.w_r, 1), round(best.w_f, 1)),
                       additive_fit={"equivalent_front_N": round(w_eq, 2),
                                     "direction": [float(v) for v in direction],
                                     "vy_m_s": fitted.add_vy, "r_rad_s": fitted.add_r,
                                     "in_box": additive},
                       coverage=coverage_t, calibration=cal_info, actuator=act,
                       actuator_fit=act_fit)
