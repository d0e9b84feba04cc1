"""Falsifier throughput: evaluations per minute of a slalom falsification, pool vs Dask.

    python -m testbench.perf falsify [-- --budget N --controller gcmpc|nominal|none
                                        --duration S --workers W --no-dask]

Runs the same CMA-ES search (``campaigns/falsify-slalom.toml``'s space: 4-piece tires in the box,
speed, initial state, amplitude and frequency; the random baseline skipped) of N evaluations on a
W-worker process pool and on a W-worker Dask LocalCluster (default W: the CPU count), each into a
fresh folder, and prints evaluations/min, Dask's throughput relative to the pool, and the
extrapolated wall time of 2000 evaluations (the target: under 10 min on 2 workers; Dask within
15 % of the pool). The measured time includes the executor start-up and the batch barriers of
CMA-ES (a generation waits for its slowest run), so the extrapolation is slightly pessimistic.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from testbench.falsify.search import run_falsification
from testbench.falsify.spec import load_falsify

REPO = Path(__file__).resolve().parents[2]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf falsify")
    ap.add_argument("--budget", type=int, default=24, help="evaluations per executor")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--duration", type=float, default=20.0, help="s of simulated time per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)
    spec = load_falsify(REPO / "campaigns" / "falsify-slalom.toml")
    man = replace(spec.campaign.maneuvers[0], duration=args.duration)
    spec = replace(spec, budget=args.budget, controllers=(args.controller,),
                   campaign=replace(spec.campaign, maneuvers=(man,),
                                    controllers=(args.controller,)),
                   fingerprint=f"perf-{args.controller}-{args.duration}")
    configs: list[tuple[str, str | None]] = [("pool", None)]
    if not args.no_dask:
        configs.append(("dask LocalCluster", "local"))
    print(f"slalom falsification: {args.budget} CMA-ES evaluations of {args.duration:g} s "
          f"simulated, controller {args.controller}, {spec.space.dim} dimensions, "
          f"{args.workers} workers, {os.cpu_count()} CPUs")
    rates = {}
    for label, dask in configs:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = run_falsification(spec, Path(tmp), workers=args.workers, dask=dask,
                                    progress=False, phases=("search",))
            wall = time.perf_counter() - t0
        n = res[0].phases["search"].evaluated
        rate = n / wall * 60.0
        rates[label] = rate
        t2000 = 2000 / rate
        met = "  [target 10 min met]" if t2000 <= 10 else ""
        print(f"{label:18s}: {n} evaluations in {wall:6.1f} s -> {rate:7.1f} eval/min; "
              f"2000 evaluations ~ {t2000:5.1f} min (extrapolated){met}")
    if len(rates) == 2:
        rel = rates["dask LocalCluster"] / rates["pool"]
        print(f"Dask / pool throughput: {rel:.2f} "
              f"({'within' if rel >= 0.85 else 'outside'} the 15 % target)")
    return 0
