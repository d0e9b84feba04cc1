"""``gcmpc-bench falsify``: search for the run that breaks the envelope, and report it.

    gcmpc-bench falsify SPEC.toml [--budget N] [--workers K | --dask local|tcp://host:port]
                        [--out DIR] [--plant FMU] [--no-random] [--no-report] [--no-figures]
                        [--keep-timeseries all|failed|none] [--quiet]
    gcmpc-bench falsify SPEC.toml --out DIR --report-only

A rerun with the same file and --out continues (stored evaluations are not redone; a larger
--budget extends the searches). Default output: ``results/falsify-<name>``. Exit status 0 when
done (violations found or not: see the report), 1 when every run of a search phase failed (no
margin to report), 2 for a bad file or folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from testbench.cli_args import add_report_options, add_run_options


def register(subparsers: Any) -> None:
    """Add the ``falsify`` subcommand to ``gcmpc-bench``."""
    p = subparsers.add_parser("falsify", help="search for envelope violations (CMA-ES vs random)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="falsification TOML file")
    p.add_argument("--budget", type=int, default=None,
                   help="evaluations per search (and random runs); default: the file's")
    add_run_options(p, out_help="output folder (default results/falsify-NAME)",
                    workers_help="worker processes (default: CPUs)",
                    keep_timeseries=("none", "which evaluations keep timeseries.csv (the worst "
                                             "runs are replayed)"))
    p.add_argument("--plant", default=None, help="plant FMU (default: the file's or bundled)")
    p.add_argument("--no-random", action="store_true", help="skip the random-sampling baseline")
    add_report_options(p, report_only_help="only (re)write the report")
    p.set_defaults(func=cmd_falsify)


def cmd_falsify(args: argparse.Namespace) -> int:
    from testbench.campaign.spec import CampaignError
    from testbench.falsify.report import write_report
    from testbench.falsify.search import run_falsification
    from testbench.falsify.space import FalsifyError
    from testbench.falsify.spec import MAX_RUNS, PHASES, load_falsify

    try:
        spec = load_falsify(args.spec)
        if args.budget is not None:
            from dataclasses import replace

            if args.budget < 1:
                raise FalsifyError(f"--budget must be >= 1, got {args.budget}")
            # the file's own limit (falsify_from_dict), for the budget that replaces its own
            n_runs = args.budget * len(spec.searches) * len(PHASES)
            if n_runs > MAX_RUNS:
                raise FalsifyError(f"--budget {args.budget} x {len(spec.searches)} search(es) "
                                   f"x {len(PHASES)} phases = {n_runs} runs; at most "
                                   f"{MAX_RUNS}")
            spec = replace(spec, budget=args.budget)
    except FalsifyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    repo = Path(__file__).resolve().parents[2]
    out = Path(args.out) if args.out else repo / "results" / f"falsify-{spec.name}"
    phases = ("search",) if args.no_random else ("search", "random")
    rc = 0
    print(f"falsify {spec.name}: {len(spec.searches)} search(es) x {spec.budget} evaluations "
          f"x {len(phases)} ({', '.join(phases)}), {spec.space.dim} dimensions, seed "
          f"{spec.seed} -> {out}")
    if not args.report_only:
        try:
            results = run_falsification(spec, out, workers=args.workers, dask=args.dask,
                                        plant=args.plant, progress=not args.quiet,
                                        keep_timeseries=args.keep_timeseries, phases=phases)
        except (CampaignError, FalsifyError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"\ninterrupted: evaluations so far are in {out}; rerun to continue",
                  file=sys.stderr)
            return 130
        from testbench.campaign.store import RunStore

        for r in results:
            figs = []
            for p, pr in r.phases.items():
                recs = list(RunStore(out / r.search.label / p).load().values())
                failed = [x for x in recs if x.get("status") != "ok"]
                if recs and len(failed) == len(recs):  # no run ran: no margin to report
                    figs.append(f"{p}: all {len(recs)} runs FAILED, no margin (first: "
                                f"{failed[0].get('error')})")
                    rc = 1
                else:
                    figs.append(f"{p} min {pr.best:.4f} ({pr.evaluated} run now"
                                + (f", {len(failed)} failed" if failed else "") + ")")
            print(f"{r.search.label}: robustness {', '.join(figs)}")
    if not args.no_report:
        md = write_report(spec, out, figures=not args.no_figures, plant=args.plant,
                          phases=phases)
        print(f"report: {md}")
    return rc
