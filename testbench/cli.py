"""``gcmpc-bench``: run scenarios on the co-simulation bench.

    gcmpc-bench run [SCENARIO] [--controller gcmpc|nominal|none] [--seed N] [--out DIR]
                    [--plant FMU] [--interface TOML] [--realtime] [--compare BASELINE]
                    [--bus virtual|none|socketcan|...] [--channel CH]
    gcmpc-bench list

Defaults: the paper's slalom, the GCMPC, seed 0, the bundled SingleTrack FMI 2.0 plant (built if
missing), the in-process virtual CAN bus, results in ``results/<scenario>-<controller>-s<seed>``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from testbench.master import PathFactory, RunResult, run_scenario
from testbench.scenario import ScenarioError, available_scenarios, load_scenario

REPO_ROOT = Path(__file__).resolve().parents[1]


def default_plant(model: str = "SingleTrack", fmi: str = "2") -> Path:
    """The bundled plant FMU, built by ``fmu_build`` if missing or stale."""
    import fmu_build

    built = fmu_build.ensure_built(models=[model])
    key = f"fmi{fmi}"
    for k, path in built.items():
        if (k == key or (isinstance(k, tuple) and key in k) or str(path).endswith(f"-{key}.fmu")) \
                and model in str(path):
            return Path(path)
    raise FileNotFoundError(f"fmu_build did not produce a {model} FMI {fmi} FMU: {built}")


def make_path_factory(bus: str, channel: str | None, realtime: bool,
                      ecu: str = "inprocess") -> PathFactory | None:
    """The control path: ``none`` = controller in-process without CAN; otherwise the CAN bridge
    on python-can interface ``bus`` (lockstep, or the ECU on its own clock with ``realtime``)."""
    if bus == "none":
        return None
    from testbench.can_path import CanPath

    cfg: dict[str, Any] = {"interface": bus, "mode": "realtime" if realtime else "lockstep",
                           "ecu": ecu}
    if channel is not None:
        cfg["channel"] = channel

    def factory(controller: Any, out_dir: Path) -> Any:
        return CanPath(controller, cfg, log_dir=out_dir)

    return factory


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
        mv = s.get("model_validity")
        if mv:
            print(f"{s.get('controller')}: model validity: {mv['steps_outside']} of "
                  f"{mv['steps']} steps outside the one-step prediction set, max excess "
                  f"{mv['max_excess']:.3g} (units of the set's bound)")
        print(f"{s.get('controller')}: status {s.get('status_counts')}, "
              f"{'completed' if s.get('completed') else 'FAILED: ' + str(s.get('error'))}; "
              f"results in {r.out_dir}")


def cmd_run(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    plant = Path(args.plant) if args.plant else default_plant(fmi=args.fmi)
    interface = None
    if args.interface:
        from testbench.plant_interface import PlantInterface

        interface = PlantInterface.load(args.interface)
    factory = make_path_factory(args.bus, args.channel, args.realtime, args.ecu)
    controllers = [args.controller] + ([args.compare] if args.compare else [])
    results = []
    for name in controllers:
        out = Path(args.out) if args.out and name == args.controller else (
            Path(args.out).parent / f"{Path(args.out).name}-{name}" if args.out else
            REPO_ROOT / "results" / f"{scenario.name}-{name}-s{args.seed}")
        res = run_scenario(scenario, out, plant, controller=name, seed=args.seed,
                           interface=interface, path_factory=factory, realtime=args.realtime,
                           plant_kind=args.plant_kind,
                           progress=not args.quiet and sys.stderr.isatty())
        results.append(res)
    from testbench.figures import figure3

    main = results[0]
    if main.summary.get("steps", 0) > 0:
        title = f"{scenario.name}: {main.summary.get('controller')} (seed {args.seed})"
        png = figure3(main.out_dir, main.out_dir / "figure3.png", title=title)
        print(f"figure: {png}")
        if len(results) > 1 and results[1].summary.get("steps", 0) > 0:
            png2 = figure3(main.out_dir, main.out_dir / f"figure3-vs-{args.compare}.png",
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
    run.add_argument("--controller", default="gcmpc", help="gcmpc | nominal | none")
    run.add_argument("--compare", default=None, help="also run this baseline and overlay it")
    run.add_argument("--seed", type=int, default=0, help="tire-variation seed")
    run.add_argument("--out", default=None, help="results folder")
    run.add_argument("--plant", default=None, help="plant FMU (default: bundled SingleTrack)")
    run.add_argument("--fmi", default="2", choices=["2", "3"],
                     help="FMI version of the bundled plant")
    run.add_argument("--interface", default=None, help="plant interface TOML")
    run.add_argument("--plant-kind", default="auto", choices=["auto", "cs", "me"],
                     help="co-simulation or model exchange (auto: CS when the FMU has both)")
    run.add_argument("--bus", default="virtual",
                     help="CAN interface for the control path (python-can name), or 'none'")
    run.add_argument("--channel", default=None, help="CAN channel (e.g. vcan0)")
    run.add_argument("--ecu", default="inprocess", choices=["inprocess", "external"],
                     help="run the ECU in this process, or expect one on the bus (gcmpc-ecu)")
    run.add_argument("--realtime", action="store_true", help="pace the run at wall-clock speed")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)
    try:  # the campaign subcommand lives with the campaign runner
        from testbench.campaign.cli import register as register_campaign
    except ModuleNotFoundError as exc:
        if exc.name not in ("testbench.campaign", "testbench.campaign.cli"):
            raise
    else:
        register_campaign(sub)
    lst = sub.add_parser("list", help="list bundled scenarios and controllers")
    lst.set_defaults(func=lambda a: _list())
    args = ap.parse_args(argv)
    return int(args.func(args))


def _list() -> int:
    from gcmpc_fmu.controller import available_controllers

    print("scenarios:", ", ".join(available_scenarios()))
    print("controllers:", ", ".join(available_controllers()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
