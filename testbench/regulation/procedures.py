"""The regulations' procedures on a plant FMU, run on the co-simulation bench.

Every run is an ordinary bench run: its :class:`~testbench.run_setup.RunSetup` is built by
:func:`~testbench.run_setup.build_setup` from the procedure's scenario and the plant FMU (with
its interface), as ``gcmpc-bench run`` builds it, and run by
:func:`testbench.master.run_scenario` into its own folder (``timeseries.csv``, ``summary.json``
and the ``scenario.toml`` that replays it with ``gcmpc-bench run``). The procedure judges the
run from the recorded series with :mod:`testbench.regulation.criteria` and adds the verdict to
the run's ``summary.json`` under ``"regulation"``.

Angles: the regulations define their steering inputs in handwheel degrees (A, the amplitudes,
the rates below); the bench's driver tables are road-wheel angles. Each run converts with the
steering ratio of its setup's vehicle (``RunSetup.vehicle.steering_ratio``, the plant
interface's ``[vehicle]``): road wheel = handwheel / ratio, so the driver turns the handwheel
by the regulation's angle and the recorded ``handwheel`` column is in the regulation's units.

- :func:`measure_reference_angle`: FMVSS 126 S7.6 slowly increasing steer, left and right, on
  the plant under test with ``reference_controller`` (default: the unassisted car, so that every
  controller is then tested with the same steering inputs), A = mean of |A_left|, |A_right|
  rounded to 0.1 deg (the simulation repeats exactly, so one run per direction stands for the
  regulation's three).
- :func:`fmvss126_series`: the sine-with-dwell series (S7.9), left first then right first.
- :func:`iso7401_step`: the ISO 7401 step input at 80 km/h to 4 m/s^2.
- :func:`iso3888_speed_search`: ISO 3888-2 at increasing entry speeds, the highest that passes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.vehicle import VehicleParams
from testbench.plant_interface import PlantInterface
from testbench.regulation.criteria import (
    G,
    SineWithDwellLimits,
    amplitude_series,
    reference_angle_from_sis,
    sine_with_dwell_metrics,
    step_response_metrics,
)
from testbench.regulation.judge import mark_failed_run
from testbench.results import read_timeseries, write_json
from testbench.run_setup import RunSetup, build_setup, make_controller_for, plant_interface_for
from testbench.scenario import Scenario, load_scenario

SIS_SCENARIO = "fmvss126_sis"
SWD_SCENARIO = "fmvss126_sine_with_dwell"
STEP_SCENARIO = "iso7401_step_steer"
DLC_SCENARIO = "iso3888_2"
# the regulations' steering inputs, handwheel degrees
SIS_RATE_HW_DEG_S = 13.5  # deg/s, FMVSS 126 S7.6.1 slowly increasing steer
SIS_MAX_HW_DEG = 120.0  # deg, where the ramp stops (never reached: 0.5 g comes first)
ISO7401_RATE_HW_DEG_S = 400.0  # deg/s, ISO 7401 step input (the standard asks 200-500 deg/s)
ISO7401_AY = 4.0  # m/s^2, ISO 7401 steady-state lateral acceleration of the step
KMH = 1.0 / 3.6  # m/s per km/h
FMVSS126_LIMITS = SineWithDwellLimits()


@dataclass(frozen=True)
class PlantUnderTest:
    """A plant FMU and its plant interface (checked against the FMU's model description); the
    vehicle of a run is its setup's, from the interface's ``[vehicle]``."""

    name: str
    fmu: Path
    interface: PlantInterface

    @classmethod
    def load(cls, fmu: str | Path, interface: PlantInterface | None = None) -> PlantUnderTest:
        from fmpy import read_model_description

        path = Path(fmu)
        iface = plant_interface_for(path, interface)
        return cls(read_model_description(str(path), validate=False).modelName, path, iface)

    @classmethod
    def bundled(cls, model: str) -> PlantUnderTest:
        """A bundled plant by model name ("SingleTrack", "TwoTrack"), built if missing."""
        from testbench.bundled_plant import default_plant

        return cls.load(default_plant(model))


class Controllers:
    """Run setups with the suite's controller settings, and their controllers built once per
    design (name, vehicle, box, step, settings) and reused across runs (the bench resets a
    controller before every run, so a run does not depend on the runs before it)."""

    def __init__(self, config: dict[str, dict[str, Any]] | None = None) -> None:
        self.config = config or {}
        self._made: dict[str, Any] = {}

    def setup(self, put: PlantUnderTest, sc: Scenario, name: str) -> RunSetup:
        """The setup of one run of ``sc`` on ``put`` with controller ``name``."""
        return build_setup(sc, put.fmu, name, interface=put.interface,
                           controller_settings=self.config.get(name, {}))

    def get(self, setup: RunSetup) -> Any:
        """The controller of ``setup``."""
        key = repr((setup.controller, setup.design_vehicle, setup.box, setup.step,
                    sorted(setup.controller_settings.items())))
        if key not in self._made:
            self._made[key] = make_controller_for(setup)
        return self._made[key]


def _handwheel_setup(put: PlantUnderTest, sc: Scenario, controllers: Controllers,
                     controller: str, road_wheel: dict[str, Any] | None = None,
                     **handwheel_deg: float) -> RunSetup:
    """The setup of ``sc`` with driver fields ``road_wheel`` as given and ``handwheel_deg``
    (handwheel degrees, deg/s) converted to the road-wheel values of the driver table with the
    steering ratio of the setup's vehicle."""
    ratio = controllers.setup(put, sc, controller).vehicle.steering_ratio
    spec = {**sc.driver_spec, **(road_wheel or {}),
            **{k: v / ratio for k, v in handwheel_deg.items()}}
    return controllers.setup(put, sc.with_overrides(driver_spec=spec), controller)


def _run(setup: RunSetup, out: Path, controllers: Controllers) -> tuple[
        dict[str, Any], dict[str, Any]]:
    from testbench.campaign.spec import scenario_toml
    from testbench.master import run_scenario

    out.mkdir(parents=True, exist_ok=True)
    # the run's exact scenario, for `gcmpc-bench run OUT/scenario.toml --bus none --plant FMU`
    (out / "scenario.toml").write_text(scenario_toml(setup.scenario))
    res = run_scenario(setup, out, controller=controllers.get(setup))
    ts = read_timeseries(out / "timeseries.csv") if res.summary.get("steps", 0) else {}
    return res.summary, ts


def _record(out: Path, summary: dict[str, Any], block: dict[str, Any]) -> None:
    """Add the verdict to the run's summary; its ``margins`` (if any) join the run's robustness
    entry as ``regulation/<name>`` (:mod:`testbench.robustness`), ``min`` taken again."""
    from testbench.robustness import regulation_margins, with_min

    summary["regulation"] = block
    rob = summary.get("robustness")
    reg = regulation_margins(block)
    if isinstance(rob, dict) and reg:
        envelope = {k: v for k, v in rob.items()
                    if k not in ("min", "argmin") and not k.startswith("regulation/")}
        summary["robustness"] = with_min({**envelope, **reg})
    write_json(out / "summary.json", summary)


# ---------------------------------------------------------------------------------------------
# FMVSS 126
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReferenceAngle:
    A_deg: float  # handwheel deg
    per_direction: dict[str, float]
    max_ay: dict[str, float]  # m/s^2 reached in each run
    vehicle: VehicleParams  # the runs' vehicle (their setups')


def measure_reference_angle(put: PlantUnderTest, out_dir: Path, controllers: Controllers,
                            reference_controller: str = "none") -> ReferenceAngle:
    """S7.6: A on ``put`` (see the module docstring)."""
    base = load_scenario(SIS_SCENARIO)
    per: dict[str, float] = {}
    max_ay: dict[str, float] = {}
    vehicles: list[VehicleParams] = []
    for direction, sign in (("left", 1.0), ("right", -1.0)):
        setup = _handwheel_setup(put, base, controllers, reference_controller,
                                 rate_deg_s=sign * SIS_RATE_HW_DEG_S, max_deg=SIS_MAX_HW_DEG)
        vehicles.append(setup.vehicle)
        out = out_dir / f"sis-{direction}"
        summary, ts = _run(setup, out, controllers)
        if not summary.get("completed"):
            raise RuntimeError(f"slowly increasing steer ({direction}) on {put.name} failed: "
                               f"{summary.get('error')}")
        a = reference_angle_from_sis(ts["handwheel"], ts["ay"])
        per[direction] = a
        max_ay[direction] = float(np.max(np.abs(ts["ay"])))
        _record(out, summary, {"standard": "FMVSS126", "procedure": "S7.6 slowly increasing "
                               "steer", "direction": direction, "A_deg": a,
                               "max_abs_ay": max_ay[direction]})
    A = round(float(np.mean([abs(v) for v in per.values()])), 1)
    return ReferenceAngle(A, per, max_ay, vehicles[-1])


def sine_with_dwell_run(put: PlantUnderTest, controllers: Controllers, controller: str,
                        A_deg: float, amplitude_deg: float, direction: str, out: Path,
                        limits: SineWithDwellLimits = FMVSS126_LIMITS) -> dict[str, Any]:
    """One sine-with-dwell run of handwheel amplitude ``amplitude_deg`` (A = ``A_deg``, both
    handwheel degrees), judged; returns the ``summary["regulation"]`` block. The driver's
    ``max_deg`` (the scenario's) caps the handwheel amplitude."""
    base = load_scenario(SWD_SCENARIO)
    setup = _handwheel_setup(put, base, controllers, controller,
                             {"amplitude_factor": amplitude_deg / A_deg, "direction": direction},
                             reference_angle_deg=A_deg)
    summary, ts = _run(setup, out, controllers)
    block: dict[str, Any]
    try:
        res = sine_with_dwell_metrics(
            ts["t"], ts["handwheel"], ts["r"], ts["vx"], ts["vy"], ts["psi"], ts["ay"],
            direction=direction, amplitude_deg=amplitude_deg, reference_angle_deg=A_deg,
            gvwr_kg=setup.vehicle.m, limits=limits)
        block = res.as_summary()
    except (KeyError, IndexError, ValueError) as exc:
        # the record cannot be judged (a column missing, too short): invalid, not a FAIL
        block = {"standard": "FMVSS126", "direction": direction, "amplitude_deg": amplitude_deg,
                 "amplitude_factor": amplitude_deg / A_deg, "yaw_ratio_1s": math.nan,
                 "yaw_ratio_1_75s": math.nan, "lateral_displacement_m": math.nan,
                 "counts": amplitude_deg / A_deg >= limits.counts_from_factor - 1e-9,
                 "pass": None, "error": f"{type(exc).__name__}: {exc}", "margins": {}}
    if not summary.get("completed"):  # the run itself failed (plant or controller): a FAIL
        mark_failed_run(block, summary.get("error"))
    block["A_deg"] = A_deg
    _record(out, summary, block)
    return block


def run_verdict(block: dict[str, Any]) -> str:
    """"pass", "FAIL" or "invalid" (not judged: ``pass`` None) of one judged run's block."""
    p = block.get("pass")
    return "invalid" if p is None else ("pass" if p else "FAIL")


def fmvss126_series(put: PlantUnderTest, controller_name: str, A_deg: float, out_dir: Path,
                    controllers: Controllers, directions: Iterable[str] = ("left", "right"),
                    amplitudes: list[float] | None = None,
                    progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """S7.9: the amplitude series (default :func:`criteria.amplitude_series` of A) in each
    direction; one judged block per run, with plant and controller."""
    amps = amplitudes if amplitudes is not None else amplitude_series(A_deg)
    rows = []
    for direction in directions:
        for k, amp in enumerate(amps):
            out = out_dir / f"{direction}-{k:02d}-{amp:.1f}deg"
            block = sine_with_dwell_run(put, controllers, controller_name, A_deg, amp,
                                        direction, out)
            rows.append({"plant": put.name, "controller": controller_name, "run_dir": str(out),
                         **block})
            if progress:
                progress(f"{put.name}/{controller_name} {direction} {amp:.1f} deg: "
                         f"{run_verdict(block)}")
    return rows


# ---------------------------------------------------------------------------------------------
# ISO 7401
# ---------------------------------------------------------------------------------------------
def iso7401_step(put: PlantUnderTest, controller_name: str, A_deg: float, out: Path,
                 controllers: Controllers, ay_target: float = ISO7401_AY) -> dict[str, Any]:
    """ISO 7401 step input to ``ay_target`` (handwheel angle from A, linear in ay); metrics of
    the yaw rate and the lateral acceleration."""
    base = load_scenario(STEP_SCENARIO)
    angle = round(A_deg * ay_target / (0.3 * G), 1)  # handwheel deg
    setup = _handwheel_setup(put, base, controllers, controller_name, angle_deg=angle,
                             rate_deg_s=ISO7401_RATE_HW_DEG_S)
    summary, ts = _run(setup, out, controllers)
    block: dict[str, Any] = {"standard": "ISO7401", "handwheel_deg": angle,
                             "completed": bool(summary.get("completed"))}
    if summary.get("completed"):
        yr = step_response_metrics(ts["t"], ts["handwheel"], ts["r"])
        la = step_response_metrics(ts["t"], ts["handwheel"], ts["ay"])
        block |= {"yaw_rate": yr.as_dict(), "lateral_acceleration": la.as_dict(),
                  "yaw_rate_gain_1_s": yr.steady_state / math.radians(angle)}
    else:
        block["error"] = summary.get("error")
    _record(out, summary, block)
    return {"plant": put.name, "controller": controller_name, "run_dir": str(out), **block}


# ---------------------------------------------------------------------------------------------
# ISO 3888-2
# ---------------------------------------------------------------------------------------------
def iso3888_run(put: PlantUnderTest, controllers: Controllers, controller: str,
                speed_kmh: float, out: Path) -> dict[str, Any]:
    """One ISO 3888-2 run at entry ``speed_kmh``: pass = completed and no cone touched."""
    from testbench.regulation.iso3888 import Iso3888Course

    base = load_scenario(DLC_SCENARIO)
    d = base.driver_spec
    course = Iso3888Course(d["vehicle_width"], d["vehicle_length"], d["course_start"])
    v = speed_kmh * KMH
    duration = math.ceil((course.x_end + 15.0) / v / base.step) * base.step
    sc = base.with_overrides(driver_spec={**d, "entry_speed": v}, vx0=v,
                             duration=round(duration, 9))
    summary, ts = _run(controllers.setup(put, sc, controller), out, controllers)
    block: dict[str, Any] = {"standard": "ISO3888-2", "entry_speed_kmh": speed_kmh,
                             "completed": bool(summary.get("completed"))}
    if ts:
        clear = course.clearance(ts["X"], ts["Y"], ts["psi"])
        finished = bool(np.max(ts["X"]) - course.vehicle_length / 2 > course.x_end)
        block |= {"min_clearance_m": float(np.min(clear)),
                  "cones_touched": bool(np.min(clear) < 0.0), "course_finished": finished,
                  "exit_speed_kmh": float(ts["vx"][-1] / KMH),
                  "max_abs_ay": float(np.max(np.abs(ts["ay"])))}
        block["pass"] = bool(block["completed"] and finished and not block["cones_touched"])
    else:
        block["pass"] = False
    _record(out, summary, block)
    return {**block, "run_dir": str(out)}


def iso3888_speed_search(put: PlantUnderTest, controller_name: str, out_dir: Path,
                         controllers: Controllers, speeds_kmh: Iterable[float],
                         refine_kmh: float = 1.0) -> dict[str, Any]:
    """Every speed of ``speeds_kmh`` (ascending), then bisection between the highest passing
    speed and the next (failing) one down to ``refine_kmh``; the highest passing entry speed."""
    runs: dict[float, dict[str, Any]] = {}

    def run(v: float) -> bool:
        if v not in runs:
            runs[v] = iso3888_run(put, controllers, controller_name, v,
                                  out_dir / f"{v:05.1f}kmh")
        return bool(runs[v]["pass"])

    grid = sorted(float(v) for v in speeds_kmh)
    for v in grid:
        run(v)
    passing = [v for v in grid if runs[v]["pass"]]
    if passing and passing[-1] != grid[-1]:
        lo = passing[-1]
        hi = grid[grid.index(lo) + 1]
        while hi - lo > refine_kmh + 1e-9:
            mid = round((lo + hi) / 2, 2)
            if run(mid):
                lo = mid
            else:
                hi = mid
    best = max((v for v, r in runs.items() if r["pass"]), default=None)
    return {"plant": put.name, "controller": controller_name, "highest_pass_kmh": best,
            "runs": [runs[v] for v in sorted(runs)]}
