"""Falsifier throughput: evaluations per minute of a slalom falsification, pool vs Dask.

    python -m testbench.perf falsify [-- --budget N --controller gcmpc|nominal|none
                                        --duration S --workers W --no-dask]

Runs the same CMA-ES search (``campaigns/falsify-slalom.toml``'s space: 4-piece tires in the box,
speed, initial state, amplitude and frequency; the random baseline skipped) of N evaluations on a
W-worker process pool and on a W-worker Dask LocalCluster (default W: the CPU count), each into a
fresh folder, and prints evaluations/min, Dask's throughput relative to the pool, and the
extrapolated wall time of 2000 evaluations (the target: under 10 min on 2 workers; Dask within
15 % of the pool), and the CPU seconds per evaluation of every process involved
(:mod:`testbench.perf._cputime`) with the eval/min that gives on as many idle cores.
``--with-random`` runs the random baseline too (same budget), whose runs fill the workers the
CMA-ES generations' barrier leaves idle. The measured time includes the executor start-up and
the batch barriers of CMA-ES (a generation waits for its slowest run), so the extrapolation is
slightly pessimistic.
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
from testbench.perf._cputime import cpu_seconds, settle

REPO = Path(__file__).resolve().parents[2]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf falsify")
    ap.add_argument("--budget", type=int, default=24, help="evaluations per executor")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--duration", type=float, default=20.0, help="s of simulated time per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--with-random", action="store_true",
                    help="also the random baseline (it fills the generations' idle workers)")
    args = ap.parse_args(argv)
    spec = load_falsify(REPO / "campaigns" / "falsify-slalom.toml")
    man = replace(spec.campaign.maneuvers[0], duration=args.duration)
    spec = replace(spec, budget=args.budget, controllers=(args.controller,),
                   campaign=replace(spec.campaign, maneuvers=(man,),
                                    controllers=(args.controller,)),
                   fingerprint=f"perf-{args.controller}-{args.duration}")
    phases = ("search", "random") if args.with_random else ("search",)
    configs: list[tuple[str, str | None]] = [("pool", None)]
    if not args.no_dask:
        configs.append(("dask LocalCluster", "local"))
    print(f"slalom falsification: {args.budget} CMA-ES evaluations of {args.duration:g} s "
          f"simulated, controller {args.controller}, {spec.space.dim} dimensions, "
          f"{args.workers} workers, {os.cpu_count()} CPUs")
    rates = {}
    for label, dask in configs:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), cpu_seconds()
            res = run_falsification(spec, Path(tmp), workers=args.workers, dask=dask,
                                    progress=False, phases=phases)
            wall = time.perf_counter() - t0
            settle()
        n = sum(p.evaluated for p in res[0].phases.values())
        cpu = (cpu_seconds() - c0) / max(n, 1)
        rate = n / wall * 60.0
        rates[label] = rate
        t2000 = 2000 / rate
        met = "  [target 10 min met]" if t2000 <= 10 else ""
        print(f"{label:18s}: {n} evaluations in {wall:6.1f} s -> {rate:7.1f} eval/min; "
              f"2000 evaluations ~ {t2000:5.1f} min (extrapolated){met}; CPU {cpu:.3f} s/eval "
              f"(all processes): {args.workers * 60 / cpu:6.1f} eval/min on {args.workers} "
              f"idle cores, load {os.getloadavg()[0]:.1f}")
    if len(rates) == 2:
        rel = rates["dask LocalCluster"] / rates["pool"]
        print(f"Dask / pool throughput: {rel:.2f} "
              f"({'within' if rel >= 0.85 else 'outside'} the 15 % target)")
    return 0
