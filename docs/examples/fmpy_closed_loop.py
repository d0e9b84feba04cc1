"""A third-party master: the plant FMU and the GCMPC_DAS controller FMU stepped with plain fmpy.

    python docs/examples/fmpy_closed_loop.py [PLANT_FMU] [CONTROLLER_FMU]

(defaults build/fmus/SingleTrack-fmi2.fmu and build/fmus/GCMPC_DAS-fmi2.fmu, built by
``python -m fmu_build --all``). Nothing of this repository is imported: the loop only uses the
FMUs' model descriptions. Every 20 ms (the controller's period, its ``Ts`` variable):
read vx, vy, r from the plant; set them and the driver's road-wheel request on the controller;
``doStep`` the controller (it computes the command for the coming period from these inputs);
set its ``delta`` as the plant's ``delta_cmd``; ``doStep`` the plant. The driver: a 10 deg,
0.5 Hz road-wheel sine at a constant 20 m/s. Prints the largest yaw rate, the controller's
largest yaw-rate bound use and its status / reason counts (the codes are listed in the
controller's model description); exit code 1 if a command was not finite.
"""

from __future__ import annotations

import math
import shutil
import sys
from collections import Counter

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def open_fmu(path: str, name: str) -> tuple[FMU2Slave, dict[str, int], dict[str, object], str]:
    md = read_model_description(path)
    where = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=where,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, \
        {v.name: v.start for v in md.modelVariables}, where


def main(argv: list[str]) -> int:
    plant_path = argv[1] if len(argv) > 1 else "build/fmus/SingleTrack-fmi2.fmu"
    ctrl_path = argv[2] if len(argv) > 2 else "build/fmus/GCMPC_DAS-fmi2.fmu"
    plant, pv, _, pdir = open_fmu(plant_path, "plant")
    ctrl, cv, cstart, cdir = open_fmu(ctrl_path, "das")
    h = float(cstart["Ts"])
    vx0, amp, freq, t_end = 20.0, math.radians(10.0), 0.5, 10.0
    plant.setupExperiment(startTime=0.0)
    plant.setReal([pv["vx0"]], [vx0])
    plant.enterInitializationMode()
    plant.exitInitializationMode()
    ctrl.setupExperiment(startTime=0.0)
    ctrl.enterInitializationMode()
    ctrl.exitInitializationMode()
    meas = [pv["vx"], pv["vy"], pv["r"]]
    inputs = [cv["vx"], cv["vy"], cv["r"], cv["delta_driver"]]
    out = [cv["delta"], cv["r_max"]]
    status: Counter[int] = Counter()
    reasons: Counter[int] = Counter()
    r_peak = use_peak = 0.0
    bad = 0
    for k in range(round(t_end / h)):
        t = k * h
        vx, vy, r = plant.getReal(meas)
        driver = amp * math.sin(2.0 * math.pi * freq * t)
        ctrl.setReal(inputs, [vx, vy, r, driver])
        ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        delta, r_max = ctrl.getReal(out)
        code, reason = ctrl.getInteger([cv["status"], cv["reason"]])
        status[code] += 1
        reasons[reason] += 1
        if not math.isfinite(delta):
            bad += 1
            delta = 0.0
        plant.setReal([pv["delta_cmd"]], [delta])
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        r_peak = max(r_peak, abs(r))
        if r_max > 0:
            use_peak = max(use_peak, abs(r) / r_max)
    for f, d in ((plant, pdir), (ctrl, cdir)):
        f.terminate()
        f.freeInstance()
        shutil.rmtree(d, ignore_errors=True)
    print(f"steps {sum(status.values())}  max |r| {r_peak:.4f} rad/s  max |r|/r_max "
          f"{use_peak:.3f}  status codes {dict(sorted(status.items()))}  reason codes "
          f"{dict(sorted(reasons.items()))}  non-finite {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
