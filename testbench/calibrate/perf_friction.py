"""Benchmark: the online friction estimator's cost per controller step.

    python -m testbench.calibrate.perf_friction [--steps N]

Feeds the estimator (:class:`gcmpc_fmu.friction.FrictionEstimator`, defaults, Table II vehicle
and box) the measurements of a bench slalom on the bundled SingleTrack plant (no assistance,
so the tires reach saturation) and prints the median / p99 / max time of ``update`` in
microseconds, with one BLAS thread as in the bench loop.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams


def _measurements(steps: int) -> list[tuple[float, float, float, float, float]]:
    import csv
    import tempfile
    from pathlib import Path

    from testbench.bundled_plant import default_plant
    from testbench.master import run_scenario
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    sc = load_scenario("slalom")
    sc = sc.with_overrides(duration=min(sc.duration, steps * sc.step))
    with tempfile.TemporaryDirectory() as d:
        res = run_scenario(build_setup(sc, default_plant(), "none"), Path(d))
        with (res.out_dir / "timeseries.csv").open() as fh:
            rows = list(csv.DictReader(fh))
    return [(float(r["vx"]), float(r["vy"]), float(r["r"]), float(r["ay"]),
             float(r["delta"])) for r in rows]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args(argv)
    meas = _measurements(args.steps)
    est = FrictionEstimator(VehicleParams(), UncertaintyBox(), 0.02)
    ts = []
    with single_blas_thread():
        for m in meas:
            t0 = time.perf_counter()
            est.update(*m)
            ts.append(time.perf_counter() - t0)
    us = 1e6 * np.asarray(ts)
    print(f"friction estimator update: {len(ts)} steps, median {np.median(us):.1f} us, "
          f"p99 {np.percentile(us, 99):.1f} us, max {us.max():.1f} us")
    print(f"final bound: front [{est.front.lo:.3f}, {est.front.hi:.3f}], "
          f"rear [{est.rear.lo:.3f}, {est.rear.hi:.3f}] (true mu 1.0 x tire scales in the box)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
