"""Per-step time of the gcmpc controller: grid-speed model vs ``vx_cell=True`` (issue #11).

    python -m testbench.perf.model_cell [TIMESERIES_CSV]

Replays the measured states and driver inputs of a slalom run (default: runs the README slalom
first, seed 0, into a temporary folder) through both controllers in the same process,
alternating step by step, one BLAS thread; prints median / p99 / max per step.
"""

from __future__ import annotations

import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.das import make_gcmpc
from gcmpc_fmu.threads import single_blas_thread


def _rows(argv: list[str]) -> list[dict[str, str]]:
    if argv:
        return list(csv.DictReader(Path(argv[0]).open()))
    from testbench.bundled_plant import default_plant
    from testbench.master import run_scenario
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    out = Path(tempfile.mkdtemp(prefix="gcmpc-perf-cell-"))
    run_scenario(build_setup(load_scenario("slalom"), default_plant(), "gcmpc", seed=0), out)
    return list(csv.DictReader((out / "timeseries.csv").open()))


def main(argv: list[str]) -> int:
    rows = _rows(argv)
    with single_blas_thread():
        ctl = {"grid speed": make_gcmpc(), "vx_cell=True": make_gcmpc(vx_cell=True)}
        for c in ctl.values():
            c.prepare()
            c.reset()
        times: dict[str, list[float]] = {k: [] for k in ctl}
        for r in rows:
            m = VehicleMeasurement(t=float(r["t"]), vx=float(r["vx"]), vy=float(r["vy"]),
                                   r=float(r["r"]))
            for k, c in ctl.items():
                t0 = time.perf_counter()
                c.step(m, float(r["delta_driver"]))
                times[k].append(time.perf_counter() - t0)
    for k, v in times.items():
        a = np.array(v) * 1e3
        print(f"{k}: median {np.median(a):.2f} ms, p99 {np.percentile(a, 99):.2f} ms, "
              f"max {a.max():.2f} ms ({a.size} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
