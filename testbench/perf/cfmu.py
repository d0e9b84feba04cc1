"""Benchmark: the C controller's step (libgcmpc_das, the GCMPC_DAS FMU) side by side with the
Python controller, in the same process, interleaved step by step on the same inputs.

    python -m testbench.perf cfmu [-- --scenario slalom --repeat 3 --scenario-box]

The inputs are those of a bench run of the Python controller the FMU is built from
(``make_controller("gcmpc", **C_SETTINGS)``: ``backup=None``, the C controller's solver path;
no compute budget) on the scenario's maneuver with the SingleTrack FMI 2 plant: the default
box's controller and FMU (``python -m fmu_build.controller``), or with ``--scenario-box`` the
scenario's box (its bench controller and ``python -m fmu_build.controller --scenario NAME``).
Then, ``repeat`` times over that sequence (each controller reset first), each step k is run by:
the Python controller (wall clock ``perf_counter`` and thread CPU time around ``step``), the C
library through ctypes (its own step time on the monotonic clock, measured inside C, and the
wall time of the ctypes call) and the FMI 2 FMU through fmpy (set inputs, doStep, get outputs).
Also the C steps without the first solve of each design after a reset (that one sets its DAQP
workspace up, as the Python backend does on its first solve) and a separate C pass on the
thread's CPU clock (the machine's load does not stretch it).
Prints median / p99 / max in microseconds and the Python / C ratios, and checks that the
commands agree (max |delta_C - delta_py|). Target (issue #19): C p99 <= 30 us.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.threads import single_blas_thread


def _stats(x: list[float]) -> tuple[float, float, float]:
    a = np.asarray(x) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf cfmu")
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario-box", action="store_true",
                    help="the scenario's box (its bench controller and FMU), not the default")
    args = ap.parse_args(argv or [])
    from fmu_build import plant_fmus
    from fmu_build.build import REPO_ROOT
    from fmu_build.controller.build import build_controller, scenario_controller
    from fmu_build.controller.clib import CController
    from fmu_build.controller.export import C_SETTINGS
    from gcmpc_fmu.controllers import make_controller
    from gcmpc_fmu.fmu_controller import FmuController
    from testbench.master import run_scenario
    from testbench.run_setup import build_setup, make_controller_for
    from testbench.scenario import load_scenario

    with single_blas_thread():
        plant = plant_fmus("SingleTrack")["fmi2"]
        setup = build_setup(load_scenario(args.scenario), plant, "gcmpc",
                            controller_settings=dict(C_SETTINGS))
        if args.scenario_box:
            cb = build_controller(REPO_ROOT / "build" / "fmus" / args.scenario,
                                  REPO_ROOT / "build" / f"libgcmpc_das-{args.scenario}",
                                  controller=scenario_controller(args.scenario))

            def twin() -> Any:
                return make_controller_for(setup)
        else:
            cb = build_controller()

            def twin() -> Any:
                return make_controller("gcmpc", deadline=None, **C_SETTINGS)
        rec = twin()
        calls: list[tuple[float, float, float, float]] = []
        step = rec.step

        def recorder(meas: VehicleMeasurement, dd: float):  # type: ignore[no-untyped-def]
            calls.append((meas.vx, meas.vy, meas.r, dd))
            return step(meas, dd)

        rec.step = recorder  # type: ignore[method-assign]
        with TemporaryDirectory() as tmp:
            run_scenario(setup, Path(tmp), controller=rec)
        py = twin()
        getattr(py, "prepare", lambda: None)()
        c = CController(cb.shared_lib)
        c.set_deadline(None, clock="wall")  # no budget; solve_time on the monotonic clock
        fmu = FmuController(cb.fmus["2"], deadline=None)
        t_py, t_py_cpu, t_c, t_c_call, t_fmu = [], [], [], [], []
        t_c_warm: list[float] = []
        worst = 0.0
        for _ in range(args.repeat):
            py.reset()
            c.reset()
            fmu.reset()
            seen: set[int] = set()
            for vx, vy, r, dd in calls:
                m = VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r)
                w0, c0 = time.perf_counter(), time.thread_time()
                cmd = py.step(m, dd)
                c1, w1 = time.thread_time(), time.perf_counter()
                o = c.step(vx, vy, r, dd)
                w2 = time.perf_counter()
                fmu.step(m, dd)
                w3 = time.perf_counter()
                t_py.append(w1 - w0)
                t_py_cpu.append(c1 - c0)
                t_c.append(o.solve_time)
                if o.design in seen:  # not the first solve of its design since the reset
                    t_c_warm.append(o.solve_time)
                seen.add(o.design)
                t_c_call.append(w2 - w1)
                t_fmu.append(w3 - w2)
                worst = max(worst, abs(o.delta - cmd.delta))
        fmu.close()
        c.set_deadline(None, clock="cpu")  # solve_time on the thread's CPU clock
        t_c_cpu = []
        for _ in range(args.repeat):
            c.reset()
            for vx, vy, r, dd in calls:
                t_c_cpu.append(c.step(vx, vy, r, dd).solve_time)
    n = len(t_py)
    rows = [("Python controller step, wall", t_py), ("Python controller step, CPU", t_py_cpu),
            ("C step (libgcmpc_das, inside C, monotonic)", t_c),
            ("C step, without a design's first solve", t_c_warm),
            ("C step, CPU clock (separate pass)", t_c_cpu),
            ("C step through ctypes, wall", t_c_call),
            ("FMU step via fmpy (set/doStep/get)", t_fmu)]
    print(f"scenario {args.scenario}: {len(calls)} steps x {args.repeat} = {n} samples each, "
          f"interleaved; max |delta_C - delta_py| = {worst:.3g} rad")
    print(f"{'':46s} {'median':>9s} {'p99':>9s} {'max':>9s}  [us]")
    stats = {}
    for name, x in rows:
        stats[name] = _stats(x)
        print(f"{name:46s} {stats[name][0]:9.1f} {stats[name][1]:9.1f} {stats[name][2]:9.1f}")
    pm, pp, _ = stats[rows[0][0]]
    cm, cp, _ = stats[rows[2][0]]
    print(f"ratio Python wall / C: median {pm / cm:.1f}x, p99 {pp / cp:.1f}x; "
          f"C p99 {cp:.1f} us vs target 30 us: {'met' if cp <= 30 else 'not met'}")
    return 0 if math.isfinite(worst) else 1


if __name__ == "__main__":
    raise SystemExit(main())
