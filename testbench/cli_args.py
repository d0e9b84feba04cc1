"""The command-line options the many-run subcommands share (``gcmpc-bench campaign``,
``falsify``, ``regulation``): output folder, workers and executor, kept time series, report.
Each subcommand says which it has and its own defaults; the rest of its options stay its own."""

from __future__ import annotations

import argparse

KEEP_TIMESERIES = ("all", "failed", "none")


def add_run_options(p: argparse.ArgumentParser, *, out_help: str, workers_help: str,
                    workers_default: int | None = None, dask: bool = True,
                    keep_timeseries: tuple[str, str] | None = None) -> None:
    """``--out``, ``--workers`` (``workers_default``: None is the CPU count, resolved by the
    runner), ``--dask`` (with ``dask``) and ``--keep-timeseries`` (``keep_timeseries``: its
    default and help; None: no such option)."""
    p.add_argument("--out", default=None, help=out_help)
    p.add_argument("--workers", type=int, default=workers_default, help=workers_help)
    if dask:
        p.add_argument("--dask", default=None, metavar="local|tcp://host:port",
                       help="run on a Dask LocalCluster ('local') or the scheduler at this "
                            "address")
    if keep_timeseries is not None:
        default, help_text = keep_timeseries
        p.add_argument("--keep-timeseries", default=default, choices=list(KEEP_TIMESERIES),
                       help=help_text)


def add_report_options(p: argparse.ArgumentParser, *, report_only_help: str,
                       no_report: bool = True, quiet_help: str = "no progress bar") -> None:
    """``--report-only``, ``--no-report`` (with ``no_report``), ``--no-figures``, ``--quiet``."""
    p.add_argument("--report-only", action="store_true", help=report_only_help)
    if no_report:
        p.add_argument("--no-report", action="store_true", help="do not write the report")
    p.add_argument("--no-figures", action="store_true", help="report without figures")
    p.add_argument("--quiet", action="store_true", help=quiet_help)
