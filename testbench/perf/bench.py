"""Benchmark: wall time of the 20 s slalom on the bench, split into FMU, controller and the rest.

    python -m testbench.perf bench [-- --controller gcmpc --bus none --runs 3]

Prints, per run, the total wall time and its split, and the controller time per step (median,
p99, max). Targets: whole run under 5 s, controller p99 under 3 ms.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from testbench.bundled_plant import default_plant
from testbench.cli import make_path_factory
from testbench.master import run_scenario
from testbench.results import read_timeseries
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="testbench.perf bench")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--bus", default="none", help="'none' (direct) or a python-can interface")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--fmi", default="2", choices=["2", "3"])
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    plant = default_plant(fmi=args.fmi)
    factory = make_path_factory(args.bus, None, False)
    print(f"scenario {scenario.name} ({scenario.n_steps} steps), controller {args.controller}, "
          f"bus {args.bus}, plant {plant.name}")
    print(f"{'run':>4} {'total s':>9} {'fmu s':>8} {'ctrl s':>8} {'rest s':>8} "
          f"{'ctrl med ms':>12} {'ctrl p99 ms':>12} {'ctrl max ms':>12}")
    rc = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            out = Path(tmp) / f"run{i}"
            setup = build_setup(scenario, plant, args.controller, seed=i)
            res = run_scenario(setup, out, path_factory=factory)
            if not res.ok:
                print(f"run {i} failed: {res.summary.get('error')}")
                rc = 1
                continue
            w = res.summary["wall_time_s"]
            ts = read_timeseries(out / "timeseries.csv")
            tc = np.asarray(ts["t_ctrl"], dtype=float) * 1e3
            print(f"{i:>4} {w['total']:>9.3f} {w['fmu']:>8.3f} {w['controller']:>8.3f} "
                  f"{w['rest']:>8.3f} {np.median(tc):>12.3f} {np.percentile(tc, 99):>12.3f} "
                  f"{tc.max():>12.3f}")
    return rc
