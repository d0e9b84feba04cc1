"""``gcmpc-bench calibrate --plant FMU [--interface TOML] [--out FILE.toml]``.

Excites the plant over the controller's operating range, fits the uncertainty set of its
model, checks it on a held-out excitation and writes the calibration file
(``docs/calibration.md``). Exit status 0 on success, 2 when the plant cannot be set up.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from testbench.calibrate.calfile import write_calibration
from testbench.calibrate.excitation import ExcitationSettings
from testbench.calibrate.run import calibrate
from testbench.cli_args import check_can_make, out_file
from testbench.plant_interface import InterfaceError, PlantInterface
from testbench.run_setup import SetupError, plant_interface_for
from testbench.scenario import MAX_STEPS, ScenarioError, load_scenario


def register(sub: Any) -> None:
    ap = sub.add_parser("calibrate", help="calibrate the controller's uncertainty to a plant FMU")
    ap.add_argument("--plant", required=True, help="plant FMU")
    ap.add_argument("--interface", default=None, help="plant interface TOML")
    ap.add_argument("--out", type=out_file, default=None,
                    help="calibration file (default results/<model>.calibration.toml)")
    ap.add_argument("--scenario", default="slalom",
                    help="scenario whose step and uncertainty box (the tire spread) are used")
    ap.add_argument("--segment", type=float, default=ExcitationSettings().duration,
                    help="seconds of excitation per schedule speed")
    ap.add_argument("--seeds", type=int, nargs=2, default=(0, 1),
                    metavar=("TRAIN", "HELD_OUT"), help="excitation seeds")
    ap.add_argument("--plant-kind", default="auto", choices=["auto", "cs", "me"])
    ap.add_argument("--figure", type=out_file, default=None,
                    help="PNG of the residuals beyond the box and the fitted additive bound")
    ap.add_argument("--no-additive", action="store_true",
                    help="the controller's box without the fitted additive channel (the bounds "
                         "are recorded in [additive] only)")
    ap.add_argument("--no-actuator", action="store_true",
                    help="no steering-actuator identification (the model takes the command as "
                         "the tire's angle)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.set_defaults(func=cmd_calibrate)


def _check_arguments(args: argparse.Namespace, step: float) -> None:
    """``--segment``: finite, at least one step of the scenario and at most MAX_STEPS of them;
    ``--seeds``: seeds of numpy's generator (0 <= seed < 2^32)."""
    seg = args.segment
    if not (math.isfinite(seg) and round(seg / step) >= 1):
        raise SetupError(f"--segment {seg}: expected a duration of at least one step "
                         f"({step:g} s)")
    if seg / step > MAX_STEPS:
        raise SetupError(f"--segment {seg}: {seg / step:.3g} steps of {step:g} s; at most "
                         f"{MAX_STEPS:.0e}")
    bad = [x for x in args.seeds if not 0 <= x < 2**32]
    if bad:
        raise SetupError(f"--seeds {' '.join(map(str, args.seeds))}: seeds are integers in "
                         f"[0, 2^32), got {bad}")


def cmd_calibrate(args: argparse.Namespace) -> int:
    try:
        sc = load_scenario(args.scenario)
        iface = PlantInterface.load(args.interface) if args.interface else None
        plant = Path(args.plant)
        iface = plant_interface_for(plant, iface)
        _check_arguments(args, sc.step)
        out = Path(args.out) if args.out else None
        for path in (out, Path(args.figure) if args.figure else None):
            if path is not None:  # before the calibration's minutes, not after
                try:
                    check_can_make(path.parent)
                except OSError as exc:
                    raise SetupError(f"{path}: cannot write there: {exc.strerror or exc}"
                                     ) from None
    except (ScenarioError, SetupError, InterfaceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    settings = ExcitationSettings(duration=args.segment)
    command = "gcmpc-bench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    cal = calibrate(plant, iface, sc.box, sc.step, seeds=tuple(args.seeds), settings=settings,
                    kind=args.plant_kind, progress=not args.quiet and sys.stderr.isatty(),
                    command=command, figure=Path(args.figure) if args.figure else None,
                    additive=not args.no_additive, actuator=not args.no_actuator)
    out = out or Path("results") / f"{cal.plant['model_name']}.calibration.toml"
    header = (f"Uncertainty calibration of plant {cal.plant['model_name']} against the "
              "controller's model\n(docs/calibration.md). Written by: " + command)
    write_calibration(cal, out, header)
    b, (wr, wf) = cal.box, cal.additive_N
    tr, ho = cal.coverage["train"], cal.coverage["held_out"]
    print(f"plant {cal.plant['model_name']} {cal.plant['guid']}")
    fa = cal.actuator_fit
    if cal.actuator is not None:
        ho_a = fa.get("held_out", {})
        print(f"steering actuator: tau {cal.actuator.tau * 1e3:.3f} ms, rate limit "
              f"{cal.actuator.rate_max:.4g} rad/s ({fa['rate_limited']} of {fa['transitions']} "
              f"training steps rate-limited); end-angle error rms {fa['rms_end_error_rad']:.2e} "
              f"rad, max {fa['max_end_error_rad']:.2e} (held-out max "
              f"{ho_a.get('max_end_error_rad', float('nan')):.2e})")
    else:
        print(f"steering actuator: none ({fa.get('reason', '')})")
    af = cal.additive_fit
    print(f"box: C {b.C:g}  mu {b.mu:g}  Rmu {b.R_mu:g}; additive per step: vy {af['vy_m_s']:.4g} "
          f"m/s, r {af['r_rad_s']:.4g} rad/s{'' if af['in_box'] else ' (not in the box)'} "
          "(equivalent front force "
          f"{cal.additive_fit['equivalent_front_N']:.0f} N); force excess beyond the box: "
          f"rear {wr:g} N, front {wf:g} N")
    for tag, c in (("train", tr), ("held-out", ho)):
        print(f"coverage {tag}: box {c['box_inside']}/{c['transitions']} "
              f"({100 * c['box_fraction']:.1f} %), box + additive "
              f"{c['box_and_additive_inside']}/{c['transitions']} "
              f"({100 * c['box_and_additive_fraction']:.1f} %, max ratio "
              f"{c['box_and_additive_max_ratio']:.3f})")
    print(f"wall time {cal.calibration['wall_time_s']:.1f} s; written {out}")
    return 0
