"""Benchmark: the C controller's step time against the prediction horizon N, side by side.

    python -m testbench.perf horizon [-- --horizons 15 10 8 --scenarios slalom sine_with_dwell
                                         --repeat 3 --default-box]
    python -m testbench.perf horizon -- --horizons 15 7 7,rear_slip_steps=null

``--random K [--states jumps]`` then steps K in-range states (a new one every step, every
other one a corner of the accepted box with ``jumps``) through each N's C library: the worst
steps against the 5 ms deadline.

A horizon item is N, optionally followed by ``,KEY=VALUE`` settings of that case's controllers
(VALUE as ``gcmpc-bench run --set``'s, without commas), e.g. ``7,rear_slip_steps=null``: every
rear-slip row over the whole horizon.

For each scenario and each horizon N (``DesignSpec.horizon``; the paper's N = 15 is the
default) this builds the bench's "gcmpc-c" controller (the scenario's box and step, the
SingleTrack FMI 2 plant's vehicle, ``horizon = N``; with ``--default-box`` the default box's
63-design controller that ``python -m fmu_build.controller`` exports), runs the scenario with
it in the bench's loop (no compute budget) and records every step's inputs and the run's
envelope figures. Then, ``repeat`` times over those inputs, step k of every (scenario, N) is
run in turn, step by step in one process: the C library (``gcmpc_das_step``, its own step time
on the thread's CPU clock: the machine's load does not stretch it) and the Python twin it is
exported from (``make_controller("gcmpc", horizon=N, **C_SETTINGS)``, thread CPU time around
``step``), each prepared before the timed steps. So every row is measured in the same minutes
on the same machine.

Prints per (scenario, N): the C step's median / p99 / max [us] and DAQP iterations p99, the
share of steps that change design, the Python step's median / p99 [us], the largest
|delta_C - delta_py| [rad] over the replay, and the closed-loop figures of the C run: max
|r|/r_max (robust, true), max |alpha_r|/peak (robust, true), max |alpha_f|/peak (true), max
|Fyf|/limit (robust), rms r - r_ref [rad/s], the statuses and the steps outside the one-step
prediction set. Target (issue #19): C step p99 <= 30 us.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.threads import single_blas_thread
from testbench.input_recorder import recorded_inputs

TARGET_P99_US = 30.0  # issue #19: the C step's p99 on this machine


@dataclass
class _Case:
    """One (scenario, horizon): its C controller, Python twin, recorded inputs, run summary
    and the timed samples."""

    scenario: str
    horizon: int
    settings: dict[str, Any]
    c: Any
    py: Any
    calls: list[tuple[float, float, float, float]]
    summary: dict[str, Any]
    t_c: list[float] = field(default_factory=list)
    its: list[int] = field(default_factory=list)
    designs: list[int] = field(default_factory=list)
    t_py: list[float] = field(default_factory=list)
    worst: float = 0.0


def _setup(scenario: str, name: str, settings: dict[str, Any]) -> Any:
    """The bench's set-up of ``scenario`` for controller ``name`` (no compute budget)."""
    from fmu_build import plant_fmus
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    plant = plant_fmus("SingleTrack")["fmi2"]
    return build_setup(load_scenario(scenario), plant, name,
                       controller_settings={"deadline": None, **settings})


def _controller(setup: Any, name: str, settings: dict[str, Any], default_box: bool) -> Any:
    """Controller ``name`` for ``setup`` (the scenario's box and step), or the default box's."""
    from gcmpc_fmu.controllers import make_controller
    from testbench.run_setup import make_controller_for

    if default_box:
        return make_controller(name, deadline=None, **settings)
    return make_controller_for(setup)


def _case(scenario: str, item: tuple[int, dict[str, Any]], default_box: bool) -> _Case:
    """Run ``scenario`` with the "gcmpc-c" controller at ``item``'s horizon and settings
    (recording its inputs) and build the Python twin; both prepared for timed steps."""
    from fmu_build.controller.export import over_c_settings
    from testbench.master import run_scenario

    horizon, extra = item
    settings = {**extra, "horizon": horizon}
    setup = _setup(scenario, "gcmpc-c", settings)
    c = _controller(setup, "gcmpc-c", settings, default_box)
    with TemporaryDirectory() as tmp, recorded_inputs(c) as calls:
        res = run_scenario(setup, Path(tmp), controller=c)
    if not res.ok:
        raise SystemExit(f"{scenario}, horizon {horizon}: the run did not complete "
                         f"({res.summary.get('error')})")
    twin = over_c_settings(settings)
    py = _controller(_setup(scenario, "gcmpc", twin), "gcmpc", twin, default_box)
    py.prepare(solvers=True)
    c.prepare()
    return _Case(scenario, horizon, extra, c, py, calls, res.summary)


def _item(text: str) -> tuple[int, dict[str, Any]]:
    """``N[,KEY=VALUE...]`` as (N, settings); a ValueError naming the item."""
    from gcmpc_fmu.settings_arg import parse_settings

    head, *pairs = text.split(",")
    try:
        n = int(head)
    except ValueError:
        raise ValueError(f"--horizons {text!r}: expected N[,KEY=VALUE...]") from None
    settings = parse_settings(pairs)
    if n < 2 or "horizon" in settings:
        raise ValueError(f"--horizons {text!r}: N >= 2, and the horizon only as N")
    return n, settings


def _label(cs: _Case) -> str:
    return f"{cs.horizon}" + "".join(f",{k}={v}" for k, v in cs.settings.items())


def _timed_passes(cases: list[_Case], repeat: int) -> None:
    """``repeat`` passes; in each, step k of every case in turn (each reset first)."""
    for case in cases:
        case.c._c.set_deadline(None, clock="cpu")  # solve_time on the thread's CPU clock
    n = max(len(cs.calls) for cs in cases)
    for _ in range(repeat):
        for case in cases:
            case.c.reset()
            case.py.reset()
        for k in range(n):
            for case in cases:
                if k >= len(case.calls):
                    continue
                vx, vy, r, dd = case.calls[k]
                o = case.c._c.step(vx, vy, r, dd)
                m = VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r)
                t0 = time.thread_time()
                cmd = case.py.step(m, dd)
                t1 = time.thread_time()
                case.t_c.append(o.solve_time)
                case.its.append(o.iterations)
                case.designs.append(o.design)
                case.t_py.append(t1 - t0)
                case.worst = max(case.worst, abs(o.delta - cmd.delta))


def _switch_share(designs: list[int], n: int) -> float:
    """The share of steps (with a design) whose design differs from the previous step's, or
    that are the first of a pass."""
    d = np.asarray(designs).reshape(-1, n)
    prev = np.concatenate([np.full((d.shape[0], 1), -2), d[:, :-1]], axis=1)
    has = d >= 0
    return float(np.sum((d != prev) & has) / max(1, np.sum(has)))


def _figures(s: dict[str, Any]) -> str:
    def g(key: str, sub: str) -> float:
        return float(s.get(key, {}).get(sub, float("nan")))

    mv = s.get("model_validity", {})
    return (f"yaw {g('max_abs_r_over_r_max', 'robust'):.3f}/"
            f"{g('max_abs_r_over_r_max', 'true'):.3f}  "
            f"rear {g('max_abs_alpha_r_over_peak', 'robust'):.3f}/"
            f"{g('max_abs_alpha_r_over_peak', 'true'):.3f}  "
            f"front {g('max_abs_alpha_f_over_peak', 'true'):.3f}  "
            f"Fyf {g('max_abs_Fyf_over_limit', 'robust'):.3f}  "
            f"rms {g('tracking_rms', 'r_minus_r_ref'):.3f}  "
            f"{s.get('status_counts')}  outside {mv.get('steps_outside', '-')}"
            f"/{mv.get('steps', '-')}")


def _report(cases: list[_Case]) -> None:
    w = max(3, *(len(_label(cs)) for cs in cases))
    print(f"{'scenario':16s} {'N':>{w}s} {'C median':>9s} {'p99':>7s} {'max':>7s} {'it p99':>6s} "
          f"{'switch':>7s} {'Py median':>10s} {'p99':>7s} {'|dC-dpy|':>9s}  [us, CPU clock]")
    for cs in cases:
        c = np.asarray(cs.t_c) * 1e6
        p = np.asarray(cs.t_py) * 1e6
        print(f"{cs.scenario:16s} {_label(cs):>{w}s} {np.median(c):9.1f} "
              f"{np.percentile(c, 99):7.1f} {c.max():7.1f} {np.percentile(cs.its, 99):6.0f} "
              f"{_switch_share(cs.designs, len(cs.calls)) * 100:6.1f}% {np.median(p):10.1f} "
              f"{np.percentile(p, 99):7.1f} {cs.worst:9.2g}")
    print("closed loop of each C run (max |r|/r_max robust/true, max |alpha_r|/peak robust/"
          "true, max |alpha_f|/peak true, max |Fyf|/limit robust, rms r - r_ref [rad/s], "
          "statuses, steps outside the one-step set):")
    for cs in cases:
        print(f"  {cs.scenario:16s} N {_label(cs)}: {_figures(cs.summary)}")
    for scen in dict.fromkeys(cs.scenario for cs in cases):
        met = [_label(cs) for cs in cases if cs.scenario == scen
               and np.percentile(np.asarray(cs.t_c) * 1e6, 99) <= TARGET_P99_US]
        print(f"{scen}: C step p99 <= {TARGET_P99_US:.0f} us at N in {met or 'none'}")


def _random_states(cases: list[_Case], n: int, kind: str) -> None:
    """``n`` in-range states (``perf.controller.random_states``, seed 12), a new one every
    step, through each case's C library in turn (its own CPU clock, no budget): the step time
    against the deadline the controller runs with by default (``DasSettings().deadline``)."""
    from gcmpc_fmu.das import DasSettings
    from testbench.perf.controller import random_states

    deadline = DasSettings().deadline
    first: dict[str, _Case] = {}  # one C library per horizon item (its first scenario's)
    for cs in cases:
        first.setdefault(_label(cs), cs)
    states = random_states(n, cases[0].py.settings, kind)
    times: dict[str, list[float]] = {k: [] for k in first}
    for cs in first.values():
        cs.c.reset()
    for vx, vy, r, dd in states:
        for k, cs in first.items():
            times[k].append(cs.c._c.step(vx, vy, r, dd).solve_time)
    print(f"{n} {kind} in-range states (a new one every step; the first scenario's "
          f"controller of each N), C step [us, CPU clock] median / p99 / max, steps over the "
          f"{deadline * 1e3:g} ms deadline:")
    for k, cs in first.items():
        t = np.asarray(times[k]) * 1e6
        print(f"  N {k} ({cs.scenario}): {np.median(t):.1f} / "
              f"{np.percentile(t, 99):.1f} / {t.max():.1f}, over: "
              f"{int(np.sum(t > deadline * 1e6))}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf horizon")
    ap.add_argument("--horizons", nargs="+", default=["15", "10", "8"],
                    metavar="N[,KEY=VALUE...]")
    ap.add_argument("--scenarios", nargs="+", default=["slalom", "sine_with_dwell"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--default-box", action="store_true",
                    help="the default box's controller (python -m fmu_build.controller's), "
                         "not the scenario's")
    ap.add_argument("--random", type=int, default=0, metavar="K",
                    help="then K random in-range states through each N's C library")
    ap.add_argument("--states", default="random", choices=("random", "jumps"),
                    help="the kind of --random states (jumps: every other one a corner)")
    args = ap.parse_args(argv or [])
    try:
        items = [_item(h) for h in args.horizons]
    except ValueError as exc:
        ap.error(str(exc))
    if args.repeat < 1 or args.random < 0:
        ap.error("--repeat >= 1 and --random >= 0")
    with single_blas_thread():
        cases = [_case(s, it, args.default_box) for s in args.scenarios for it in items]
        _timed_passes(cases, args.repeat)
        _report(cases)
        if args.random:
            _random_states(cases, args.random, args.states)
    for cs in cases:
        cs.c.close()
    return 0
