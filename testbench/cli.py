"""``gcmpc-bench``: run scenarios on the co-simulation bench.

    gcmpc-bench run [SCENARIO] [--controller gcmpc|nominal|none] [--seed N] [--out DIR]
                    [--plant FMU] [--interface TOML] [--realtime] [--compare BASELINE]
                    [--bus local|virtual|none|socketcan|...] [--channel CH]
                    [--can-loss P] [--can-delay P] [--can-burst N] [--can-seed S]
                    [--can-key-env NAME | --can-key-file PATH] [--ecu inprocess|external]
                    [--wait-timeout S]
                    [--uncertainty FILE.toml|scenario] [--friction-unknown]
                    [--deadline-ms MS]
    gcmpc-bench calibrate --plant FMU [--interface TOML] [--out FILE.toml]
    gcmpc-bench list

Defaults: the paper's slalom, the GCMPC, seed 0, the bundled SingleTrack FMI 2.0 plant (built if
missing), the in-process CAN bus (local), results in ``results/<scenario>-<controller>-s<seed>``.
Exit status 0 when every run completed, 1 when one failed mid-run (its summary says why), 2 when
the run could not be set up (bad scenario, a plant FMU that does not fit, a part that cannot run
at the scenario's step, bad CAN fault settings): one ``error:`` message and nothing written.
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
from pathlib import Path
from typing import Any

from gcmpc_fmu.controllers import available_controllers
from gcmpc_fmu.settings_arg import parse_settings
from testbench.bundled_plant import default_plant
from testbench.calibrate.cli import register as register_calibrate
from testbench.campaign.cli import register as register_campaign
from testbench.can_path_factory import CanPathFactory as CanPathFactory  # re-exported
from testbench.can_path_factory import make_path_factory
from testbench.cli_args import check_can_make, out_folder
from testbench.falsify.cli import register as register_falsify
from testbench.master import RunResult, Stopped, run_scenario, stop_on_signals, stop_reason
from testbench.plant_interface import InterfaceError, PlantInterface
from testbench.regulation.cli import register as register_regulation
from testbench.run_setup import (
    SetupError,
    build_setup,
    controller_takes_vehicle,
)
from testbench.scenario import ScenarioError, available_scenarios, load_scenario

REPO_ROOT = Path(__file__).resolve().parents[1]


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def print_summary(results: list[RunResult]) -> None:
    rows = [
        ("max |r|/r_max (robust)", ("max_abs_r_over_r_max", "robust")),
        ("max |r|/r_max (true)", ("max_abs_r_over_r_max", "true")),
        ("max |alpha_r|/peak (robust)", ("max_abs_alpha_r_over_peak", "robust")),
        ("max |alpha_r|/peak (true)", ("max_abs_alpha_r_over_peak", "true")),
        ("max |alpha_f|/peak (true)", ("max_abs_alpha_f_over_peak", "true")),
        ("max |Fyf|/limit (robust)", ("max_abs_Fyf_over_limit", "robust")),
        ("max slack", ("slack", "max")),
        ("rms r - r_ref [rad/s]", ("tracking_rms", "r_minus_r_ref")),
        ("ctrl time p99 [ms]", ("controller_time_ms", "p99")),
    ]
    names = [r.summary.get("controller", "?") for r in results]
    width = max(28, *(len(n) for n in names))
    print(f"{'':30}" + "".join(f"{n:>{width // 2 + 4}}" for n in names))
    for label, (a, b) in rows:
        vals = [_fmt(r.summary.get(a, {}).get(b)) for r in results]
        print(f"{label:30}" + "".join(f"{v:>{width // 2 + 4}}" for v in vals))
    for r in results:
        s = r.summary
        missed = s.get("envelope_missed_by") or {}
        if missed:
            worst = ", ".join(f"{k} +{100 * v:.1f} %" for k, v in
                              sorted(missed.items(), key=lambda kv: -kv[1])[:4])
            print(f"{s.get('controller')}: envelope missed: {worst}")
        for w in s.get("warnings") or []:  # said at set-up or during the run
            print(f"{s.get('controller')}: warning: {w}")
        unc = (s.get("setup") or {}).get("uncertainty_file")
        if unc:
            print(f"{s.get('controller')}: designed on the calibrated set {unc}")
        fe = s.get("friction_estimate")
        if fe:
            print(f"{s.get('controller')}: friction estimate: max |error| "
                  f"{_fmt(fe.get('max_abs_error'))}, true value inside the bound "
                  f"{_fmt(fe.get('inside_fraction'))} of steps, convergence "
                  f"{_fmt(fe.get('convergence_time_s'))} s")
        setups = s.get("controller_setups_in_step")
        if setups:
            print(f"{s.get('controller')}: {setups} set-ups inside steps (designs and driver-model "
                  f"speeds set up on first use, the slowest steps of ctrl time; a deadline "
                  f"sets them up before the run)")
        mv = s.get("model_validity")
        if mv:
            print(f"{s.get('controller')}: model validity: {mv['steps_outside']} of "
                  f"{mv['steps']} steps outside the one-step prediction set, max excess "
                  f"{mv['max_excess']:.3g} (units of the set's bound)")
        print(f"{s.get('controller')}: status {s.get('status_counts')}, "
              f"{'completed' if s.get('completed') else 'FAILED: ' + str(s.get('error'))}; "
              f"results in {r.out_dir}")


def _settings(controller: str, pairs: list[str], deadline_ms: float | None
              ) -> dict[str, Any] | None:
    """The controller settings of ``--set`` and ``--deadline-ms`` for a model-based
    controller (None for the others, e.g. the pass-through of ``--compare none``)."""
    try:
        if not controller_takes_vehicle(controller):
            return None
    except ValueError:  # an unknown name: the run setup refuses it with the list of names
        return None
    try:
        out = parse_settings(pairs)
    except ValueError as exc:
        raise SetupError(str(exc)) from None
    out.update(_deadline_setting(controller, deadline_ms) or {})
    return out or None


def _check_deadline_ms(deadline_ms: float | None) -> None:
    if deadline_ms is not None and not (math.isfinite(deadline_ms) and deadline_ms >= 0.0):
        raise SetupError(f"--deadline-ms {deadline_ms}: expected a compute budget > 0 ms, or 0 "
                         "for none")


def _deadline_setting(controller: str, deadline_ms: float | None) -> dict[str, Any] | None:
    """``--deadline-ms`` as a model-based controller's setting: exactly 0 is "no budget", a
    finite value > 0 the budget; anything else (negative, NaN, inf) is refused, so that a typo
    never removes the bound of a real-time run."""
    _check_deadline_ms(deadline_ms)
    try:
        if deadline_ms is None or not controller_takes_vehicle(controller):
            return None
    except ValueError:  # an unknown name: the run setup refuses it with the list of names
        return None
    return {"deadline": deadline_ms / 1e3 if deadline_ms > 0 else None}


def _folder_name(name: str) -> str:
    """``name`` (a controller, e.g. ``fmu:build/fmus/X.fmu``) as one folder / file name part."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def _out_dirs(args: argparse.Namespace, scenario_name: str) -> list[Path]:
    """The results folder of the run and (``--compare``) of the baseline, checked
    (:func:`testbench.cli_args.check_can_make`: the run makes them when it starts, a run refused
    before it starts writes nothing): one that cannot be made is a SetupError naming --out."""
    outs = []
    for i, name in enumerate([args.controller] + ([args.compare] if args.compare else [])):
        if args.out:
            base = Path(args.out)
            out = base if i == 0 else base.parent / f"{base.name}-{_folder_name(name)}"
        else:
            out = REPO_ROOT / "results" / f"{scenario_name}-{_folder_name(name)}-s{args.seed}"
        outs.append(out)
    for out in outs:
        try:
            check_can_make(out)
        except OSError as exc:
            raise SetupError(f"--out {out}: cannot make the results folder: "
                             f"{exc.strerror or exc}") from None
    return outs


def cmd_run(args: argparse.Namespace) -> int:
    controllers = [args.controller] + ([args.compare] if args.compare else [])
    try:
        _check_deadline_ms(args.deadline_ms)
        if args.compare is not None and args.compare == args.controller:
            raise SetupError(f"--compare {args.compare}: the baseline is the run's own "
                             "controller; compare with another one")
        if args.uncertainty not in (None, "scenario") and Path(args.uncertainty).is_dir():
            raise SetupError(f"--uncertainty {args.uncertainty}: a folder, not a calibration "
                             "file")
        scenario = load_scenario(args.scenario)
        if args.friction_unknown:
            scenario = scenario.with_overrides(friction_known=False)
        interface = PlantInterface.load(args.interface) if args.interface else None
        plant = Path(args.plant) if args.plant else default_plant(fmi=args.fmi)
        setups = [build_setup(scenario, plant, name, seed=args.seed, interface=interface,
                              plant_kind=args.plant_kind,
                              uncertainty=args.uncertainty, realtime=args.realtime,
                              controller_settings=_settings(name, args.set, args.deadline_ms))
                  for name in controllers]
        can_settings = dict(scenario.can) | {k: v for k, v in (
            ("loss", args.can_loss), ("delay", args.can_delay), ("burst", args.can_burst),
            ("seed", args.can_seed), ("key_env", args.can_key_env),
            ("key_file", args.can_key_file), ("wait_timeout", args.wait_timeout))
            if v is not None}
        if args.bus == "none" and any(k in can_settings for k in ("loss", "delay", "burst")):
            raise SetupError("CAN fault injection needs a CAN bus (--bus local, virtual, "
                             "socketcan, ...)")
        factory = make_path_factory(args.bus, args.channel, args.realtime, args.ecu,
                                    can_settings)
        if factory is not None:
            factory.check(scenario.step)
        outs = _out_dirs(args, scenario.name)
        results = []
        for setup, out in zip(setups, outs, strict=True):
            results.append(run_scenario(setup, out, path_factory=factory,
                                        realtime=args.realtime,
                                        progress=not args.quiet and sys.stderr.isatty()))
    except (ScenarioError, SetupError, InterfaceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from testbench.figures import figure3

    main = results[0]
    if main.summary.get("steps", 0) > 0:
        title = f"{scenario.name}: {main.summary.get('controller')} (seed {args.seed})"
        png = figure3(main.out_dir, main.out_dir / "figure3.png", title=title)
        print(f"figure: {png}")
        if len(results) > 1 and results[1].summary.get("steps", 0) > 0:
            png2 = figure3(main.out_dir,
                           main.out_dir / f"figure3-vs-{_folder_name(args.compare)}.png",
                           baseline_dir=results[1].out_dir,
                           labels=(args.controller, args.compare), title=title)
            print(f"figure: {png2}")
    print_summary(results)
    return 0 if all(r.ok for r in results) else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gcmpc-bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="run one scenario")
    run.add_argument("scenario", nargs="?", default="slalom",
                     help=f"bundled name ({', '.join(available_scenarios())}) or a .toml path")
    run.add_argument("--controller", default="gcmpc",
                     help=f"{' | '.join(available_controllers())} (fmu:PATH: a GCMPC_DAS FMU; "
                          "gcmpc-c: the same DAS as compiled C, in process)")
    run.add_argument("--compare", default=None, help="also run this baseline and overlay it")
    run.add_argument("--seed", type=int, default=0, help="tire-variation seed")
    run.add_argument("--out", type=out_folder, default=None, help="results folder")
    run.add_argument("--plant", default=None, help="plant FMU (default: bundled SingleTrack)")
    run.add_argument("--fmi", default="2", choices=["2", "3"],
                     help="FMI version of the bundled plant")
    run.add_argument("--interface", default=None, help="plant interface TOML")
    run.add_argument("--plant-kind", default="auto", choices=["auto", "cs", "me"],
                     help="co-simulation or model exchange (auto: CS when the FMU has both)")
    run.add_argument("--bus", default="local",
                     help="CAN interface for the control path: local (in-process, no copies), "
                          "a python-can name (virtual, socketcan, ...), or 'none'")
    run.add_argument("--channel", default=None, help="CAN channel (e.g. vcan0)")
    run.add_argument("--ecu", default="inprocess", choices=["inprocess", "external"],
                     help="run the ECU in this process, or expect one on the bus (gcmpc-ecu)")
    run.add_argument("--wait-timeout", type=float, default=None,
                     help="s each step waits for the command over CAN (default: 1 s in lockstep "
                          "with an external ECU, one period in real time)")
    run.add_argument("--realtime", action="store_true", help="pace the run at wall-clock speed")
    run.add_argument("--can-loss", type=float, default=None,
                     help="CAN fault injection: probability a frame is lost (both directions)")
    run.add_argument("--can-delay", type=float, default=None,
                     help="CAN fault injection: probability a frame is delayed by one cycle")
    run.add_argument("--can-burst", type=int, default=None,
                     help="CAN fault injection: frames lost in a row once every second")
    run.add_argument("--can-seed", type=int, default=None, help="seed of the CAN fault draws")
    run.add_argument("--can-key-env", default=None,
                     help="authenticated CAN frames: environment variable holding the SecOC key")
    run.add_argument("--can-key-file", default=None,
                     help="authenticated CAN frames: SecOC key file (32 hex digits)")
    run.add_argument("--deadline-ms", type=float, default=None,
                     help="compute budget of one controller step [ms], finite >= 0 (0: no "
                          "budget; default: none in lockstep, the controller's own, "
                          "DasSettings.deadline, with --realtime)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="a setting of the model-based controllers, e.g. qp_norm='\"polygon\"' "
                          "(repeatable; VALUE is JSON or a Python literal)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--uncertainty", default=None,
                     help="calibration file whose box the controller designs on, or 'scenario' "
                          "(default: the scenario's [tires] uncertainty, else the plant's "
                          "bundled calibration, else the scenario's box)")
    run.add_argument("--friction-unknown", action="store_true",
                     help="do not tell the controller the scenario's friction level")
    run.set_defaults(func=cmd_run)
    register_campaign(sub)
    register_falsify(sub)
    register_regulation(sub)
    register_calibrate(sub)
    lst = sub.add_parser("list", help="list bundled scenarios and controllers")
    lst.set_defaults(func=lambda a: _list())
    args = ap.parse_args(argv)
    # SIGINT and SIGTERM (kill, timeout, a CI job's or a scheduler's limit) stop a command the
    # same way: raised as testbench.master.Stopped, each run writes its summary naming the
    # signal and closes its files, a campaign's workers are stopped; one line, exit 128 + N
    with stop_on_signals() as stop:
        try:
            rc = int(args.func(args))
        except KeyboardInterrupt as exc:
            where = exc.out_dirs if isinstance(exc, Stopped) else []
            print(f"{stop_reason(exc)}: " + (
                f"the summary and the rows so far are in {', '.join(map(str, where))}" if where
                else "stopped before the command finished"), file=sys.stderr)
            rc = 128 + (stop.signum or signal.SIGINT)
        if stop.raised and stop.signum is not None:  # a subcommand that caught it (130)
            rc = 128 + stop.signum
    return rc


def _list() -> int:
    from testbench.run_setup import available_controllers

    print("scenarios:", ", ".join(available_scenarios()))
    print("controllers:", ", ".join(available_controllers()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
