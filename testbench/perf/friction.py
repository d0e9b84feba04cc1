"""Benchmark: what the online friction estimate adds to a controller step (issue #14: < 50 us
median).

``python -m testbench.perf friction [-- --duration S] [--amp DEG] [--mu SCALE]``

The closed loop of ``python -m testbench.perf controller`` (paper slalom from 10 m/s at
1 m/s^2, road-wheel amplitude ``--amp`` deg, the Python reference plant, tires at the low-grip
corner of the box), here with the friction-adaptive controller ("gcmpc-adaptive",
:mod:`gcmpc_fmu.adaptive`; its GCMPC designs come from the schedule cache) and the road friction
``--mu`` x nominal, not told to the controller. In the same process and the same steps it times
(wall clock, one BLAS thread):

- the whole adaptive step (estimator update, level selection, the active GCMPC's step);
- the active GCMPC's step alone (inside the adaptive step);
- the estimator update alone (:meth:`gcmpc_fmu.friction.FrictionEstimator.update`).

"added" = whole - GCMPC per step: what the estimate costs the controller step. Printed as
median / p99 / max in microseconds, with the ratio of the medians. Then the run's estimator
inputs are replayed through a fresh estimator of each implementation of the consistent
intervals, alternating step by step: the scalar search (``consistent``, the one in use) and the
whole-grid reference (``consistent_grid``, the numpy evaluation of the previous version), their
update medians side by side and whether their bounds agree on every step.
"""

from __future__ import annotations

import argparse
import gc
import math
import time
from dataclasses import replace

import numpy as np

from gcmpc_fmu.adaptive import make_adaptive
from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.vehicle import VehicleParams
from testbench.perf.controller import CORNER


def _stats(a_s: list[float]) -> str:
    a = np.asarray(a_s, dtype=float) * 1e6
    return f"median {np.median(a):7.1f}  p99 {np.percentile(a, 99):7.1f}  max {a.max():8.1f} us"


def _replay(used: FrictionEstimator, inputs: list[tuple[float, ...]]) -> None:
    """The recorded update inputs through the scalar search and the grid reference,
    alternating (module docstring)."""
    new = FrictionEstimator(used.params, used.box, used.h)
    ref = FrictionEstimator(used.params, used.box, used.h)
    ref.consistent = ref.consistent_grid  # type: ignore[method-assign]
    t_new: list[float] = []
    t_ref: list[float] = []
    same = True
    for args in inputs:
        t0 = time.perf_counter()
        new.update(*args)
        t1 = time.perf_counter()
        ref.update(*args)
        t2 = time.perf_counter()
        t_new.append(t1 - t0)
        t_ref.append(t2 - t1)
        same = same and (new.front, new.rear) == (ref.front, ref.rear)
    print(f"  replay of the {len(inputs)} updates, alternating:")
    print(f"    scalar search (in use)   {_stats(t_new)}")
    print(f"    whole-grid reference     {_stats(t_ref)}")
    print(f"    bounds equal on every step: {same}")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf friction")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--amp", type=float, default=10.0, help="slalom amplitude [deg road wheel]")
    ap.add_argument("--mu", type=float, default=0.6, help="road friction x nominal (not told)")
    a = ap.parse_args(argv)
    with single_blas_thread():
        return _run(a)


def _run(a: argparse.Namespace) -> int:
    nominal = VehicleParams()
    ctl = make_adaptive(vehicle=nominal)
    t_inner: list[float] = []
    t_est: list[float] = []
    t_all: list[float] = []
    for c in ctl.controllers:  # time each design's step inside the adaptive step
        real_step = c.step

        def timed_step(meas, dd, _f=real_step):
            t0 = time.perf_counter()
            out = _f(meas, dd)
            t_inner.append(time.perf_counter() - t0)
            return out

        c.step = timed_step
    real_update = ctl.estimator.update

    inputs: list[tuple[float, ...]] = []

    def timed_update(*args: float) -> None:
        t0 = time.perf_counter()
        real_update(*args)
        t_est.append(time.perf_counter() - t0)
        inputs.append(args)

    ctl.estimator.update = timed_update  # type: ignore[method-assign]
    real_outer = ctl.step

    class Outer:
        name, period = ctl.name, ctl.period

        def reset(self) -> None:
            ctl.reset()

        def prepare(self) -> None:
            ctl.prepare()

        def step(self, meas, dd):
            t0 = time.perf_counter()
            out = real_outer(meas, dd)
            t_all.append(time.perf_counter() - t0)
            return out

    amp = math.radians(a.amp)
    plant = replace(nominal, mu=nominal.mu * a.mu)
    gc.collect()
    gc.freeze()
    try:
        run_closed_loop(Outer(), lambda t: amp * math.sin(math.pi * t), a.duration, 10.0,
                              p=plant, ax_cmd=lambda t: 1.0, scales=CORNER)
    finally:
        gc.unfreeze()
    added = [w - i for w, i in zip(t_all, t_inner, strict=True)]
    n = len(t_all)
    print(f"gcmpc-adaptive, road mu {a.mu:g} x nominal (not told), {n} steps, levels "
          f"{ctl.levels}, estimator updates {len(t_est)}")
    print(f"  adaptive step (whole)      {_stats(t_all)}")
    print(f"  active GCMPC step          {_stats(t_inner)}")
    print(f"  added by the estimate      {_stats(added)}  (target median < 50 us)")
    print(f"  estimator update alone     {_stats(t_est)}")
    print(f"  ratio of medians whole / GCMPC {np.median(t_all) / np.median(t_inner):.3f}")
    _replay(ctl.estimator, inputs)
    lv = [x[1] for x in ctl.level_log]
    lo, hi = ctl.estimator.bound
    print(f"  levels used {sorted(set(lv))}, final bound [{lo:.3f}, {hi:.3f}] (true mu "
          f"{plant.mu * CORNER.mu_r:.3f} rear, {plant.mu * CORNER.mu_f:.3f} front)")
    return 0
