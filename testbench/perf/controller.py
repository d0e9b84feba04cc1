"""Benchmark of the DAS controller: offline grid design time, cache load time, per-step time.

``python -m testbench.perf controller [-- --backend daqp|clarabel|osqp] [--amp DEG]
[--duration S] [--controllers gcmpc,nominal] [--no-offline] [--blend-alpha DEG]
[--blend-vx M/S] [--random N [--states random|jumps] [--stages K]] [--clock cpu|wall]
[--baseline REV] [--compare REV [--rounds K] [--c-settings] [--replay]]
[--engine [--repeat R]] [--kernel [--repeat R]]]``

Scenario (paper Sec. V): start at 10 m/s, accelerate at 1 m/s^2, road-wheel slalom
amp sin(2 pi 0.5 t) (default 10 deg), on the Python reference plant (RK4, 20 ms control period),
tire parameters fixed at a low-grip corner of W (rear C +20 %, mu and R_mu -10 %, front C -20 %).

Per controller it prints the DAS step (wall clock around ``step``, and the controller's own
``solve_time`` on its deadline clock), the library's QP solve and the backend solver's own
reported time (median / p99 / max, and the ratio of the medians), the envelope figures and the
statuses and reasons, and ``prepare()``'s time and memory. ``--random N``: N random in-range
states, jumping every step (the deadline's worst case: the worst step against the deadline, the
reasons, the designs set up inside a step, DAQP's largest time per iteration); ``--states
jumps``: every other one a corner of the accepted box; ``--stages K``: the K slowest of them
with their solver stages (each solve per backend, the cold restart, a fallback of the deadline
rule) and each stage's thread CPU time. ``--baseline REV``: the same slalom with the code of
git revision REV (e.g. the commit before this work), in a subprocess, side by side.
``--compare REV``: this checkout and REV's controller in alternating whole runs of the slalom
(``--rounds``); with ``--replay`` step by step instead: the slalom's inputs recorded once and
replayed into one process per side, the two stepping in turn, so that the machine's load falls
on both alike even for the p99 and the max (and a design's first visit in a fresh process,
slower by its cold memory, is in both).
``--engine``: the Python controller and "gcmpc-c" (its exported, compiled C in process,
``fmu_build.controller.engine``) side by side in one run: the Python controller's slalom
(``make_controller("gcmpc", **C_SETTINGS)``, the settings gcmpc-c implements, default box,
deadline and clock) is recorded, then its inputs are replayed ``--repeat`` times into both,
interleaved step by step (a loaded machine slows both alike); per path the step (wall around
``step``, and the controller's own time on its deadline clock), the Python QP solve and
DAQP's own reported time (the Python run's solves: the C step solves the same problems with
the same DAQP, the same iteration counts), the ratios to DAQP's own median, the largest
angle difference and the status counts.
``--kernel``: the Python controller's QP solve with the DAQP option ``kernel`` (one compiled
call per solve, ``fmu_build/controller/c/qp_kernel.c``) beside the same C build of DAQP without
it and the wheel, on the recorded slalom (the ``--engine`` settings) in turns of one whole
replay per path, ``--repeat`` rounds.
Targets (issue #12): step p99 <= 200 us, max <= 1 ms, median <= 80 us; QP solve median within
3 x of DAQP's own.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from fmu_build.controller.kernel import kernel_solver_options
from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.das import GCMPCController
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.schedule import DesignSpec, build_schedule, load_schedule
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import ZERO_BOX
from gcmpc_fmu.vehicle import TireScales
from testbench.input_recorder import recorded_inputs

CORNER = TireScales(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)


def _stats(a_s) -> str:
    a = np.asarray(a_s, dtype=float) * 1e6
    return f"median {np.median(a):7.1f}  p99 {np.percentile(a, 99):7.1f}  max {a.max():8.1f} us"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf controller")
    ap.add_argument("--backend", default="daqp",
                    help="online backend (the controller's default: daqp, clarabel backup)")
    ap.add_argument("--amp", type=float, default=10.0, help="slalom amplitude [deg road wheel]")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--controllers", default="gcmpc,nominal",
                    help="comma-separated, of " + ", ".join(CONTROLLERS))
    ap.add_argument("--no-offline", action="store_true", help="skip the uncached grid design")
    ap.add_argument("--blend-alpha", type=float, default=0.0,
                    help="blend band half-width around alpha_hat cell boundaries [deg]")
    ap.add_argument("--blend-vx", type=float, default=0.0,
                    help="blend band half-width around vx cell boundaries [m/s]")
    ap.add_argument("--random", type=int, default=0,
                    help="also N random in-range states with jumps (worst case of the deadline)")
    ap.add_argument("--clock", default="cpu", choices=("cpu", "wall"),
                    help="the deadline's clock (DasSettings.deadline_clock)")
    ap.add_argument("--baseline", default="",
                    help="git revision whose controller runs the same slalom (side by side)")
    ap.add_argument("--compare", default="",
                    help="git revision to compare with, interleaved runs of one harness "
                         "(before/after side by side, ratios to DAQP's own time)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds of --compare")
    ap.add_argument("--replay", action="store_true",
                    help="--compare step by step: both sides (one process each) replay the "
                         "recorded slalom's inputs --rounds times, one step each in turn")
    ap.add_argument("--c-settings", action="store_true",
                    help="--compare both sides with the C twin's settings (C_SETTINGS: no "
                         "backup, as the Python side of --engine)")
    ap.add_argument("--engine", action="store_true",
                    help="the Python controller and gcmpc-c (compiled C) side by side")
    ap.add_argument("--repeat", type=int, default=3,
                    help="replays of the slalom (--engine, --kernel)")
    ap.add_argument("--kernel", action="store_true",
                    help="the Python controller's QP solve with the DAQP option kernel (one "
                         "compiled call per solve, on the C build of DAQP) beside the same "
                         "build without it and the default (the daqp wheel), in turns of "
                         "one replay each")
    ap.add_argument("--compare-random", type=int, default=0,
                    help="random in-range states in the first round of each side (--compare)")
    ap.add_argument("--states", default="random", choices=STATE_KINDS,
                    help="--random's states: 'random' (uniform over the accepted ranges) or "
                         "'jumps' (every other state a corner of the accepted box)")
    ap.add_argument("--passes", type=int, default=1,
                    help="--random's states run P times (each state's least time: the "
                         "input's own cost, without the load's)")
    ap.add_argument("--stages", type=int, default=0,
                    help="with --random: the K slowest steps' solver stages (CPU time each)")
    a = ap.parse_args(argv)
    if a.compare:
        if a.replay:
            _compare_replay(a)
        else:
            _compare(a)
        return 0
    if a.kernel:
        with single_blas_thread():
            return _kernel(a)
    if a.engine:
        with single_blas_thread():
            return _engine(a)
    # one BLAS thread, as in the bench and the ECU (see gcmpc_fmu.threads)
    with single_blas_thread():
        return _run(a)


class _Timed:
    """Wraps a controller's step with a wall-clock timer."""

    def __init__(self, ctl) -> None:
        self.ctl, self.name, self.wall = ctl, ctl.name, []
        self.period = getattr(ctl, "period", None)

    def reset(self) -> None:
        self.ctl.reset()

    def prepare(self) -> None:
        self.ctl.prepare()

    def step(self, meas, dd):
        t0 = time.perf_counter()
        cmd = self.ctl.step(meas, dd)
        self.wall.append(time.perf_counter() - t0)
        return cmd


def _rss() -> int:
    """[bytes] This process's resident set size (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _record_solves() -> list:
    """Record every library solve (its time and the solver's own) while benchmarking."""
    rec: list = []
    real = GCMPC.solve

    def solve(self, *args, **kw):
        sol = real(self, *args, **kw)
        rec.append((sol.solve_time, sol.solver_time, sol.path))
        return sol

    GCMPC.solve = solve  # type: ignore[method-assign]
    rec.append(real)  # the original, restored by the caller
    return rec


# --controllers: the robust DAS, its QP through the compiled kernel (the "gcmpc-kernel"
# controller's DAQP options), the nominal MPC
CONTROLLERS = ("gcmpc", "gcmpc-kernel", "nominal")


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
        for name in a.controllers.split(","):
            if name not in CONTROLLERS:
                raise SystemExit(f"--controllers: {name!r} is not one of {', '.join(CONTROLLERS)}")
            s = DesignSpec(box=ZERO_BOX, uncertain=False) if name == "nominal" else spec
            extra = ({"solver_options": kernel_solver_options()} if name == "gcmpc-kernel"
                     else {})
            ctl = GCMPCController(s, name=name, backend=a.backend, deadline_clock=a.clock,
                                  cache_dir=None if a.no_offline else tmp,
                                  blend_vx=a.blend_vx, blend_alpha_deg=a.blend_alpha, **extra)
            rss0 = _rss()
            ctl.prepare()  # set up every grid point's solver before timing
            print(f"{name}: prepare() {1e3 * ctl.prepare_time:.0f} ms, resident memory "
                  f"+{(_rss() - rss0) / 2**20:.1f} MiB, {len(ctl._mpcs)} designs")
            timed = _Timed(ctl)
            rec = _record_solves()
            real = rec.pop()
            gc.collect()
            gc.freeze()  # long-lived setup objects out of the collector's way (real-time use)
            try:
                log = run_closed_loop(timed, lambda t: amp * math.sin(math.pi * t), a.duration,
                                      10.0, ax_cmd=lambda t: 1.0, scales=CORNER)
            finally:
                gc.unfreeze()
                GCMPC.solve = real  # type: ignore[method-assign]
            own = np.array([c.solve_time for c in log.commands])
            r_ratio = np.abs(log.r) / np.array([c.r_max for c in log.commands])
            st = Counter(c.status for c in log.commands)
            rs = Counter(c.reason for c in log.commands if c.reason)
            print(f"{name} [{a.backend}]: {own.size} steps")
            print(f"  DAS step, wall        {_stats(timed.wall)}  (target 80 / 200 / 1000)")
            print(f"  DAS step, {ctl.settings.deadline_clock:4s} clock   {_stats(own)}  "
                  f"(deadline {ctl.settings.deadline})")
            lib = np.array([r[0] for r in rec])
            sv = np.array([r[1] for r in rec])
            fin = np.isfinite(sv)
            print(f"  QP solve (library)    {_stats(lib)}")
            if fin.any():
                print(f"  solver's own time     {_stats(sv[fin])}  ratio of medians "
                      f"{np.median(lib[fin]) / np.median(sv[fin]):.1f}x")
            print(f"  max |r|/r_max {r_ratio.max():.3f}, max |alpha_r| "
                  f"{math.degrees(np.abs(log.alpha_r).max()):.2f} deg (robust peak "
                  f"{math.degrees(ctl.schedule.rear.alpha_peak_robust):.2f}), statuses {dict(st)}, "
                  f"reasons {dict(rs)}, max slack {max(c.slack for c in log.commands):.3g}")
            dd, dr = np.diff(log.delta), np.diff(log.delta_driver)
            print(f"  command smoothness: max |d delta| per step "
                  f"{math.degrees(np.abs(dd).max()):.2f} deg, total variation "
                  f"{math.degrees(np.abs(dd).sum()):.0f} deg (driver "
                  f"{math.degrees(np.abs(dr).sum()):.0f} deg)")
            if a.random:
                _random_states(ctl, a.random, a.stages, a.states, a.passes)
        if a.baseline:
            _baseline(a)
    return 0


def _engine(a: argparse.Namespace) -> int:
    """The Python controller and gcmpc-c interleaved on the recorded slalom (see the module
    docstring)."""
    from fmu_build.controller.export import C_SETTINGS
    from gcmpc_fmu.controller import VehicleMeasurement
    from gcmpc_fmu.controllers import make_controller

    kw = dict(backend=a.backend, deadline_clock=a.clock)
    py = make_controller("gcmpc", **kw, **C_SETTINGS)
    eng = make_controller("gcmpc-c", **kw)
    py.prepare()  # every design's solvers set up before any timed step (as the bench does)
    eng.prepare()
    calls = _record_sine(py, a)
    rec = _record_solves()
    real = rec.pop()
    w_py, o_py, w_c, o_c = [], [], [], []
    worst, st_py, st_c = 0.0, Counter(), Counter()
    gc.collect()
    gc.freeze()
    try:
        for _ in range(a.repeat):
            py.reset()
            eng.reset()
            for vx, vy, r, dd in calls:
                m = VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r)
                t0 = time.perf_counter()
                cp = py.step(m, dd)
                t1 = time.perf_counter()
                cc = eng.step(m, dd)
                t2 = time.perf_counter()
                w_py.append(t1 - t0)
                w_c.append(t2 - t1)
                o_py.append(cp.solve_time)
                o_c.append(cc.solve_time)
                worst = max(worst, abs(cc.delta - cp.delta))
                st_py[cp.reason or cp.status] += 1
                st_c[cc.reason or cc.status] += 1
    finally:
        gc.unfreeze()
        GCMPC.solve = real  # type: ignore[method-assign]
    lib = [r[0] for r in rec]
    own = [r[1] for r in rec if math.isfinite(r[1])]
    own_med = float(np.median(own)) * 1e6
    clk = py.settings.deadline_clock
    print(f"side by side: gcmpc (Python, {C_SETTINGS}) and gcmpc-c (compiled C, "
          f"{eng.library.path.name} of data {eng.library.data_sha256[:12]}), interleaved step "
          f"by step: {len(calls)} steps x {a.repeat} replays of the {a.duration:g} s slalom; "
          f"deadline {py.settings.deadline} s on the {clk} clock")
    print(f"  {'':44s} {'median':>8s} {'p99':>8s} {'max':>9s}  [us]   median / DAQP's own")
    rows = [("gcmpc step, wall", w_py), (f"gcmpc step, own ({clk} clock)", o_py),
            ("gcmpc QP solve (library)", lib), ("DAQP's own solve (reported by DAQP)", own),
            ("gcmpc-c step, wall (ctypes + command)", w_c),
            (f"gcmpc-c step, inside C ({clk} clock)", o_c)]
    for label, x in rows:
        med, p99, mx = _pct(x)
        print(f"  {label:44s} {med:8.1f} {p99:8.1f} {mx:9.1f}        {med / own_med:6.1f}x")
    mp, mc = _pct(w_py)[0], _pct(w_c)[0]
    print(f"  gcmpc / gcmpc-c (wall median): {mp / mc:.1f}x; max |delta_c - delta_py| "
          f"{worst:.3g} rad")
    print(f"  statuses / reasons: gcmpc {dict(st_py)}, gcmpc-c {dict(st_c)}")
    print("  targets (issue #12): step median <= 80, p99 <= 200, max <= 1000 us; QP solve "
          "median <= 3x DAQP's own (gcmpc-c: its whole step inside C bounds its QP solve)")
    if a.random:
        _random_side_by_side(py, eng, a.random, a.states, a.passes)
    eng.close()
    return 0


def _record_sine(ctl: Any, a: argparse.Namespace) -> list[tuple[float, float, float, float]]:
    """The inputs (vx, vy, r, road-wheel request) of ``ctl``'s closed loop on the ``--amp``
    sine over ``--duration``, the tire at its corner scales: the steps the replays feed."""
    amp = math.radians(a.amp)
    with recorded_inputs(ctl) as calls:
        run_closed_loop(ctl, lambda t: amp * math.sin(math.pi * t), a.duration, 10.0,
                        ax_cmd=lambda t: 1.0, scales=CORNER)
    return calls


def _kernel(a: argparse.Namespace) -> int:
    """``--kernel``: the Python controller (the C twin's settings, as ``--engine``) with three
    QP paths on the recorded slalom, in turns of one whole replay each (``--repeat`` rounds,
    each replay from a reset; a path's steps follow each other as in a run, so each runs in
    its own cache state, and the rounds spread the machine's load over the three): DAQP from
    the wheel (the default), DAQP of our C build (option ``library``), and that build with
    the option ``kernel``. Per path the step, the QP solve and DAQP's own
    reported time (median / p99 / max) and the QP solve's median over that path's DAQP's own;
    the largest command difference and the statuses."""
    from fmu_build.controller.daqp_c import daqp_model_library
    from fmu_build.controller.export import C_SETTINGS
    from gcmpc_fmu.controller import VehicleMeasurement
    from gcmpc_fmu.controllers import make_controller
    from gcmpc_fmu.das import _default_solver_options

    kw = dict(backend=a.backend, deadline_clock=a.clock, **C_SETTINGS)
    lib = str(daqp_model_library())
    so_lib = _default_solver_options()
    so_lib["daqp"]["library"] = lib
    so_kern = kernel_solver_options()
    paths = {"wheel": make_controller("gcmpc", **kw),
             "C build": make_controller("gcmpc", **kw, solver_options=so_lib),
             "C build + kernel": make_controller("gcmpc", **kw, solver_options=so_kern)}
    for c in paths.values():
        c.prepare()
    rec_ctl = paths["wheel"]
    calls = _record_sine(rec_ctl, a)
    cur = ["wheel"]
    solves: dict[str, list[tuple[float, float]]] = {k: [] for k in paths}
    real = GCMPC.solve

    def solve(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        sol = real(self, *args, **kwargs)
        solves[cur[0]].append((sol.solve_time, sol.solver_time))
        return sol

    walls: dict[str, list[float]] = {k: [] for k in paths}
    owns: dict[str, list[float]] = {k: [] for k in paths}
    status: dict[str, Counter] = {k: Counter() for k in paths}
    worst = 0.0
    GCMPC.solve = solve  # type: ignore[method-assign]
    gc.collect()
    gc.freeze()
    meas = [VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r) for vx, vy, r, _ in calls]
    try:
        for _ in range(a.repeat):
            deltas = {}
            for name, c in paths.items():  # one whole replay per path, in turn
                cur[0] = name
                c.reset()
                wall, own, cnt, d = walls[name], owns[name], status[name], []
                for m, (_, _, _, dd) in zip(meas, calls, strict=True):
                    t0 = time.perf_counter()
                    cmd = c.step(m, dd)
                    wall.append(time.perf_counter() - t0)
                    own.append(cmd.solve_time)
                    cnt[cmd.reason or cmd.status] += 1
                    d.append(cmd.delta)
                deltas[name] = np.array(d)
            worst = max(worst, float(np.max(np.abs(deltas["C build + kernel"]
                                                   - deltas["C build"]))))
    finally:
        gc.unfreeze()
        GCMPC.solve = real  # type: ignore[method-assign]
    clk = rec_ctl.settings.deadline_clock
    print(f"QP paths of the Python controller ({C_SETTINGS}), in turns of one replay each: "
          f"{len(calls)} steps x {a.repeat} rounds of the {a.duration:g} s slalom; deadline "
          f"{rec_ctl.settings.deadline} s on the {clk} clock; C build {Path(lib).name} "
          f"({Path(lib).parent.name})")
    print(f"  {'':40s} {'median':>8s} {'p99':>8s} {'max':>9s}  [us]")
    for name in paths:
        qp = [s[0] for s in solves[name]]
        own = [s[1] for s in solves[name] if math.isfinite(s[1])]
        own_med = _pct(own)[0]
        for label, x in ((f"{name}: step, wall", walls[name]),
                         (f"{name}: step, own ({clk} clock)", owns[name]),
                         (f"{name}: QP solve (library)", qp),
                         (f"{name}: DAQP's own solve", own)):
            med, p99, mx = _pct(x)
            print(f"  {label:40s} {med:8.1f} {p99:8.1f} {mx:9.1f}")
        print(f"  {name}: QP solve median / its DAQP's own median: "
              f"{_pct(qp)[0] / own_med:.2f}x ({len(qp)} solves)")
    print(f"  max |delta(kernel) - delta(C build)| {worst:.3g} rad; statuses / reasons: "
          + "; ".join(f"{k} {dict(v)}" for k, v in status.items()))
    print("  target (issue #12): QP solve median <= 3x DAQP's own")
    return 0


STATE_KINDS = ("random", "jumps")  # --states


def random_states(n: int, st: Any, kind: str = "random", seed: int = 12
                  ) -> list[tuple[float, float, float, float]]:
    """``n`` in-range inputs (vx, vy, r, delta_driver) of the accepted ranges of ``st``
    (:class:`DasSettings`), a new state every step: "random" uniform over the ranges (vx >= 0;
    the draws of the earlier ``--random`` runs, seed 12), "jumps" every other one a corner of
    the accepted box (|vx|, |vy|, |r|, |delta| at their limits, signs random), so that each
    step jumps between an extreme and a random state."""
    if kind not in STATE_KINDS:
        raise ValueError(f"states must be one of {STATE_KINDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    lim = (st.max_abs_vx, st.max_abs_vy, st.max_abs_r, st.max_abs_delta)
    out = []
    for k in range(n):
        if kind == "jumps" and k % 2 == 0:
            x = [float(rng.choice([-1.0, 1.0])) * m for m in lim]
        else:
            x = [rng.uniform(-m, m) for m in lim]
        x[0] = abs(x[0])
        out.append((x[0], x[1], x[2], x[3]))
    return out


def _deadline_line(own: list[float], deadline: float | None) -> str:
    """The worst step against the deadline and the steps over it."""
    if not deadline:
        return "no deadline"
    worst = max(own)
    over = sum(t > deadline for t in own)
    return (f"worst {1e3 * worst:.3f} ms of the {1e3 * deadline:g} ms deadline "
            f"({1e3 * (deadline - worst):+.3f} ms to spare), over the deadline {over}")


def _random_side_by_side(py, eng, n: int, kind: str = "random",  # type: ignore[no-untyped-def]
                         passes: int = 1) -> None:
    """Both controllers on the same in-range states (:func:`random_states`, seed 12),
    interleaved: wall and own-clock step times, steps over the deadline, reasons, and the
    set-ups done inside the steps (Python: ``setups_in_step``; C: DAQP workspaces). With
    ``passes`` > 1 the states run again from a reset, and each state's least time over the
    passes is what the input itself costs (the rest is the machine's load)."""
    from gcmpc_fmu.controller import VehicleMeasurement

    st = py.settings
    py.prepare()
    eng.prepare()
    py.reset()
    eng.reset()
    c_setups = eng._c.workspace_setups
    out = {"gcmpc": ([], [], Counter()), "gcmpc-c": ([], [], Counter())}
    states = random_states(n, st, kind)
    py_setups = 0  # setups_in_step over every pass (a reset zeroes the controller's count)
    for _ in range(passes):
        py_setups += py.setups_in_step
        py.reset()
        eng.reset()
        for x in states:
            m = VehicleMeasurement(0.0, x[0], x[1], x[2])
            for name, ctl in (("gcmpc", py), ("gcmpc-c", eng)):
                wall, own, reasons = out[name]
                t0 = time.perf_counter()
                cmd = ctl.step(m, x[3])
                wall.append(time.perf_counter() - t0)
                own.append(cmd.solve_time)
                reasons[cmd.reason or cmd.status] += 1
    print(f"  {n} in-range states '{kind}' (seed 12) x {passes} passes, interleaved; deadline "
          f"{st.deadline} s on the {st.deadline_clock} clock:")
    for name, (wall, own, reasons) in out.items():
        print(f"    {name:8s} wall {_stats(wall)}; own {_stats(own)}")
        print(f"    {'':8s} every step: {_deadline_line(own, st.deadline)}")
        if passes > 1:
            least = np.min(np.reshape(own, (passes, n)), axis=0).tolist()
            print(f"    {'':8s} each state's least of {passes}: "
                  f"{_deadline_line(least, st.deadline)}")
        print(f"    {'':8s} {dict(reasons)}")
    print(f"    set up inside the steps (all passes): gcmpc {py_setups + py.setups_in_step} "
          f"designs and driver-model speeds, gcmpc-c "
          f"{eng._c.workspace_setups - c_setups} DAQP workspaces")


def _random_states(ctl: GCMPCController, n: int, stages: int = 0,
                   kind: str = "random", passes: int = 1) -> None:
    """``n`` in-range states (:func:`random_states`, seed 12); with ``stages`` the ``stages``
    slowest steps' solver stages (``GCMPC._solve_on`` per backend, the cold restart, a
    fallback computed by the deadline rule), each with its thread CPU time, and the rest of
    the step. Also DAQP's largest CPU time per iteration (its solve call's thread time over
    its iterations: its clock is read every 32 iterations, so 32 of them are what a solve can
    run past its time limit). ``passes``: as :func:`_random_side_by_side`."""
    from gcmpc_fmu.controller import VehicleMeasurement
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    st = ctl.settings
    ctl.prepare()
    ctl.reset()
    wall, own, reasons = [], [], Counter()
    log: list[tuple[str, float, str]] = []
    real = {k: getattr(GCMPC, k) for k in ("_solve_on", "_cold_restart", "fallback")}
    daqp_solve = DaqpBackend.solve
    per_it: list[tuple[float, int]] = []

    def daqp_timed(self: DaqpBackend) -> Any:
        c0 = time.thread_time()
        res = daqp_solve(self)
        per_it.append((time.thread_time() - c0, res.iterations))
        return res

    DaqpBackend.solve = daqp_timed  # type: ignore[method-assign]
    if stages:
        def timed(name: str, f: Any) -> Any:
            def g(self: GCMPC, *args: Any, **kw: Any) -> Any:
                c0 = time.thread_time()
                r = f(self, *args, **kw)
                what = ("screened" if r is None else
                        f"{r.path}:{r.status}/{r.reason}/it{r.iterations}")
                log.append((name, time.thread_time() - c0, what))
                return r
            return g
        for k, f in real.items():
            setattr(GCMPC, k, timed(k.strip("_"), f))
    slow: list[tuple[float, int, list[tuple[str, float, str]]]] = []
    states = random_states(n, st, kind)
    try:
        setups = 0  # setups_in_step over every pass (a reset zeroes the controller's count)
        for k, x in enumerate(states * passes):
            if k and k % n == 0:
                setups += ctl.setups_in_step
                ctl.reset()
            log.clear()
            t0 = time.perf_counter()
            cmd = ctl.step(VehicleMeasurement(0.0, x[0], x[1], x[2]), x[3])
            wall.append(time.perf_counter() - t0)
            own.append(cmd.solve_time)
            reasons[cmd.reason or cmd.status] += 1
            if stages:
                slow.append((cmd.solve_time, k % n, list(log)))
                slow = sorted(slow, reverse=True)[:stages]
    finally:
        for k, f in real.items():
            setattr(GCMPC, k, f)
        DaqpBackend.solve = daqp_solve  # type: ignore[method-assign]
    print(f"  {n} in-range states '{kind}' (seed 12) x {passes} passes, a new one every step:")
    print(f"    wall {_stats(wall)}")
    print(f"    {st.deadline_clock:4s} {_stats(own)}")
    print(f"    every step: {_deadline_line(own, st.deadline)}")
    if passes > 1:
        least = np.min(np.reshape(own, (passes, n)), axis=0).tolist()
        print(f"    each state's least of {passes}: {_deadline_line(least, st.deadline)}")
    print(f"    {dict(reasons)}; set up inside the steps (all passes): "
          f"{setups + ctl.setups_in_step} designs and driver-model speeds")
    its = [(t / i, t, i) for t, i in per_it if i > 0 and math.isfinite(t)]
    if its:
        w, t, i = max(its)
        print(f"    DAQP: {len(per_it)} solves, at most {max(i for _, _, i in its)} iterations; "
              f"largest CPU time per iteration {1e6 * w:.2f} us ({i} iterations in "
              f"{1e6 * t:.0f} us, the call's set-up included): 32 of them (its clock-check "
              f"interval) {32e3 * w:.3f} ms")
    for t, k, lg in slow:  # the cold restart's own solve is inside its stage: not summed
        inner = sum(c for name, c, _ in lg if name != "cold_restart")
        parts = ", ".join(f"{name} {1e3 * c:.3f} ms ({w})" for name, c, w in lg)
        print(f"    step {k}: {1e3 * t:.3f} ms: {parts}; rest {1e3 * (t - inner):.3f} ms")


# One harness for both sides of --compare: the same slalom (and random states), run in a
# subprocess on the source tree it is given (this checkout or a git revision's archive).
_HARNESS = r"""
import gc, json, math, sys, time
import numpy as np
from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.das import GCMPCController
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.vehicle import TireScales
amp, duration, n_random = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
ctl = GCMPCController(DesignSpec(), **json.loads(sys.argv[4]))  # DasSettings overrides
ctl.prepare()
wall, lib, own = [], [], []
real = GCMPC.solve
def solve(self, *a, **k):
    s = real(self, *a, **k)
    lib.append(s.solve_time)
    own.append(getattr(s, "solver_time", math.nan))
    return s
GCMPC.solve = solve
step = ctl.step
def timed(meas, dd):
    t0 = time.perf_counter()
    c = step(meas, dd)
    wall.append(time.perf_counter() - t0)
    return c
ctl.step = timed
corner = TireScales(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)
gc.collect()
gc.freeze()
with single_blas_thread():
    log = run_closed_loop(ctl, lambda t: math.radians(amp) * math.sin(math.pi * t), duration,
                          10.0, ax_cmd=lambda t: 1.0, scales=corner)
    r = np.abs(log.r) / np.array([c.r_max for c in log.commands])
    st = {}
    for c in log.commands:
        st[c.status] = st.get(c.status, 0) + 1
    out = {"wall": wall, "cpu": [c.solve_time for c in log.commands],
           "lib": lib[:], "own": own[:],
           "r_ratio": float(r.max()), "statuses": st,
           "alpha_r": float(np.degrees(np.abs(log.alpha_r).max()))}
    if n_random:  # (0: the slalom alone, e.g. on a revision without the input limits)
        ctl.reset()
        rng = np.random.default_rng(12)
        s = ctl.settings
        lim = (s.max_abs_vx, s.max_abs_vy, s.max_abs_r, s.max_abs_delta)
        rw, rc, reasons = [], [], {}
        for _ in range(n_random):
            x = [rng.uniform(-m, m) for m in lim]
            x[0] = abs(x[0])
            t0 = time.perf_counter()
            c = step(VehicleMeasurement(0.0, x[0], x[1], x[2]), x[3])
            rw.append(time.perf_counter() - t0)
            rc.append(c.solve_time)
            k = getattr(c, "reason", "") or c.status
            reasons[k] = reasons.get(k, 0) + 1
        out.update(random_wall=rw, random_cpu=rc, random_reasons=reasons,
                   deadline=s.deadline)
print(json.dumps(out))
"""


def _harness(src: Path, a: argparse.Namespace, n_random: int) -> dict | str:
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", _HARNESS, str(a.amp), str(a.duration),
                          str(n_random), json.dumps(_compare_settings(a))], cwd=src, env=env,
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        return out.stderr.strip()[-400:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _compare_settings(a: argparse.Namespace) -> dict:
    """The DasSettings overrides of both sides of --compare: none (the defaults), or with
    --c-settings the C twin's (``C_SETTINGS``: no backup, no terminal set; the Python
    controller of ``--engine``)."""
    if not a.c_settings:
        return {}
    from fmu_build.controller.export import C_SETTINGS
    return dict(C_SETTINGS)


def _pct(a_s) -> tuple[float, float, float]:
    a = np.asarray(a_s, dtype=float) * 1e6
    a = a[np.isfinite(a)]
    if not a.size:
        return (math.nan,) * 3
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def _merge(runs: list[dict]) -> dict:
    out: dict = {}
    for k in ("wall", "cpu", "lib", "own", "random_wall", "random_cpu"):
        out[k] = [v for r in runs for v in r.get(k, ())]  # random states: first round only
    for k in ("r_ratio", "alpha_r", "statuses", "random_reasons", "deadline"):
        out[k] = next((r[k] for r in runs if k in r), None)
    return out


def _extract(root: Path, rev: str, dest: Path, label: str) -> bool:
    """The controller's sources (``gcmpc_fmu``, ``can_dbc``) of git revision ``rev`` of the
    checkout ``root`` unpacked into ``dest``; False (and why, printed) when git cannot."""
    arch = subprocess.run(["git", "-C", str(root), "archive", rev, "gcmpc_fmu", "can_dbc"],
                          capture_output=True, check=False)
    if arch.returncode != 0:
        print(f"{label} {rev}: {arch.stderr.decode().strip()}")
        return False
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
    return True


def _compare(a: argparse.Namespace) -> None:
    """This checkout against revision ``a.compare``, interleaved: ``a.rounds`` alternating runs
    of the same harness on each tree (a loaded machine affects both alike), figures pooled."""
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory() as tmp:
        if not _extract(root, a.compare, Path(tmp), "compare"):
            return
        sides: dict[str, list[dict]] = {"before": [], "after": []}
        for k in range(a.rounds):
            for side, src in (("before", Path(tmp)), ("after", root)):
                res = _harness(src, a, a.compare_random if k == 0 else 0)
                if isinstance(res, str):
                    print(f"{side} failed: {res}")
                    return
                sides[side].append(res)
    b, f = _merge(sides["before"]), _merge(sides["after"])
    print(f"side by side: before = {a.compare}, after = this checkout; {a.rounds} interleaved "
          f"rounds of the {a.duration:g} s slalom each (gcmpc, "
          f"{_compare_settings(a) or 'defaults'}, Python plant)")
    print(f"  {'path':34s} {'before median / p99 / max':>28s}   {'after median / p99 / max':>28s}"
          f"   after/before (median)")
    own_b, own_f = _pct(b["own"])[0], _pct(f["own"])[0]
    rows = [("DAS step, wall [us]", "wall"), ("DAS step, own clock [us]", "cpu"),
            ("QP solve (library) [us]", "lib"), ("solver's own (DAQP) [us]", "own")]
    if b["random_cpu"]:
        rows += [(f"{len(b['random_cpu'])} random states, wall [us]", "random_wall"),
                 (f"{len(b['random_cpu'])} random states, own clock [us]", "random_cpu")]
    for label, key in rows:
        pb, pf = _pct(b[key]), _pct(f[key])
        if key.startswith("random") and not f[key]:
            continue
        print(f"  {label:34s} {pb[0]:8.1f} / {pb[1]:8.1f} / {pb[2]:8.1f}   "
              f"{pf[0]:8.1f} / {pf[1]:8.1f} / {pf[2]:8.1f}   {pf[0] / pb[0]:6.2f}x")
    for label, key in (("DAS step / DAQP's own", "wall"), ("QP solve / DAQP's own", "lib")):
        print(f"  {label:34s} ratio of medians: before {_pct(b[key])[0] / own_b:5.1f}x, "
              f"after {_pct(f[key])[0] / own_f:5.1f}x")
    for side, r in (("before", b), ("after", f)):
        print(f"  {side}: max |r|/r_max {r['r_ratio']:.3f}, max |alpha_r| {r['alpha_r']:.2f} deg,"
              f" statuses {r['statuses']}"
              + (f"; random: {r['random_reasons']}, over the deadline "
                 f"{sum(t > r['deadline'] for t in r['random_cpu'])} (own clock)"
                 if r["random_cpu"] and r["deadline"] else ""))


# One side of --compare --replay: a controller (DasSettings overrides in argv[1]) that steps on
# the inputs it reads, one line each ("vx vy r delta_driver", "reset", "end"), and answers each
# step with its times [s]: the wall clock around step, the controller's own time, the library's
# QP solves of the step (Solution.solve_time, summed) and the solver's own (summed; NaN if none),
# and the command's repr (both sides' commands are compared).
_REPLAY = r"""
import gc, json, math, sys, time
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.das import GCMPCController
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread
ctl = GCMPCController(DesignSpec(), **json.loads(sys.argv[1]))
ctl.prepare()
acc = [0.0, 0.0]
real = GCMPC.solve
def solve(self, *a, **k):
    s = real(self, *a, **k)
    acc[0] += s.solve_time
    acc[1] += getattr(s, "solver_time", math.nan)
    return s
GCMPC.solve = solve
pc, out = time.perf_counter, sys.stdout
gc.collect()
gc.freeze()
with single_blas_thread():
    print("ready", flush=True)
    for line in sys.stdin:
        if line.startswith("end"):
            break
        if line.startswith("reset"):
            ctl.reset()
            print("ok", flush=True)
            continue
        vx, vy, r, dd = map(float, line.split())
        m = VehicleMeasurement(0.0, vx, vy, r)
        acc[0] = acc[1] = 0.0
        t0 = pc()
        c = ctl.step(m, dd)
        t1 = pc()
        key = repr((c.delta, c.Fyf_des, c.status, c.reason, c.slack, c.cost_bound))
        out.write(f"{t1 - t0!r} {c.solve_time!r} {acc[0]!r} {acc[1]!r} {key}\n")
        out.flush()
"""


_REPLAY_BLOCK = 50  # --replay: steps a side runs in a row before the other side's turn


def _compare_replay(a: argparse.Namespace) -> None:
    """This checkout against revision ``a.compare``, step by step: the slalom's inputs recorded
    once (this checkout's controller, the settings of both sides), then replayed ``a.rounds``
    times into one process per side, the two sides taking turns of ``_REPLAY_BLOCK`` steps
    (~4 ms; the order alternating every turn), so that a burst of load falls on the steps of
    both (turns of one step would pair the load too, but every step would start after a
    wake-up, its caches cold: ~30 % slower than a run's steps); per side median / p99 /
    max of the step (wall and own clock) and of the QP solve, the solver's own, the ratios,
    each step's least over the rounds (the input's own cost), and the steps whose commands
    differ (none unless a time limit or the deadline cut a solve on one side only)."""

    settings = _compare_settings(a)
    root = Path(__file__).resolve().parents[2]
    ctl = GCMPCController(DesignSpec(), **settings)
    ctl.prepare()
    amp = math.radians(a.amp)
    with single_blas_thread(), recorded_inputs(ctl) as calls:
        run_closed_loop(ctl, lambda t: amp * math.sin(math.pi * t), a.duration, 10.0,
                        ax_cmd=lambda t: 1.0, scales=CORNER)
    with tempfile.TemporaryDirectory() as tmp:
        if not _extract(root, a.compare, Path(tmp), "compare"):
            return
        procs = {}
        for side, src in (("before", Path(tmp)), ("after", root)):
            env = dict(os.environ, PYTHONPATH=str(src))
            procs[side] = subprocess.Popen(
                [sys.executable, "-c", _REPLAY, json.dumps(settings)], cwd=src, env=env,
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        res: dict[str, list[list[float]]] = {"before": [], "after": []}
        differ = 0
        try:
            for side, pr in procs.items():
                assert pr.stdout is not None
                if pr.stdout.readline().strip() != "ready":
                    print(f"{side} failed to start")
                    return
            for k in range(a.rounds):
                for pr in procs.values():
                    assert pr.stdin is not None and pr.stdout is not None
                    pr.stdin.write("reset\n")
                    pr.stdout.readline()
                for j in range(0, len(calls), _REPLAY_BLOCK):
                    block = "".join(f"{c[0]!r} {c[1]!r} {c[2]!r} {c[3]!r}\n"
                                    for c in calls[j:j + _REPLAY_BLOCK])
                    nb = min(_REPLAY_BLOCK, len(calls) - j)
                    even = (j // _REPLAY_BLOCK + k) % 2 == 0
                    keys: dict[str, list[str]] = {}
                    for side in ("before", "after") if even else ("after", "before"):
                        pr = procs[side]
                        assert pr.stdin is not None and pr.stdout is not None
                        pr.stdin.write(block)
                        pr.stdin.flush()
                        keys[side] = []
                        for _ in range(nb):
                            f = pr.stdout.readline().split(" ", 4)
                            res[side].append([float(x) for x in f[:4]])
                            keys[side].append(f[4])
                    differ += sum(x != y for x, y in zip(keys["before"], keys["after"],
                                                         strict=True))
        finally:
            for pr in procs.values():
                if pr.stdin is not None and pr.poll() is None:
                    pr.stdin.write("end\n")
                    pr.stdin.close()
                pr.wait(timeout=60)
    n = len(calls)
    print(f"step by step: before = {a.compare}, after = this checkout; the {a.duration:g} s "
          f"slalom's {n} inputs (recorded once) replayed {a.rounds} times into one process per "
          f"side, in turns of {_REPLAY_BLOCK} steps ({settings or 'defaults'}); commands "
          f"differing in {differ} steps")
    print(f"  {'path':34s} {'before median / p99 / max':>28s}   {'after median / p99 / max':>28s}"
          f"   after/before (median, p99)")
    arr = {s: np.array(v) for s, v in res.items()}
    rows = [("DAS step, wall [us]", 0), ("DAS step, own clock [us]", 1),
            ("QP solve (library) [us]", 2), ("solver's own (DAQP) [us]", 3)]
    for label, col in rows:
        pb, pf = _pct(arr["before"][:, col]), _pct(arr["after"][:, col])
        print(f"  {label:34s} {pb[0]:8.1f} / {pb[1]:8.1f} / {pb[2]:8.1f}   "
              f"{pf[0]:8.1f} / {pf[1]:8.1f} / {pf[2]:8.1f}   "
              f"{pf[0] / pb[0]:6.3f}x {pf[1] / pb[1]:6.3f}x")
    for label, col in (("DAS step, wall, least of rounds", 0),
                       ("DAS step, own, least of rounds", 1)):
        lb = np.min(arr["before"][:, col].reshape(a.rounds, n), axis=0)
        lf = np.min(arr["after"][:, col].reshape(a.rounds, n), axis=0)
        pb, pf = _pct(lb), _pct(lf)
        print(f"  {label:34s} {pb[0]:8.1f} / {pb[1]:8.1f} / {pb[2]:8.1f}   "
              f"{pf[0]:8.1f} / {pf[1]:8.1f} / {pf[2]:8.1f}   "
              f"{pf[0] / pb[0]:6.3f}x {pf[1] / pb[1]:6.3f}x")
    own_b, own_f = _pct(arr["before"][:, 3])[0], _pct(arr["after"][:, 3])[0]
    for label, col in (("DAS step / DAQP's own", 0), ("QP solve / DAQP's own", 2)):
        print(f"  {label:34s} ratio of medians: before "
              f"{_pct(arr['before'][:, col])[0] / own_b:5.1f}x, after "
              f"{_pct(arr['after'][:, col])[0] / own_f:5.1f}x")


def _baseline(a: argparse.Namespace) -> None:
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory() as tmp:
        if not _extract(root, a.baseline, Path(tmp), "baseline"):
            return
        res = _harness(Path(tmp), a, 0)  # the slalom of the --compare harness, no random states
        if isinstance(res, str):
            print(f"baseline {a.baseline} failed: {res}")
            return
        print(f"baseline {a.baseline} gcmpc (its defaults):")
        print(f"  DAS step, wall        {_stats(res['wall'])}")
        print(f"  max |r|/r_max {res['r_ratio']:.3f}, max |alpha_r| {res['alpha_r']:.2f} deg, "
              f"statuses {res['statuses']}")
