"""Benchmark of the plant FMUs: microseconds per 20 ms co-simulation step through fmpy.

One measured step = one ``setReal``/``setFloat64`` of all 8 inputs + one ``doStep(0.02)`` (20 RK4
substeps at h_int = 1 ms) + one ``getReal``/``getFloat64`` of all 15 outputs, with the value
references resolved once. Run with ``python -m testbench.perf fmu [-- --steps N]``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

import fmu_build

INPUTS = ("delta_cmd", "ax_cmd", "Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
          "Rmu_f_scale", "Rmu_r_scale")
OUTPUTS = ("X", "Y", "psi", "vx", "vy", "r", "ay", "beta", "alpha_f", "alpha_r", "Fyf", "Fyr",
           "delta", "Fzf", "Fzr")
TS = 0.02  # s, communication step


def time_steps(fmu_path: str, steps: int) -> np.ndarray:
    """Per-step wall times [s] of ``steps`` set-inputs / doStep / get-outputs cycles."""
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
            inputs[0] = 0.05 * math.sin(2 * math.pi * 0.5 * t)
            t0 = time.perf_counter()
            set_in(in_vr, inputs)
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=TS)
            get_out(out_vr)
            durations[k] = time.perf_counter() - t0
            t += TS
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return durations


def main(argv: list[str]) -> int:
    """Print median / p99 / mean microseconds per step for the FMI 2 and FMI 3 FMUs."""
    parser = argparse.ArgumentParser(prog="python -m testbench.perf fmu")
    parser.add_argument("--steps", type=int, default=20000, help="steps per FMU (default 20000)")
    parser.add_argument("--warmup", type=int, default=500, help="discarded first steps")
    args = parser.parse_args(argv)
    paths = fmu_build.plant_fmus("SingleTrack")
    print(f"SingleTrack plant, {TS * 1e3:.0f} ms step, h_int = 1 ms (20 RK4 substeps), "
          f"{len(INPUTS)} inputs set + {len(OUTPUTS)} outputs read per step, target < 20 us")
    for key in ("fmi2", "fmi3"):
        d = time_steps(str(paths[key]), args.steps + args.warmup)[args.warmup:] * 1e6
        rt = d.sum() / 1e6 / (args.steps * TS)
        print(f"{key}: median {np.median(d):6.2f} us  p99 {np.percentile(d, 99):6.2f} us  "
              f"mean {d.mean():6.2f} us  ({args.steps} steps, {rt:.2e} x real time)")
    return 0
