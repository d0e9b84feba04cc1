"""Benchmark: the whole FMVSS 126 procedure on one plant (A from the slowly increasing steer,
then the sine-with-dwell series left first and right first) for three controllers.

    python -m testbench.perf regulation [-- --plant SingleTrack --workers 2
                                           --controllers gcmpc,nominal,none]

Prints the wall time of the whole procedure (target, issue 17: under 1 minute on the 2-core
machine), the time of each job (controller x direction, in its worker), the number of runs and
the CPU time of the process and its workers, and the load average before and after (the
machine is shared: a loaded machine inflates the wall time, not the CPU time).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    """User + system CPU seconds of this process and its finished children (the workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main(argv: list[str]) -> int:
    from testbench.regulation.suite import SuiteSpec, run_suite

    ap = argparse.ArgumentParser(prog="testbench.perf regulation")
    ap.add_argument("--plant", default="SingleTrack")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--controllers", default="gcmpc,nominal,none")
    args = ap.parse_args(argv)
    spec = dataclasses.replace(SuiteSpec(), plants=(args.plant,),
                               controllers=tuple(args.controllers.split(",")),
                               procedures=("fmvss126",))
    load0 = os.getloadavg()
    cpu0 = _cpu()
    lines: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_suite(spec, Path(tmp), workers=args.workers, log=lines.append)
        wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    cpu = _cpu() - cpu0
    n = len(res["fmvss126"])
    for line in lines:
        print(f"  {line}")
    print(f"FMVSS 126 on {args.plant}: A = {res['plants'][next(iter(res['plants']))]['A_deg']} "
          f"deg, {n} sine-with-dwell runs + 2 slowly increasing steer, controllers "
          f"{args.controllers}, {args.workers} worker(s)")
    print(f"wall time {wall:.1f} s ({n / wall:.2f} runs/s); target < 60 s: "
          f"{'met' if wall < 60 else 'NOT met'}")
    print(f"CPU time of this process and its workers {cpu:.1f} s (= {cpu / args.workers:.1f} s "
          f"of wall time on {args.workers} idle cores)")
    print(f"load average (1 min) before {load0[0]:.2f}, after {load1[0]:.2f} "
          f"on {os.cpu_count()} cores")
    return 1 if res["errors"] else 0
