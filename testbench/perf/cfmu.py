"""Benchmark: the C controller's step (libgcmpc_das, the GCMPC_DAS FMU) side by side with the
Python controller, in the same process, interleaved step by step on the same inputs.

    python -m testbench.perf cfmu [-- --scenario slalom --repeat 3 --scenario-box]
    python -m testbench.perf cfmu -- --qp-norm polygon [--baseline-lib PATH --callgrind]

The inputs are those of a bench run of the Python controller the FMU is built from
(``make_controller("gcmpc", **C_SETTINGS)``: ``backup=None``, the C controller's solver path;
no compute budget) on the scenario's maneuver with the SingleTrack FMI 2 plant: the default
box's controller and FMU (``python -m fmu_build.controller``), or with ``--scenario-box`` the
scenario's box (its bench controller and ``python -m fmu_build.controller --scenario NAME``).
Then, ``repeat`` times over that sequence (each controller reset first), each step k is run by:
the Python controller (wall clock ``perf_counter`` and thread CPU time around ``step``), the C
library through ctypes (its own step time on the monotonic clock, measured inside C, and the
wall time of the ctypes call) and the FMI 2 FMU through fmpy (set inputs, doStep, get outputs).
Every controller sets its solver workspaces up before the timed steps (``prepare``: the C
library's ``gcmpc_das_prepare``, the FMU at instantiation, the Python controller's
``prepare(solvers=True)``), so no step is timed with a set-up; the count of DAQP set-ups during
the steps is printed (0). Then a separate C pass on the thread's CPU clock (the machine's load
does not stretch it; the primary figure on a loaded machine), with the steps sorted by kind:
the first solve of a design after a reset, a design switch (warm-started from the last design),
a step on the same design as the previous one; for each kind the C step time and the DAQP
iteration count (median / p99 / max). With ``--baseline-lib PATH`` (another build's
``libgcmpc_das.so`` over the same data, e.g. the previous commit's) its steps run interleaved
with this build's in that pass, step by step, on an instance that is not prepared: the
before / after of one run.
Prints median / p99 / max in microseconds and the Python / C ratios, and checks that the
commands agree (max |delta_C - delta_py|). Target (issue #19): C p99 <= 30 us.

With ``--callgrind`` (valgrind installed) the same inputs are replayed once (from a fresh,
prepared instance, no deadline: deterministic) through ``fmu_build/controller/tools/
replay_states.c`` linked to this build's ``libgcmpc_das.so`` (and to ``--baseline-lib``'s)
under ``valgrind --tool=callgrind --toggle-collect=gcmpc_das_step --dump-after=gcmpc_das_step``:
one instruction count per step, independent of the machine's load, split into DAQP's update
(``daqp_update_ldp``: the new bounds and, at a switch, the handed-over working set's
factorization), DAQP's solve (``daqp_solve``: the iterations) and the rest of the step, by kind
of step, with a least-squares fit instructions = a + b x iterations.
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import subprocess
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.threads import single_blas_thread
from testbench.input_recorder import recorded_inputs


def _stats(x: list[float]) -> tuple[float, float, float]:
    a = np.asarray(x) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def _kinds(designs: list[int], reps: int, n: int) -> list[str]:
    """The kind of each step of ``reps`` runs of ``n`` steps (a reset before each): "first"
    (the first solve of its design since the reset), "switch" (another design than the
    previous step's), "same"; "none" for a step without a design (pass-through, rejected)."""
    out = []
    for k in range(reps):
        seen: set[int] = set()
        last = -1
        for d in designs[k * n:(k + 1) * n]:
            out.append("none" if d < 0 else "first" if d not in seen else
                       "switch" if d != last else "same")
            if d >= 0:
                seen.add(d)
                last = d
    return out


def _by_kind(name: str, t: list[float], its: list[int], kinds: list[str]) -> None:
    print(f"{name}: by kind of step (share of steps; CPU time [us] and DAQP iterations, "
          f"median / p99 / max)")
    ta, ia = np.asarray(t) * 1e6, np.asarray(its)
    ka = np.asarray(kinds)
    for k in ("first", "switch", "same", "none"):
        m = ka == k
        if not m.any():
            continue
        tt, ii = ta[m], ia[m]
        print(f"  {k:7s} {m.mean() * 100:5.1f} %  time {np.median(tt):7.1f} "
              f"{np.percentile(tt, 99):7.1f} {tt.max():7.1f}   iterations {np.median(ii):5.0f} "
              f"{np.percentile(ii, 99):5.0f} {ii.max():5d}")
    tail = ta >= np.percentile(ta, 99)
    kinds_tail = {k: int(np.sum(tail & (ka == k))) for k in ("first", "switch", "same", "none")}
    print(f"  the slowest 1 % ({int(tail.sum())} steps): {kinds_tail}, iterations "
          f"{int(np.min(ia[tail]))}..{int(np.max(ia[tail]))}")
    for q in (50, 90, 95, 99):
        print(f"  iterations p{q}: {np.percentile(ia, q):.0f}", end="")
    print()


_CG_PARTS = ("daqp_update_ldp", "daqp_solve")
# DAQP's functions inside those (inclusive; not self-recursive on this path, pivot_tol 0)
_CG_DAQP = ("daqp_reactivate_constraints", "daqp_add_infeasible", "daqp_compute_Mu",
            "daqp_add_constraint", "daqp_remove_blocking", "daqp_compute_CSP",
            "daqp_compute_primal_and_fval", "daqp_remove_constraint")


def _callgrind_dump(path: Path) -> dict[str, int]:
    """One callgrind dump (one step): its total (``total``) and the inclusive instructions of
    the calls to each of ``_CG_PARTS`` and ``_CG_DAQP`` (but a function's calls to itself)."""
    names: dict[str, str] = {}
    out = dict.fromkeys(("total", *_CG_PARTS, *_CG_DAQP), 0)
    fn, cfn, pending = "", "", False
    for line in path.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            out["total"] = int(line.split()[1])
        elif line.startswith("cfn="):
            m = re.match(r"\((\d+)\)(?: (.*))?", line[4:].strip())
            if m and m.group(2):
                names[m.group(1)] = m.group(2)
            cfn = names.get(m.group(1), "") if m else line[4:].strip()
        elif line.startswith("fn="):
            m = re.match(r"\((\d+)\)(?: (.*))?", line[3:].strip())
            if m and m.group(2):
                names[m.group(1)] = m.group(2)
            fn = names.get(m.group(1), "") if m else line[3:].strip()
        elif line.startswith("calls="):
            pending = True
        elif pending:
            pending = False
            if cfn in out and cfn != fn:
                out[cfn] += int(line.split()[1])
    return out


def _callgrind_steps(lib: Path, calls: list[tuple[float, float, float, float]], tmp: Path,
                     tag: str) -> tuple[list[dict[str, int]], list[list[str]]]:
    """Per-step instruction counts of ``lib``'s ``gcmpc_das_step`` over ``calls`` (one pass,
    prepared, no deadline) and replay_states' line of each step (step, time, iterations,
    reason, status, design, delta)."""
    from fmu_build.build import compiler
    from fmu_build.controller.build import C_DIR, LIB_DIR

    work = tmp / tag
    work.mkdir()
    states = work / "states.txt"
    states.write_text("".join(" ".join(repr(float(v)) for v in c) + "\n" for c in calls))
    exe = work / "replay"
    subprocess.run([compiler(), "-O2", f"-I{LIB_DIR / 'include'}",
                    str(C_DIR.parent / "tools" / "replay_states.c"), str(lib.resolve()),
                    f"-Wl,-rpath,{lib.resolve().parent}", "-lm", "-o", str(exe)], check=True)
    run = subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=gcmpc_das_step",
                          "--dump-after=gcmpc_das_step", f"--callgrind-out-file={work / 'cg'}",
                          str(exe), str(states), "0"], capture_output=True, text=True, check=True)
    rows = [line.split() for line in run.stdout.splitlines()]
    dumps = sorted(work.glob("cg.*"), key=lambda p: int(p.suffix[1:]))
    steps = [_callgrind_dump(p) for p in dumps]
    if len(steps) != len(calls):
        raise SystemExit(f"callgrind: {len(steps)} dumps for {len(calls)} steps")
    return steps, rows


def _callgrind_report(name: str, steps: list[dict[str, int]], its: list[int],
                      designs: list[int]) -> None:
    tot = np.array([s["total"] for s in steps], dtype=float)
    upd = np.array([s["daqp_update_ldp"] for s in steps], dtype=float)
    sol = np.array([s["daqp_solve"] for s in steps], dtype=float)
    ia = np.asarray(its, dtype=float)
    kinds = np.asarray(_kinds(designs, 1, len(designs)))
    fit = np.linalg.lstsq(np.c_[np.ones_like(ia), ia], tot, rcond=None)[0]
    print(f"{name}: instructions per step (callgrind), {tot.sum() / 1e6:.2f} M in all; "
          f"fit {fit[0]:.0f} + {fit[1]:.0f} x iterations")
    print(f"  {'kind':7s} {'share':>6s} {'median':>9s} {'p99':>9s} {'max':>9s}   median of: "
          f"{'update':>8s} {'solve':>8s} {'rest':>8s}  iterations")
    for k in ("all", "first", "switch", "same"):
        m = np.ones(len(tot), bool) if k == "all" else kinds == k
        if not m.any():
            continue
        t = tot[m]
        print(f"  {k:7s} {m.mean() * 100:5.1f}% {np.median(t):9.0f} {np.percentile(t, 99):9.0f} "
              f"{t.max():9.0f}   {'':10s} {np.median(upd[m]):8.0f} {np.median(sol[m]):8.0f} "
              f"{np.median((tot - upd - sol)[m]):8.0f}  {np.median(ia[m]):.0f}")
    slow = tot >= np.percentile(tot, 90)
    share = {k: sum(s[k] for s, w in zip(steps, slow, strict=True) if w) / tot[slow].sum()
             for k in (*_CG_PARTS, *_CG_DAQP)}
    share["rest"] = 1.0 - share["daqp_update_ldp"] - share["daqp_solve"]
    print(f"  the slowest 10 % ({int(slow.sum())} steps), share of their instructions: "
          + ", ".join(f"{k.removeprefix('daqp_')} {v:.3f}" for k, v in share.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf cfmu")
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario-box", action="store_true",
                    help="the scenario's box (its bench controller and FMU), not the default")
    ap.add_argument("--qp-norm", choices=("1-norm", "polygon"), default="1-norm",
                    help="GCMPCSettings.qp_norm of the default box's controller (polygon: its "
                         "library built into build/libgcmpc_das-polygon)")
    ap.add_argument("--baseline-lib", type=Path, default=None,
                    help="another build's libgcmpc_das.so (same data), interleaved, unprepared")
    ap.add_argument("--callgrind", action="store_true",
                    help="per-step instruction counts under callgrind (this build, the baseline)")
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
        elif args.qp_norm == "polygon":
            def twin() -> Any:
                return make_controller("gcmpc", deadline=None, **C_SETTINGS, qp_norm="polygon")

            cb = build_controller(REPO_ROOT / "build" / "fmus-polygon",
                                  REPO_ROOT / "build" / "libgcmpc_das-polygon", controller=twin())
        else:
            cb = build_controller()

            def twin() -> Any:
                return make_controller("gcmpc", deadline=None, **C_SETTINGS)
        rec = twin()
        with TemporaryDirectory() as tmp, recorded_inputs(rec) as calls:
            run_scenario(setup, Path(tmp), controller=rec)
        py = twin()
        py.prepare(solvers=True)  # every design's DAQP model set up: no step sets one up
        c = CController(cb.shared_lib)
        c.prepare()
        setups0 = c.workspace_setups
        c.set_deadline(None, clock="wall")  # no budget; solve_time on the monotonic clock
        fmu = FmuController(cb.fmus["2"], deadline=None)  # prepares at instantiation
        t_py, t_py_cpu, t_c, t_c_call, t_fmu = [], [], [], [], []
        worst = 0.0
        for _ in range(args.repeat):
            py.reset()
            c.reset()
            fmu.reset()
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
                t_c_call.append(w2 - w1)
                t_fmu.append(w3 - w2)
                worst = max(worst, abs(o.delta - cmd.delta))
        fmu.close()
        c.set_deadline(None, clock="cpu")  # solve_time on the thread's CPU clock
        base = None
        if args.baseline_lib is not None:
            base = CController(args.baseline_lib)
            if base.data_sha256 != c.data_sha256:
                raise SystemExit(f"{args.baseline_lib}: other data than {cb.shared_lib}")
            base.set_deadline(None, clock="cpu")
        t_c_cpu, its, designs, t_b, its_b, designs_b = [], [], [], [], [], []
        worst_b = 0.0
        for _ in range(args.repeat):
            c.reset()
            if base is not None:
                base.reset()
            for vx, vy, r, dd in calls:
                o = c.step(vx, vy, r, dd)
                t_c_cpu.append(o.solve_time)
                its.append(o.iterations)
                designs.append(o.design)
                if base is not None:
                    delta = o.delta
                    ob = base.step(vx, vy, r, dd)
                    t_b.append(ob.solve_time)
                    its_b.append(ob.iterations)
                    designs_b.append(ob.design)
                    worst_b = max(worst_b, abs(ob.delta - delta))
        setups = c.workspace_setups - setups0
    n = len(t_py)
    rows = [("Python controller step, wall", t_py), ("Python controller step, CPU", t_py_cpu),
            ("C step (libgcmpc_das, inside C, monotonic)", t_c),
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
    if base is not None:
        name = "baseline C step, CPU clock (same pass)"
        print(f"{name:46s} " + " ".join(f"{v:9.1f}" for v in _stats(t_b)))
    print(f"DAQP workspaces set up during the timed steps: {setups} (prepared before)")
    _by_kind("C, CPU clock", t_c_cpu, its, _kinds(designs, args.repeat, len(calls)))
    if base is not None:
        print(f"baseline {args.baseline_lib} (not prepared; max |delta - delta_C| = "
              f"{worst_b:.3g} rad):")
        _by_kind("baseline C, CPU clock", t_b, its_b, _kinds(designs_b, args.repeat, len(calls)))
    pm, pp, _ = stats[rows[0][0]]
    cm, cp, _ = stats[rows[2][0]]
    _, cpu_p99, _ = stats[rows[3][0]]
    print(f"ratio Python wall / C: median {pm / cm:.1f}x, p99 {pp / cp:.1f}x; C p99 {cp:.1f} us "
          f"(monotonic), {cpu_p99:.1f} us (CPU clock) vs target 30 us: "
          f"{'met' if cpu_p99 <= 30 else 'not met'}")
    if args.callgrind:
        if shutil.which("valgrind") is None:
            raise SystemExit("--callgrind: valgrind not found")
        libs = [("this build", cb.shared_lib)]
        if args.baseline_lib is not None:
            libs.append((f"baseline {args.baseline_lib}", args.baseline_lib))
        with TemporaryDirectory() as tmp:
            res = [(n, *_callgrind_steps(lib, calls, Path(tmp), f"lib{i}"))
                   for i, (n, lib) in enumerate(libs)]
        for n, steps, rows in res:
            _callgrind_report(n, steps, [int(r[2]) for r in rows], [int(r[5]) for r in rows])
        if len(res) == 2:
            a, b = ([r[2:] for r in rows] for _, _, rows in res)
            print(f"iterations, reason, status, design and angle (17 digits) of the two builds "
                  f"identical on every step: {a == b}")
    return 0 if math.isfinite(worst) else 1


if __name__ == "__main__":
    raise SystemExit(main())
