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

``--no-timeseries``: the runs write no ``timeseries.csv`` (the summary is the same), as a
campaign with ``keep_timeseries = "none"`` runs them.

The per-run CPU time (the process's) is printed beside the wall time: on a machine shared with
other jobs the wall time includes the waits for a core, the CPU time much less so.

Targets (issue #12): run <= 0.3 s without CAN, <= 0.5 s with the lockstep CAN path.

``--baseline DIR`` compares this tree with another source tree of the project (e.g. ``git
archive main | tar -x -C /tmp/base``, with ``build/`` linked in) side by side: one worker process
per tree (same interpreter, ``PYTHONPATH`` set to the tree; the worker uses only the run API,
``build_setup`` / ``make_controller_for`` / ``run_scenario``), the controller built and
prepared once in each, then ``--pairs`` runs alternating between the two (the order swapped
every pair), and per path the medians and the median of the paired ratios (this / baseline) of
the run's wall time, its bench part (``rest``), its control path and the process's CPU time:
on a shared machine the ratio of runs made seconds apart is the figure to read.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, TextIO

from testbench.bundled_plant import default_plant
from testbench.cli import make_path_factory
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

TARGETS = {"none": 0.3, "local": 0.5}  # s per 20 s slalom (issue #12)


# the worker of --baseline: only the run API, so that an older tree runs it as well
_WORKER = """
import json, sys, tempfile, time
from pathlib import Path
from testbench.bundled_plant import default_plant
from testbench.cli import make_path_factory
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario
sc, plant = load_scenario("slalom"), default_plant(fmi=sys.argv[2])
ctrl = make_controller_for(build_setup(sc, plant, sys.argv[1], seed=0))
if callable(getattr(ctrl, "prepare", None)):
    ctrl.prepare()
tmp = tempfile.mkdtemp()
for line in sys.stdin:
    bus, seed = line.split()
    factory = make_path_factory(bus, None, False)
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_scenario(build_setup(sc, plant, sys.argv[1], seed=int(seed)), Path(tmp) / "r",
                       controller=ctrl, path_factory=factory)
    out = {"ok": res.ok, "wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}
    print(json.dumps({**out, **res.summary["wall_time_s"]}), flush=True)
"""


def _worker(tree: Path, controller: str, fmi: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", _WORKER, controller, fmi], text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                            cwd=tempfile.gettempdir())


def _ask(p: subprocess.Popen[str], bus: str, seed: int) -> dict[str, Any]:
    stdin, stdout = p.stdin, p.stdout
    assert stdin is not None and stdout is not None
    stdin.write(f"{bus} {seed}\n")
    stdin.flush()
    line = stdout.readline()
    if not line:
        raise RuntimeError("a benchmark worker died (see its error above)")
    out: dict[str, Any] = json.loads(line)
    if not out["ok"]:
        raise RuntimeError(f"a {bus} run failed in a worker")
    return out


def compare(baseline: Path, buses: list[str], pairs: int, controller: str, fmi: str,
            out: TextIO = sys.stdout) -> None:
    """Paired runs of this tree and ``baseline`` (see the module docstring)."""
    here = Path(__file__).resolve().parents[2]
    workers = {"baseline": _worker(baseline.resolve(), controller, fmi),
               "this": _worker(here, controller, fmi)}
    try:
        for bus in buses:
            for w in workers.values():  # a warm-up run each
                _ask(w, bus, 0)
            res: dict[str, list[dict[str, Any]]] = {"baseline": [], "this": []}
            for i in range(pairs):
                order = ("baseline", "this") if i % 2 == 0 else ("this", "baseline")
                for name in order:
                    res[name].append(_ask(workers[name], bus, i % 3))
            for key, label in (("total", "run"), ("rest", "bench part"),
                               ("controller", "control path"), ("cpu", "CPU per run")):
                b = statistics.median(r[key] for r in res["baseline"])
                t = statistics.median(r[key] for r in res["this"])
                ratios = [x[key] / y[key] for x, y in zip(res["this"], res["baseline"],
                                                          strict=True)]
                print(f"bus {bus:6s} {label:12s}: baseline {b:.3f} s, this {t:.3f} s, paired "
                      f"ratio {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max "
                      f"{max(ratios):.2f}, {pairs} pairs)", file=out)
    finally:
        for w in workers.values():
            if w.stdin is not None:
                w.stdin.close()
            w.wait(timeout=60)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf slalom")
    ap.add_argument("--runs", type=int, default=3, help="counted runs per path (default 3)")
    ap.add_argument("--buses", default="none,local", help="comma-separated control paths")
    ap.add_argument("--controller", default="gcmpc")
    ap.add_argument("--fmi", default="2", choices=["2", "3"])
    ap.add_argument("--baseline", type=Path, help="another source tree to compare with")
    ap.add_argument("--pairs", type=int, default=6, help="paired runs per path (--baseline)")
    ap.add_argument("--no-timeseries", action="store_true",
                    help="write no timeseries.csv (as a campaign keeping none)")
    args = ap.parse_args(argv)
    if args.baseline is not None:
        print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores) this tree "
              f"against {args.baseline}, controller {args.controller}")
        compare(args.baseline, args.buses.split(","), args.pairs, args.controller, args.fmi)
        return 0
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
            totals, splits, per_run, cpu = [], [], [], []
            for i in range(args.runs + 1):
                t0, c0 = time.perf_counter(), time.process_time()
                setup = build_setup(scenario, plant, args.controller, seed=i)
                res = run_scenario(setup, Path(tmp) / f"{bus}-{i}", controller=ctrl,
                                   path_factory=factory, timeseries=not args.no_timeseries)
                wall = time.perf_counter() - t0
                cpu_s = time.process_time() - c0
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
                cpu.append(cpu_s)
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
                  f"wall, {statistics.median(cpu):.3f} s CPU -> 1000 runs on 2 workers ~ "
                  f"{500 * statistics.median(per_run) / 60:.1f} min")
    return rc
