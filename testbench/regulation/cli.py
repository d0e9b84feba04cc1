"""``gcmpc-bench regulation``: the regulatory maneuvers on the bundled plants, judged.

    gcmpc-bench regulation [SUITE.toml] [--out DIR] [--workers N] [--plant NAME|FMU ...]
                           [--controller NAME ...] [--procedure fmvss126|iso7401|iso3888_2 ...]
                           [--report-only] [--no-figures] [--quiet]

Default suite: ``campaigns/regulation.toml``; default output ``results/regulation-<name>``.
Writes ``results.json``, ``report.md`` and ``figures/``; every run keeps its bench folder with
``summary.json["regulation"]``. Exit status 0 when every job ran (verdicts are results, not
errors), 1 when a job failed, 2 for a bad suite file.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from testbench.cli_args import add_report_options, add_run_options

REPO_ROOT = Path(__file__).resolve().parents[2]


def register(subparsers: Any) -> None:
    """Add the ``regulation`` subcommand to ``gcmpc-bench``."""
    p = subparsers.add_parser("regulation", help="FMVSS 126 / ISO 3888-2 / ISO 7401, judged",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", nargs="?", default=str(REPO_ROOT / "campaigns" / "regulation.toml"),
                   help="regulation suite TOML (default campaigns/regulation.toml)")
    add_run_options(p, out_help="output folder", workers_help="worker processes (default 2)",
                    workers_default=2, dask=False)
    p.add_argument("--plant", action="append", default=None,
                   help="bundled model name or FMU path (repeatable; default: the suite's)")
    p.add_argument("--controller", action="append", default=None,
                   help="controller (repeatable; default: the suite's)")
    p.add_argument("--procedure", action="append", default=None,
                   choices=["fmvss126", "iso7401", "iso3888_2"],
                   help="procedure (repeatable; default: the suite's)")
    add_report_options(p, report_only_help="only rewrite the report", no_report=False,
                       quiet_help="no per-job lines")
    p.set_defaults(func=cmd_regulation)


def _check_parts(spec: Any) -> str | None:
    """What is wrong with the suite's plants and controllers (a name that is no bundled model,
    a missing FMU or one that is not a plant, an unknown controller), checked before any job
    runs; None when they all resolve."""
    from gcmpc_fmu.controllers import controller_takes_vehicle
    from testbench.regulation.procedures import PlantUnderTest
    from testbench.regulation.suite import resolve_plant
    from testbench.run_setup import SetupError

    for name in spec.plants:
        try:
            PlantUnderTest.load(resolve_plant(name))
        except (SetupError, ValueError) as exc:
            return f"plant {name!r}: {exc}"
    for name in spec.controllers:
        try:
            controller_takes_vehicle(name)
        except ValueError as exc:
            return str(exc)
    return None


def cmd_regulation(args: argparse.Namespace) -> int:
    from testbench.regulation.report import write_report
    from testbench.regulation.suite import SuiteError, load_suite, run_suite

    try:
        spec = load_suite(args.suite)
    except SuiteError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    changes: dict[str, Any] = {}
    if args.plant:
        changes["plants"] = tuple(args.plant)
    if args.controller:
        changes["controllers"] = tuple(args.controller)
    if args.procedure:
        changes["procedures"] = tuple(args.procedure)
    spec = dataclasses.replace(spec, **changes)
    if not args.report_only:
        problem = _check_parts(spec)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
    out = Path(args.out) if args.out else REPO_ROOT / "results" / f"regulation-{spec.name}"
    rc = 0
    if not args.report_only:
        res = run_suite(spec, out, workers=max(1, args.workers),
                        log=None if args.quiet else print)
        print(f"{sum(len(v) for k, v in res.items() if k in ('fmvss126',))} FMVSS 126 runs, "
              f"{len(res['errors'])} job error(s), {res['wall_s']:.1f} s")
        rc = 1 if res["errors"] else 0
    md = write_report(out, figures=not args.no_figures)
    print(f"report: {md}")
    return rc
