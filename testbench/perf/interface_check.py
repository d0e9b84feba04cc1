"""Per-step cost of the plant outputs' kinematic consistency check
(:mod:`testbench.interface_consistency`) inside a bench run.

    python -m testbench.perf interface_check [-- --controller none|gcmpc] [--runs R]

Runs the bundled slalom on the bundled SingleTrack FMU (FMI 2, no CAN) R times and times every
call of ``InterfaceConsistency.check`` on the thread's CPU clock; prints the calls' median /
p99 / max per step and their share of the run's wall time (``docs/plants.md``)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from testbench.bundled_plant import default_plant
from testbench.interface_consistency import InterfaceConsistency
from testbench.master import run_scenario
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="testbench.perf interface_check")
    ap.add_argument("--controller", default="none")
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args(argv)
    times: list[float] = []
    real = InterfaceConsistency.check

    def timed(self, y, h):  # type: ignore[no-untyped-def]
        t0 = time.thread_time()
        try:
            return real(self, y, h)
        finally:
            times.append(time.thread_time() - t0)

    InterfaceConsistency.check = timed  # type: ignore[method-assign]
    walls = []
    try:
        setup = build_setup(load_scenario("slalom"), default_plant(), a.controller)
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(a.runs):
                t0 = time.perf_counter()
                run_scenario(setup, Path(tmp) / f"r{k}", timeseries=False)
                walls.append(time.perf_counter() - t0)
    finally:
        InterfaceConsistency.check = real  # type: ignore[method-assign]
    us = np.asarray(times) * 1e6
    per_run = us.sum() / a.runs / 1e6
    print(f"slalom, controller {a.controller}, {a.runs} runs, {us.size} checks: per step median "
          f"{np.median(us):.1f} / p99 {np.percentile(us, 99):.1f} / max {us.max():.1f} us (CPU); "
          f"{1e3 * per_run:.1f} ms of a {1e3 * float(np.median(walls)):.0f} ms run "
          f"({100 * per_run / float(np.median(walls)):.1f} %)")
    return 0
