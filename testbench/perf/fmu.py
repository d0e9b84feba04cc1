"""Benchmark of the plant FMUs: microseconds per 20 ms co-simulation step, the bench's path
against fmpy's default calls, side by side in one run.

One measured step sets all 8 inputs, advances ``doStep(0.02)`` (20 RK4 substeps at
h_int = 1 ms) and reads the outputs, with the value references resolved once, timed as:

- ``fmpy default``: ``setReal``/``setFloat64``, ``doStep``, ``getReal``/``getFloat64`` of
  fmpy's ``FMU2Slave`` / ``FMU3Slave`` (each call builds its ctypes arrays from lists, checks
  and can log),
- ``plant``: :class:`testbench.plant_cs.FmuPlant` as the master drives it
  (``set_input`` for the steering and the traction demand, ``set_inputs`` for the six tire
  scales, ``step``, ``outputs()`` as a dict of SI values by role): the FMU's C functions called
  directly with ctypes arrays built once at ``start``,
- ``plant ctypes``: the same with ``step_path="ctypes"``, the fallback without a C compiler
  (three ctypes calls: SetReal, DoStep, GetReal; ``plant`` is the default, one call of the
  helper ``fmu_build/plant_calls`` doing the three),
- ``C doStep``: the plant's ``doStep`` call alone (the model's 20 RK4 substeps plus one ctypes
  call): the floor under them all.

``python -m testbench.perf fmu [-- --steps N --warmup N --baseline TREE --rounds N]``;
``--baseline`` times another checkout's ``FmuPlant`` (``git archive main | tar -x -C TREE``)
alternating with this tree's in the same run. Prints median / p99 / max in us
per step and the real-time factor; the target for the bench's path is a median <= 8 us.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

import fmu_build
from testbench.plant_cs import FmuPlant

INPUTS = ("delta_cmd", "ax_cmd", "Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
          "Rmu_f_scale", "Rmu_r_scale")
OUTPUTS = ("X", "Y", "psi", "vx", "vy", "r", "ay", "beta", "alpha_f", "alpha_r", "Fyf", "Fyr",
           "delta", "Fzf", "Fzr")
INPUT_ROLES = ("steering", "accel", "Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
               "Rmu_f_scale", "Rmu_r_scale")
TS = 0.02  # s, communication step


def _steering(t: float) -> float:
    return 0.05 * math.sin(2 * math.pi * 0.5 * t)


def time_fmpy_default(fmu_path: str, steps: int) -> np.ndarray:
    """Per-step wall times [s] of ``steps`` set-inputs / doStep / get-outputs cycles through
    fmpy's slave classes."""
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    in_vr = [vr[n] for n in INPUTS]
    out_vr = [vr[n] for n in OUTPUTS]
    unzip = extract(fmu_path, unzipdir=tempfile.mkdtemp(prefix="perf-fmu-"))
    fmi2 = md.fmiVersion.startswith("2")
    cls = FMU2Slave if fmi2 else FMU3Slave
    slave = cls(guid=md.guid, unzipDirectory=unzip,
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="perf")
    try:
        slave.instantiate()
        if fmi2:
            slave.setReal([vr["vx0"]], [20.0])
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            set_in, get_out = slave.setReal, slave.getReal
        else:
            slave.setFloat64([vr["vx0"]], [20.0])
            slave.enterInitializationMode(startTime=0.0)
            set_in, get_out = slave.setFloat64, slave.getFloat64
        slave.exitInitializationMode()
        durations = np.empty(steps)
        t = 0.0
        inputs = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
        for k in range(steps):
            inputs[0] = _steering(t)
            t0 = time.perf_counter()
            set_in(in_vr, inputs)
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=TS)
            get_out(out_vr)
            durations[k] = time.perf_counter() - t0
            t = (k + 1) * TS
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return durations


def time_plant(fmu_path: str, steps: int, c_only: bool = False,
               plant_cls: Any = FmuPlant, step_path: str | None = None) -> np.ndarray:
    """Per-step wall times [s] of the bench's plant as the master drives it: steering and
    traction by ``set_input``, the six tire scales by ``set_inputs``, ``step``, ``outputs()``;
    with ``c_only`` the C ``doStep`` call alone (inputs still set, untimed). ``plant_cls``: the
    plant class (a baseline tree's ``FmuPlant``; ``c_only`` needs this tree's); ``step_path``:
    this tree's ``FmuPlant(step_path=...)`` (None: the class's default)."""
    plant = plant_cls(fmu_path) if step_path is None else plant_cls(fmu_path, step_path=step_path)
    try:
        plant.start(0.0, role_parameters={"vx0": 20.0})
        durations = np.empty(steps)
        scales = dict.fromkeys(INPUT_ROLES[2:], 1.0)
        set_input: Callable[[str, float], None] = plant.set_input
        calls: Any = plant.calls
        t = 0.0
        for k in range(steps):
            steering = _steering(t)
            if c_only:
                set_input("steering", steering)
                set_input("accel", 0.0)
                plant.set_inputs(scales)
                calls.set_inputs()
                calls.t.value, calls.h.value = t, TS
                t0 = time.perf_counter()
                calls.do_step()
                durations[k] = time.perf_counter() - t0
            else:  # as the master: steering and traction one by one, the tire scales at once
                t0 = time.perf_counter()
                set_input("steering", steering)
                set_input("accel", 0.0)
                plant.set_inputs(scales)
                plant.step(t, TS)
                plant.outputs()
                durations[k] = time.perf_counter() - t0
            t = (k + 1) * TS
    finally:
        plant.close()
    return durations


def baseline_plant(tree: str | Path) -> Any:
    """The ``FmuPlant`` class of another checkout's ``testbench/plant_cs.py`` (a baseline: e.g.
    ``git archive main | tar -x -C /tmp/base``), loaded as its own module beside this tree's
    (the rest of ``testbench`` is this tree's)."""
    path = Path(tree) / "testbench" / "plant_cs.py"
    spec = importlib.util.spec_from_file_location("baseline_plant_cs", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"no plant module at {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module.FmuPlant


def _row(label: str, d_us: np.ndarray, steps: int) -> str:
    rt = d_us.sum() / 1e6 / (steps * TS)
    return (f"  {label:<13} median {np.median(d_us):6.2f} us  p99 {np.percentile(d_us, 99):6.2f} us"
            f"  max {d_us.max():7.2f} us  ({rt:.2e} x real time)")


def main(argv: list[str]) -> int:
    """Print median / p99 / max microseconds per step, fmpy default and the bench's plant, for
    the FMI 2 and FMI 3 SingleTrack FMUs."""
    parser = argparse.ArgumentParser(prog="python -m testbench.perf fmu")
    parser.add_argument("--steps", type=int, default=20000, help="steps per path (default 20000)")
    parser.add_argument("--warmup", type=int, default=500, help="discarded first steps")
    parser.add_argument("--baseline", metavar="TREE",
                        help="also time TREE's testbench/plant_cs.py FmuPlant, alternating with "
                             "this tree's (--rounds times each)")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds with "
                        "--baseline (default 2)")
    args = parser.parse_args(argv)
    base_cls = baseline_plant(args.baseline) if args.baseline else None
    paths = fmu_build.plant_fmus("SingleTrack")
    print(f"SingleTrack plant, {TS * 1e3:.0f} ms step, h_int = 1 ms (20 RK4 substeps), "
          f"{len(INPUTS)} inputs set + outputs read per step ({len(OUTPUTS)} through fmpy, the "
          "interface's through the plant); target: plant median <= 8 us")
    n = args.steps + args.warmup
    for key in ("fmi2", "fmi3"):
        path = str(Path(paths[key]))
        default = time_fmpy_default(path, n)[args.warmup:] * 1e6
        plant = time_plant(path, n, step_path="c")[args.warmup:] * 1e6
        three = time_plant(path, n, step_path="ctypes")[args.warmup:] * 1e6
        floor = time_plant(path, n, c_only=True)[args.warmup:] * 1e6
        print(f"{key} ({args.steps} steps each):")
        print(_row("fmpy default", default, args.steps))
        print(_row("plant", plant, args.steps))
        print(_row("plant ctypes", three, args.steps))
        print(_row("C doStep", floor, args.steps))
        print(f"  plant / fmpy default: median x{np.median(plant) / np.median(default):.2f}")
        if base_cls is not None:
            meds: dict[str, list[float]] = {"baseline": [], "plant": [], "plant ctypes": []}
            for _ in range(args.rounds):
                for label, cls, sp in (("baseline", base_cls, None), ("plant", FmuPlant, "c"),
                                       ("plant ctypes", FmuPlant, "ctypes")):
                    d = time_plant(path, n, plant_cls=cls, step_path=sp)[args.warmup:] * 1e6
                    meds[label].append(float(np.median(d)))
            base = np.median(meds["baseline"])
            print("  alternating rounds, median us: " + "; ".join(
                f"{k} {', '.join(f'{m:.2f}' for m in v)}"
                + ("" if k == "baseline" else f" (x{np.median(v) / base:.3f})")
                for k, v in meds.items()))
    return 0
