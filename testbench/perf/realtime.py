"""Real-time benchmark: the slalom at wall-clock speed with the ECU on its own 20 ms cycle.

    python -m testbench.perf realtime [-- --seconds 60 --controller gcmpc --bus local]

One run of the slalom scenario stretched to ``--seconds`` of simulated time (the driver's
profile continues, the tires keep varying) with ``--realtime``: the bench paces the plant to the
wall clock and the in-process ECU (the GCMPC by default) runs its own 20 ms wall-clock cycle on a
thread, over the CAN path. Prints the ECU's cycles, the share that finished inside their 20 ms
cycle (target 100 %), the cycles skipped because an earlier one overran, the latency from the
tick to the end of the cycle (median, p99, p99.9, worst), the bench steps whose command was
missed or late, and the garbage-collector passes the run saw (in the ECU's cycles and in all).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from testbench.bundled_plant import default_plant
from testbench.cli import make_path_factory
from testbench.master import run_scenario
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario


def run(seconds: float, controller: str, bus: str, seed: int = 0) -> dict[str, Any]:
    """One real-time run; returns the ECU's cycle figures, the bench's and the wall time."""
    sc = load_scenario("slalom")
    sc = dataclasses.replace(sc, duration=round(seconds / sc.step) * sc.step)
    setup = build_setup(sc, default_plant(), controller, seed=seed)
    factory = make_path_factory(bus, None, True)
    assert factory is not None
    paths: list[Any] = []

    class Capture:  # the factory, keeping the path it builds (for its ECU's cycle figures)
        def check(self, step: float) -> None:
            factory.check(step)

        def __call__(self, ctrl: Any, out_dir: Path, step: float) -> Any:
            paths.append(factory(ctrl, out_dir, step))
            return paths[-1]

    passes = [0]

    def count(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            passes[0] += 1

    gc.callbacks.append(count)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = run_scenario(setup, Path(tmp) / "rt", path_factory=Capture(), realtime=True)
            wall = time.perf_counter() - t0
    finally:
        gc.callbacks.remove(count)
    if not res.ok:
        raise RuntimeError(f"the real-time run failed: {res.summary.get('error')}")
    path = paths[0]
    st = path.ecu_stats
    lat = sorted(getattr(st, "latencies", []))

    def q(p: float) -> float:
        return 1e3 * lat[min(len(lat) - 1, int(p * len(lat)))] if lat else math.nan

    return {"wall_s": wall, "gc_passes": passes[0], "cycles": st.cycles, "met": st.met,
            "skipped": st.skipped, "share_met": st.share_met,
            "gc_in_cycles": getattr(st, "gc_in_cycles", -1),
            "latency_ms": {"median": q(0.5), "p99": q(0.99), "p99.9": q(0.999),
                           "max": 1e3 * st.max_latency},
            "bench_steps": path.stats.steps, "bench_missed": path.stats.missed,
            "bench_late": path.stats.late}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf realtime")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated = wall seconds")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--bus", default="local", help="in-process CAN interface (local, virtual)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    r = run(args.seconds, args.controller, args.bus, args.seed)
    lat = r["latency_ms"]
    print(f"real time {args.seconds:g} s, controller {args.controller}, bus {args.bus}: ECU cycles "
          f"{r['cycles']}, inside 20 ms {100 * r['share_met']:.2f} % (target 100 %; missed "
          f"{r['cycles'] - r['met']}, skipped {r['skipped']}); latency tick -> cycle end median "
          f"{lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms, p99.9 {lat['p99.9']:.2f} ms, worst "
          f"{lat['max']:.2f} ms; gc passes in ECU cycles {r['gc_in_cycles']} (of "
          f"{r['gc_passes']} in the run); bench steps {r['bench_steps']}, missed "
          f"{r['bench_missed']}, late {r['bench_late']}; wall {r['wall_s']:.1f} s")
    return 0
