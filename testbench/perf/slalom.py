"""Whole-run benchmark: the 20 s slalom on the bench, without CAN and over the lockstep CAN path.

    python -m testbench.perf slalom [-- --runs 3 --buses none,local --controller gcmpc]

Per control path (``none``: the controller in-process; ``local``: the lockstep CAN path on the
in-process bus, ECU in-process), after one warm-up run that is not counted:

- ``run``: the run's own wall time (``summary.json["wall_time_s"]["total"]``: from the first
  step to the summary written), split into the FMU, the control path (controller, and the bus
  with CAN) and the rest (the bench: driver, limits, model-validity check, friction estimate,
  recording, summary);
- ``per run``: what a campaign worker pays per run with its controller built once: the setup,
  opening the plant, the run, the summary (the time series written too), i.e. ``build_setup`` +
  ``run_scenario(controller=...)``; 1000 runs on 2 workers take 500 of these (target: 2 min,
  0.24 s per run);
- the controller's build from the design cache and its ``prepare`` (paid once per worker).

Targets (issue #12): run <= 0.3 s without CAN, <= 0.5 s with the lockstep CAN path.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from testbench.bundled_plant import default_plant
from testbench.cli import make_path_factory
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

TARGETS = {"none": 0.3, "local": 0.5}  # s per 20 s slalom (issue #12)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf slalom")
    ap.add_argument("--runs", type=int, default=3, help="counted runs per path (default 3)")
    ap.add_argument("--buses", default="none,local", help="comma-separated control paths")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--fmi", default="2", choices=["2", "3"])
    args = ap.parse_args(argv)
    scenario = load_scenario("slalom")
    plant = default_plant(fmi=args.fmi)
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores) slalom "
          f"{scenario.n_steps} steps, controller {args.controller}, plant {plant.name}")
    setup0 = build_setup(scenario, plant, args.controller, seed=0)
    t0 = time.perf_counter()
    ctrl = make_controller_for(setup0)
    t_build = time.perf_counter() - t0
    prepare = getattr(ctrl, "prepare", None)
    t0 = time.perf_counter()
    if callable(prepare):
        prepare()
    t_prep = time.perf_counter() - t0
    print(f"controller from the design cache {t_build:.3f} s, prepare {t_prep:.3f} s "
          "(once per worker)")
    rc = 0
    with tempfile.TemporaryDirectory() as tmp:
        for bus in args.buses.split(","):
            factory = make_path_factory(bus, None, False)
            totals, splits, per_run = [], [], []
            for i in range(args.runs + 1):
                t0 = time.perf_counter()
                setup = build_setup(scenario, plant, args.controller, seed=i)
                res = run_scenario(setup, Path(tmp) / f"{bus}-{i}", controller=ctrl,
                                   path_factory=factory)
                wall = time.perf_counter() - t0
                if not res.ok:
                    print(f"{bus} run {i} failed: {res.summary.get('error')}")
                    rc = 1
                    continue
                if i == 0:
                    continue  # warm-up
                w = res.summary["wall_time_s"]
                totals.append(w["total"])
                splits.append((w["fmu"], w["controller"], w["rest"]))
                per_run.append(wall)
            if not totals:
                continue
            med = statistics.median(totals)
            fmu, path, rest = (statistics.median(s[j] for s in splits) for j in range(3))
            target = TARGETS.get(bus)
            verdict = "" if target is None else \
                f" (target {target:g} s: {'met' if med <= target else 'NOT met'})"
            print(f"bus {bus:6s}: run {med:.3f} s median of {len(totals)} (min {min(totals):.3f})"
                  f"{verdict}; fmu {fmu:.3f} s, control path {path:.3f} s, rest {rest:.3f} s; "
                  f"per run (setup + plant + run + summary) {statistics.median(per_run):.3f} s "
                  f"-> 1000 runs on 2 workers ~ {500 * statistics.median(per_run) / 60:.1f} min")
    return rc
