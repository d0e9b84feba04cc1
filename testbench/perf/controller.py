"""Benchmark of the DAS controller: offline grid design time, cache load time, per-step time.

``python -m testbench.perf controller [-- --path qp|socp] [--amp DEG] [--duration S]
[--controllers gcmpc,nominal] [--no-offline] [--blend-alpha DEG] [--blend-vx M/S]]``

Scenario (paper Sec. V): start at 10 m/s, accelerate at 1 m/s^2, road-wheel slalom
amp sin(2 pi 0.5 t) (default 10 deg), on the Python reference plant (RK4, 20 ms control period),
tire parameters fixed at a low-grip corner of W (rear C +20 %, mu and R_mu -10 %, front C -20 %).
Targets: per-step p99 under 3 ms, offline grid under 2 min.
"""

from __future__ import annotations

import argparse
import gc
import math
import tempfile
import time
from collections import Counter

import numpy as np

from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.das import GCMPCController
from gcmpc_fmu.schedule import DesignSpec, build_schedule, load_schedule
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import ZERO_BOX
from gcmpc_fmu.vehicle import TireScales


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf controller")
    ap.add_argument("--path", default="qp", choices=("socp", "qp"),
                    help="online path (the controller's default: qp with the socp backup)")
    ap.add_argument("--amp", type=float, default=10.0, help="slalom amplitude [deg road wheel]")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--controllers", default="gcmpc,nominal")
    ap.add_argument("--no-offline", action="store_true", help="skip the uncached grid design")
    ap.add_argument("--blend-alpha", type=float, default=0.0,
                    help="blend band half-width around alpha_hat cell boundaries [deg]")
    ap.add_argument("--blend-vx", type=float, default=0.0,
                    help="blend band half-width around vx cell boundaries [m/s]")
    a = ap.parse_args(argv)
    # one BLAS thread, as in the bench and the ECU (see gcmpc_fmu.threads)
    with single_blas_thread():
        return _run(a)


def _run(a: argparse.Namespace) -> int:
    spec = DesignSpec()
    with tempfile.TemporaryDirectory() as tmp:
        if not a.no_offline:
            t0 = time.perf_counter()
            sched = build_schedule(spec)
            print(f"offline grid design: {sched.n_designs} designs "
                  f"({len(spec.vx_grid)} vx x {len(spec.alpha_grid_deg)} alpha_hat_r), "
                  f"{time.perf_counter() - t0:.1f} s (target < 120 s)")
        load_schedule(spec, directory=tmp)
        t0 = time.perf_counter()
        load_schedule(spec, directory=tmp)
        print(f"cache load: {1e3 * (time.perf_counter() - t0):.0f} ms (target < 1 s)")
        amp = math.radians(a.amp)
        corner = TireScales(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)
        for name in a.controllers.split(","):
            s = spec if name == "gcmpc" else DesignSpec(box=ZERO_BOX, uncertain=False)
            ctl = GCMPCController(s, name=name, backend=a.path, cache_dir=tmp,
                                  blend_vx=a.blend_vx, blend_alpha_deg=a.blend_alpha)
            ctl.prepare()  # set up every grid point's solver before timing
            gc.collect()
            gc.freeze()  # long-lived setup objects out of the collector's way (real-time use)
            log = run_closed_loop(ctl, lambda t: amp * math.sin(math.pi * t), a.duration, 10.0,
                                  ax_cmd=lambda t: 1.0, scales=corner)
            gc.unfreeze()
            ts = np.array([c.solve_time for c in log.commands]) * 1e3
            r_ratio = np.abs(log.r) / np.array([c.r_max for c in log.commands])
            st = Counter(c.status for c in log.commands)
            print(f"{name} [{a.path}]: {ts.size} steps, per step median {np.median(ts):.2f} ms, "
                  f"p99 {np.percentile(ts, 99):.2f} ms, max {ts.max():.2f} ms (target p99 < 3 ms)")
            print(f"  max |r|/r_max {r_ratio.max():.3f}, max |alpha_r| "
                  f"{math.degrees(np.abs(log.alpha_r).max()):.2f} deg (robust peak "
                  f"{math.degrees(ctl.schedule.rear.alpha_peak_robust):.2f}), statuses {dict(st)}, "
                  f"max slack {max(c.slack for c in log.commands):.3g}")
            dd, dr = np.diff(log.delta), np.diff(log.delta_driver)
            print(f"  command smoothness: max |d delta| per step "
                  f"{math.degrees(np.abs(dd).max()):.2f} deg, total variation "
                  f"{math.degrees(np.abs(dd).sum()):.0f} deg (driver "
                  f"{math.degrees(np.abs(dr).sum()):.0f} deg)")
    return 0
