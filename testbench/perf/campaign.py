"""Campaign throughput: runs per minute of the paper's slalom campaign on this machine.

    python -m testbench.perf campaign [-- --runs N --controller gcmpc|nominal|none
                                         --duration S --workers W --no-dask]

Runs the same N slalom runs (uniform tires, Table II box, the campaign's seeds) on a process pool
of 1 worker, on a pool of W workers (default: the CPU count) and on a W-worker Dask
LocalCluster, each into a fresh folder with the time series dropped (summaries kept), and prints
runs/min, the speed-up over one worker, the per-run wall time split (setup, FMU, controller,
bench; :func:`split_line`) and the extrapolated wall time of 1000 runs (linear in
the number of runs: the runs are independent; the pool start-up is included in the measured
time, so the extrapolation is slightly pessimistic), and the CPU seconds per run of every
process involved (:mod:`testbench.perf._cputime`: the figure to compare on a shared machine) with
the runs/min that gives on as many idle cores. ``--no-single`` skips the 1-worker pool.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from testbench.campaign.runner import run_campaign
from testbench.campaign.spec import campaign_from_dict
from testbench.perf._cputime import cpu_seconds, settle

TARGET_MIN = 2.0  # min for 1000 slalom runs on 2 workers (issue #12)


def _spec(runs: int, controller: str, duration: float) -> object:
    return campaign_from_dict({
        "campaign": {"name": "perf-slalom", "seed": 2024, "runs_per_cell": runs,
                     "controllers": [controller]},
        "maneuvers": [{"scenario": "slalom", "duration": duration}],
        "tires": [{"variation": "uniform", "hold": 0.5}],
    })


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf campaign")
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--duration", type=float, default=20.0, help="s of simulated time per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--no-single", action="store_true", help="skip the 1-worker pool")
    args = ap.parse_args(argv)
    spec = _spec(args.runs, args.controller, args.duration)
    from testbench.campaign.runner import resolve_plant

    plant = resolve_plant(spec, None)  # type: ignore[arg-type]
    configs: list[tuple[str, int, str | None]] = [("pool", 1, None)] * (not args.no_single)
    configs.append(("pool", args.workers, None))
    if not args.no_dask:
        configs.append(("dask LocalCluster", args.workers, "local"))
    print(f"slalom campaign: {args.runs} runs of {args.duration:g} s simulated "
          f"({round(args.duration / 0.02)} steps), controller {args.controller}, "
          f"{os.cpu_count()} CPUs")
    base_rate = None
    for label, workers, dask in configs:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), cpu_seconds()
            res = run_campaign(spec, Path(tmp), workers=workers, dask=dask,  # type: ignore[arg-type]
                               plant=plant, progress=False, keep_timeseries="none")
            wall = time.perf_counter() - t0
            settle()
            cpu = (cpu_seconds() - c0) / max(res.n_done, 1)
            split = split_line(Path(tmp))
        rate = res.n_done / wall * 60.0
        base_rate = base_rate or rate
        t1000 = 1000 / rate
        met = f"  [target {TARGET_MIN:g} min met]" if t1000 <= TARGET_MIN else ""
        print(f"{label:18s} workers={workers}: {res.n_done} runs ({res.n_failed} failed) in "
              f"{wall:6.1f} s -> {rate:7.1f} runs/min, speed-up x{rate / base_rate:.2f}; "
              f"1000 runs ~ {t1000:5.1f} min (extrapolated){met}; CPU {cpu:.3f} s/run "
              f"(all processes): {workers * 60 / cpu:6.1f} runs/min on {workers} idle "
              f"core(s), load {os.getloadavg()[0]:.1f}")
        print(f"{'':18s} {split}")
    return 0


def split_line(out_dir: Path) -> str:
    """The per-run wall time split of a finished campaign folder (medians over its runs, s):
    the worker's whole run (``wall_time_s.worker``: setup, plant, run, summary), the setup
    before the first step (worker - total), and the run's FMU / controller (control path) /
    bench parts (``testbench.master``)."""
    from testbench.campaign.store import RunStore

    walls = [r["summary"].get("wall_time_s", {}) for r in RunStore(out_dir).load().values()]
    walls = [w for w in walls if "worker" in w and "rest" in w]
    if not walls:
        return "(no run with a time split)"

    def med(f: Any) -> float:
        return statistics.median(f(w) for w in walls)

    return (f"per run (median of {len(walls)}): worker {med(lambda w: w['worker']):.3f} s = "
            f"setup {med(lambda w: w['worker'] - w['total']):.3f} + FMU "
            f"{med(lambda w: w['fmu']):.3f} + controller "
            f"{med(lambda w: w['controller']):.3f} + bench "
            f"{med(lambda w: w['rest']):.3f} s (wall, loaded: read the ratios)")
