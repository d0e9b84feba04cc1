"""``gcmpc-bench campaign``: run a robustness campaign and write its report.

    gcmpc-bench campaign CAMPAIGN.toml [--out DIR] [--workers N] [--dask local|tcp://host:port]
                         [--resume] [--retry-failed] [--keep-timeseries all|failed|none]
                         [--plant FMU] [--no-report] [--no-figures] [--quiet]
    gcmpc-bench campaign CAMPAIGN.toml --out DIR --replay INDEX
    gcmpc-bench campaign CAMPAIGN.toml --out DIR --report-only

Default output: ``results/campaign-<name>``. Exit status 0 when every run completed, 1 when some
failed (recorded in the report), 2 for a bad campaign file or folder.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from testbench.cli_args import add_report_options, add_run_options


def register(subparsers: Any) -> None:
    """Add the ``campaign`` subcommand to ``gcmpc-bench``."""
    p = subparsers.add_parser("campaign", help="run a robustness campaign (TOML) and report it",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("campaign", help="campaign TOML file")
    add_run_options(p, out_help="output folder (default results/campaign-NAME)",
                    workers_help="worker processes (default: CPU count)",
                    keep_timeseries=("all", "which runs keep timeseries.csv (summaries are "
                                            "always kept)"))
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted campaign in --out (finished runs are kept)")
    p.add_argument("--retry-failed", action="store_true", help="with --resume: re-run failures")
    p.add_argument("--plant", default=None, help="plant FMU (default: the campaign's, or the "
                                                  "bundled SingleTrack)")
    p.add_argument("--replay", type=int, default=None, metavar="INDEX",
                   help="re-run one run in this process into OUT/replay/INDEX and print it")
    add_report_options(p, report_only_help="only (re)write the report")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args: argparse.Namespace) -> int:
    from testbench.campaign.report import write_report
    from testbench.campaign.runner import replay_run, run_campaign
    from testbench.campaign.spec import CampaignError, load_campaign
    from testbench.campaign.store import physics_view

    try:
        spec = load_campaign(args.campaign)
    except CampaignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    repo = Path(__file__).resolve().parents[2]
    out = Path(args.out) if args.out else repo / "results" / f"campaign-{spec.name}"
    if args.replay is not None:
        if not 0 <= args.replay < spec.n_runs:
            print(f"error: --replay {args.replay}: runs are 0..{spec.n_runs - 1}",
                  file=sys.stderr)
            return 2
        run = spec.run(args.replay)
        dest = out / "replay" / f"{args.replay:05d}"
        summary = replay_run(spec, args.replay, dest, args.plant)
        print(json.dumps(run.describe(), default=str))
        print(json.dumps(physics_view(summary), indent=2, default=str))
        print(f"results in {dest}")
        return 0 if summary.get("completed") else 1
    print(f"campaign {spec.name}: {spec.n_cells} cells x {spec.runs_per_cell} runs = "
          f"{spec.n_runs} runs -> {out}")
    result = None
    if not args.report_only:
        try:
            result = run_campaign(spec, out, workers=args.workers, dask=args.dask,
                                  resume=args.resume, plant=args.plant,
                                  progress=not args.quiet, retry_failed=args.retry_failed,
                                  keep_timeseries=args.keep_timeseries)
        except CampaignError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"\ninterrupted: finished runs are in {out / 'runs.jsonl'}; continue with "
                  f"--resume", file=sys.stderr)
            return 130
        print(f"{result.n_done} runs in {result.wall_s:.1f} s ({result.n_ok} ok, "
              f"{result.n_failed} failed; {result.n_skipped} already done)")
    if not args.no_report:
        md = write_report(spec, out, figures=not args.no_figures, plant=args.plant)
        print(f"report: {md}")
    from testbench.campaign.store import RunStore

    recs = RunStore(out).load()
    return 0 if recs and all(r.get("status") == "ok" for r in recs.values()) else 1
