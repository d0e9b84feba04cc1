"""The calibrated set against a bench run's own transitions (closed loop).

    python -m testbench.calibrate.check RUN_DIR [--uncertainty FILE.toml | --scenario-box]

Reads ``RUN_DIR/timeseries.csv`` and ``summary.json`` of a ``gcmpc-bench run``, rebuilds the
one-step transitions (the measured vx, vy, r at t_k, the applied road-wheel angle over
[t_k, t_k + h), the measured vy, r at t_k + h; with a compensated steering actuator, the angle
is the step average from the plant's angle output at t_k) and checks them against the
controller's model with the set (:mod:`testbench.calibrate.model`: the model at the measured
speed, the input of the applied angle; the bench's
:func:`testbench.model_validity.prediction_ratio`), on the steps in the operating range.
Default set: the run's own (its summary's uncertainty file, else its box). Prints the steps
checked, outside (box alone and box with its additive channel: the file's ``[additive]`` fit
when its ``[box]`` does not carry it), the largest ratio.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcmpc_fmu.actuator import SteeringActuator
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.calibrate.calfile import load_calibration
from testbench.calibrate.fit import coverage, operating_range
from testbench.calibrate.record import Transitions


def transitions_from_run(run_dir: Path) -> tuple[Transitions, dict]:
    summary = json.loads((run_dir / "summary.json").read_text())
    with (run_dir / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    col = {k: np.array([float(r[k]) if r.get(k, "") != "" else np.nan for r in rows])
           for k in ("vx", "vy", "r", "delta_applied", "ax_cmd", "delta")}
    n = len(rows) - 1
    tr = Transitions(vx=col["vx"][:n], vy=col["vy"][:n], r=col["r"][:n],
                     delta=col["delta_applied"][:n], ax_cmd=col["ax_cmd"][:n],
                     vy_next=col["vy"][1:], r_next=col["r"][1:], segment=np.zeros(n, int),
                     delta_act=col["delta"][:n], delta_act_next=col["delta"][1:])
    return tr, summary


def run_actuator(summary: dict) -> SteeringActuator | None:
    """The steering actuator the run's controller compensated (its settings'), or None."""
    st = summary.get("setup", {}).get("controller", {}).get("settings", {})
    tau = st.get("actuator_tau")
    if tau is None:
        return None
    return SteeringActuator(float(tau), float(st.get("actuator_rate_max", math.inf)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--uncertainty", default=None, help="calibration file (default: the run's)")
    ap.add_argument("--scenario-box", action="store_true",
                    help="check the run's scenario (tire) box instead")
    args = ap.parse_args(argv)
    tr, s = transitions_from_run(Path(args.run_dir))
    setup = s["setup"]
    vehicle = VehicleParams(**{k: v for k, v in setup["controller_vehicle"].items()})
    if args.scenario_box:
        b = setup["tire_box"]
        box, name = UncertaintyBox(C=b["C"], mu=b["mu"], R_mu=b["Rmu"]), "scenario box"
    elif args.uncertainty or setup.get("uncertainty_file"):
        cal = load_calibration(args.uncertainty or setup["uncertainty_file"])
        box, name = cal.box, cal.source
        af = cal.additive_fit
        if not box.has_additive and "vy_m_s" in af:  # the fitted channel, not in the file's box
            box = replace(box, add_vy=float(af["vy_m_s"]), add_r=float(af["r_rad_s"]))
    else:
        b = setup["uncertainty_box"]
        box, name = UncertaintyBox(C=b["C"], mu=b["mu"], R_mu=b["Rmu"],
                                   add_vy=b.get("add_vy", 0.0), add_r=b.get("add_r", 0.0)), \
            "run box"
    spec = replace(DesignSpec(params=vehicle, box=box), Ts=float(setup["step_s"]))
    act = run_actuator(s)
    if act is not None:  # the tire's angle: the step average from the plant's angle
        tr = tr.with_actuator(act, spec.Ts)
    with single_blas_thread():
        sel = tr.select(operating_range(replace(spec, box=UncertaintyBox()), tr))
        cov = coverage(spec, box, sel)
    n = cov["transitions"]
    print(f"{args.run_dir}: set {name} (C {box.C:g}, mu {box.mu:g}, Rmu {box.R_mu:g}; additive "
          f"vy {box.add_vy:.4g} m/s, r {box.add_r:.4g} rad/s per step); {len(tr)} steps, {n} in "
          "the operating range")
    print(f"  box alone: {n - cov['box_inside']} outside, max ratio {cov['box_max_ratio']:.3f}, "
          f"unexplained {cov['box_unexplained']}")
    print(f"  box + additive: {n - cov['box_and_additive_inside']} outside, max ratio "
          f"{cov['box_and_additive_max_ratio']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
