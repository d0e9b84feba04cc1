"""Per-step time of the DAS with the front angle at mid-step vs at the step's start.

    python -m testbench.perf.front_angle

The paper's slalom (10 m/s, 10 deg road-wheel sine at 0.5 Hz, 20 s) on the Python reference
plant with ``front_angle="mid-step"``; then both controllers (the same schedule, the default
63-design grid) step through that run's measurements, interleaved step by step (which one goes
first alternates), timed on the thread's CPU clock. Prints median / p99 / max per controller and
the ratio of the medians (``docs/guarantee.md``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.das import GCMPCController
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread


def drv(t: float) -> float:
    """The driver's road-wheel request [rad]: 10 deg at 0.5 Hz."""
    return math.radians(10.0) * math.sin(math.pi * t)


def main() -> int:
    with single_blas_thread():
        spec = DesignSpec()
        a = GCMPCController(spec, front_angle="mid-step", deadline=None)
        b = GCMPCController(spec, front_angle="start", deadline=None, schedule=a.schedule)
        a.prepare()
        b.prepare()
        log = run_closed_loop(a, drv, 20.0, 10.0)
        a.reset()
        b.reset()
        times: dict[str, list[float]] = {"mid-step": [], "start": []}
        for k in range(len(log.delta)):
            x = log.x[k]
            meas = VehicleMeasurement(t=0.02 * k, vx=float(x[3]), vy=float(x[4]), r=float(x[5]))
            dd = drv(0.02 * k)
            order = (("mid-step", a), ("start", b)) if k % 2 else (("start", b), ("mid-step", a))
            for name, ctl in order:
                t0 = time.thread_time()
                ctl.step(meas, dd)
                times[name].append(time.thread_time() - t0)
        for name, tl in times.items():
            t = np.array(tl) * 1e6
            print(f"{name}: median {np.median(t):.0f} us, p99 {np.percentile(t, 99):.0f} us, "
                  f"max {t.max():.0f} us (thread CPU clock, {t.size} steps)")
        print(f"ratio of the medians (mid-step / start): "
              f"{np.median(times['mid-step']) / np.median(times['start']):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
