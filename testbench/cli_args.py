"""The command-line options the many-run subcommands share (``gcmpc-bench campaign``,
``falsify``, ``regulation``): output folder, workers and executor, kept time series, report.
Each subcommand says which it has and its own defaults; the rest of its options stay its own."""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path

KEEP_TIMESERIES = ("all", "failed", "none")


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (``--workers``)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


def _writable_ancestor(path: Path, text: str) -> None:
    q = path.absolute()
    while not q.exists():
        q = q.parent
    if not q.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {q} is a file, not a folder")
    if not os.access(q, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: the folder {q} is not writable")


def check_can_make(folder: Path) -> None:
    """Make ``folder`` (with its parents) and remove again what was made: an OSError (a file in
    the way, no permission, a read-only file system) says it cannot be made, before any work;
    nothing is left behind (a command refused later has written nothing)."""
    made = []
    q = folder.absolute()
    while not q.exists():
        made.append(q)
        q = q.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    finally:
        for d in made:  # deepest first
            with contextlib.suppress(OSError):
                d.rmdir()


def out_folder(text: str) -> str:
    """An argparse type: a results folder that exists or can be made (not empty, not a file,
    under a writable folder). Checked when the command line is read, before any run."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder path, got an empty one")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a folder")
    _writable_ancestor(p, text)
    return text


def out_file(text: str) -> str:
    """An argparse type: a file to write (not empty, not a folder, under a writable folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file path, got an empty one")
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, not a file")
    _writable_ancestor(p.parent, text)
    return text


def add_run_options(p: argparse.ArgumentParser, *, out_help: str, workers_help: str,
                    workers_default: int | None = None, dask: bool = True,
                    keep_timeseries: tuple[str, str] | None = None) -> None:
    """``--out``, ``--workers`` (``workers_default``: None is the CPU count, resolved by the
    runner), ``--dask`` (with ``dask``) and ``--keep-timeseries`` (``keep_timeseries``: its
    default and help; None: no such option)."""
    p.add_argument("--out", type=out_folder, default=None, help=out_help)
    p.add_argument("--workers", type=positive_int, default=workers_default, help=workers_help)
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
