"""GCMPC solve-time benchmark: median / p99 / max microseconds per ``solve`` for each backend,
next to the backend solver's own reported time (the ratio is the library's overhead).

System: the 6-state, 1-input augmented vehicle model (vx = 20 m/s, horizon 15, Ts = 0.02 s,
envelope constraints, soft, du penalty), from a sequence of states along a sinusoidal manoeuvre.
Also times cvxpy building and solving the same SOCP each step (the reference, not the loop).
Options: ``--solves N`` (default 400), ``--cvxpy N`` (default 20, 0 to skip), ``--compare REV``
(the DAQP path of this checkout and of git revision REV through one harness, in interleaved
subprocesses, ``--rounds`` each: median / p99 / max wall and thread-CPU time per solve and the
ratio to DAQP's own reported time, before and after side by side).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _problem():
    from gcmpc_fmu.afi import augmented_system
    from gcmpc_fmu.envelope import envelope_constraints, tracking_cost
    from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
    from gcmpc_fmu.uncertain_tire import axle_envelopes
    from gcmpc_fmu.vehicle import VehicleParams

    p = VehicleParams()
    front, rear = axle_envelopes(p)
    vx = 20.0
    aug = augmented_system(p, front, rear, vx, 0.0)
    con = envelope_constraints(p, front, rear, vx)
    cost = tracking_cost()
    sysm = UncertainSystem(aug.F, aug.G, aug.H, aug.Ex, aug.Eu)
    t0 = time.perf_counter()
    mpc = GCMPC(sysm, cost.Q, cost.R, horizon=15, Mx=con.Mx, Mu=con.Mu, o=con.o_at(vx),
                soft=True, du_weight=float(cost.du_weight[0, 0]))
    t_design = time.perf_counter() - t0
    return mpc, con.o_at(vx), t_design


def _states(k: int) -> np.ndarray:
    t = 0.02 * np.arange(k)
    a = np.sin(2 * np.pi * 0.5 * t)
    return np.stack([0.3 * a, 0.25 * a, 0.04 * a, 0.28 * np.sin(2 * np.pi * 0.5 * t - 0.2),
                     0.24 * np.sin(2 * np.pi * 0.5 * t - 0.1), np.ones_like(t)], axis=1)


def _stats(ts) -> tuple[float, float, float]:
    """(median, p99, max) in microseconds of times in seconds."""
    a = np.asarray(ts, dtype=float) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def _line(label: str, ts, own=None, extra: str = "") -> str:
    med, p99, mx = _stats(ts)
    out = f"{label:30s} median {med:8.1f}  p99 {p99:8.1f}  max {mx:8.1f} us"
    if own is not None and np.all(np.isfinite(own)):
        om, op, ox = _stats(own)
        out += (f" | solver's own {om:6.1f} / {op:6.1f} / {ox:6.1f} us, "
                f"ratio median {med / om:5.1f}x")
    return out + extra


def _cvxpy_times(mpc, xs, o) -> list[float]:
    import cvxpy as cp

    d = mpc.design
    s = d.system
    out = []
    for x0 in xs:
        t0 = time.perf_counter()
        N, m = d.N, s.m
        v = cp.Variable((N, m))
        phi = cp.Variable(N)
        sl = cp.Variable((N, d.Mx.shape[0]), nonneg=True)
        z = [x0]
        for k in range(N):
            z.append((s.F - s.G @ d.K[k]) @ z[k] + s.G @ v[k])
        cons = [phi[k] >= cp.norm((s.Ex - s.Eu @ d.K[k]) @ z[k] + s.Eu @ v[k], 2)
                for k in range(N)]
        for k in range(1, N):
            lhs = ((d.Mx - d.Mu @ d.K[k]) @ z[k] + d.Mu @ v[k] + d.margins.coef[k] @ phi)
            cons.append(lhs <= o + sl[k])
        cons.append(d.Mu[4:] @ (-d.K[0] @ x0 + v[0]) <= o[4:] + sl[0, 4:])
        obj = sum(cp.quad_form(v[k], d.Rbar[k]) for k in range(N)) + 1e5 * cp.sum(sl)
        cp.Problem(cp.Minimize(obj), cons).solve(solver=cp.CLARABEL)
        out.append(time.perf_counter() - t0)
    return out


# the DAQP path, timed per solve (wall, thread CPU, DAQP's own), on whichever gcmpc_fmu the
# subprocess imports (PYTHONPATH: this checkout or a revision's archive)
_HARNESS = r"""
import json, sys, time
import numpy as np
from testbench.perf.gcmpc import _problem, _states
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.threads import single_blas_thread
mpc, o, _ = _problem()
m = GCMPC.from_design(mpc.design, soft=True, du_weight=mpc.du_weight, backend="daqp")
xs = _states(int(sys.argv[1]))
m.solve(xs[0], o=o, u_prev=np.zeros(1))
m.reset()
wall, cpu, own, u = [], [], [], np.zeros(1)
with single_blas_thread():
    for x in xs:
        c0 = time.thread_time()
        sol = m.solve(x, o=o, u_prev=u, du_max=0.2)
        cpu.append(time.thread_time() - c0)
        wall.append(sol.solve_time)
        own.append(getattr(sol, "solver_time", float("nan")))
        u = sol.u
print(json.dumps({"wall": wall, "cpu": cpu, "own": own}))
"""


def _compare(rev: str, solves: int, rounds: int) -> int:
    root = Path(__file__).resolve().parents[2]
    res: dict[str, dict[str, list[float]]] = {"before": {}, "after": {}}
    with tempfile.TemporaryDirectory() as tmp:
        arch = subprocess.run(["git", "-C", str(root), "archive", rev, "gcmpc_fmu", "can_dbc"],
                              capture_output=True, check=False)
        if arch.returncode != 0:
            print(f"compare {rev}: {arch.stderr.decode().strip()}")
            return 1
        subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        for _ in range(rounds):
            for side, src in (("before", tmp), ("after", str(root))):
                env = dict(os.environ, PYTHONPATH=f"{src}{os.pathsep}{root}")
                out = subprocess.run([sys.executable, "-c", _HARNESS, str(solves)], cwd=src,
                                     env=env, capture_output=True, text=True, check=False)
                if out.returncode != 0:
                    print(f"{side} failed: {out.stderr.strip()[-400:]}")
                    return 1
                for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items():
                    res[side].setdefault(k, []).extend(v)
    print(f"DAQP path per solve, before = {rev}, after = this checkout, {rounds} interleaved "
          f"rounds of {solves} solves each (median / p99 / max us)")
    for key, label in (("wall", "library solve, wall"), ("cpu", "library solve, thread CPU"),
                       ("own", "DAQP's own")):
        b, a = _stats(res["before"][key]), _stats(res["after"][key])
        print(f"  {label:26s} before {b[0]:7.1f} / {b[1]:8.1f} / {b[2]:8.1f}   after "
              f"{a[0]:7.1f} / {a[1]:8.1f} / {a[2]:8.1f}   after/before {a[0] / b[0]:5.2f}x")
    for key in ("wall", "cpu"):
        rb = _stats(res["before"][key])[0] / _stats(res["before"]["own"])[0]
        ra = _stats(res["after"][key])[0] / _stats(res["after"]["own"])[0]
        print(f"  ratio of medians to DAQP's own ({key}): before {rb:5.1f}x, after {ra:5.1f}x")
    return 0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf gcmpc")
    ap.add_argument("--solves", type=int, default=400)
    ap.add_argument("--cvxpy", type=int, default=20)
    ap.add_argument("--compare", default="", help="git revision to compare the DAQP path with")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of --compare")
    args = ap.parse_args(argv)
    if args.compare:
        return _compare(args.compare, args.solves, args.rounds)
    from gcmpc_fmu.gcmpc import GCMPC, available_backends
    from gcmpc_fmu.threads import single_blas_thread

    mpc, o, t_design = _problem()
    d = mpc.design
    print(f"system: vehicle 6 states, 1 input, N={d.N}; rows kept {mpc.cd.nrows}, "
          f"bounds {mpc.cd.nt}; eps={d.eps:.4g} ({d.eps_how}), "
          f"{'Kt given' if getattr(d.margins, 'Kt', None) is not None else f'theta={d.theta:.2f}'}")
    print(f"design + online setup: {t_design * 1e3:.1f} ms")
    print("per solve from a sinusoidal state sequence (soft, du penalty, rate bound); "
          "median / p99 / max, and the backend solver's own reported time")
    xs = _states(args.solves)
    have = set(available_backends())
    variants = [("daqp (native soft rows)", "daqp", {}),
                ("daqp (explicit slack vars)", "daqp", {"daqp": {"native_soft": False}}),
                ("osqp (1-norm QP)", "osqp", {}),
                ("clarabel (exact SOCP)", "clarabel", {})]
    with single_blas_thread():
        for label, name, opts in variants:
            if name not in have:
                print(f"{label}: not installed")
                continue
            m = GCMPC.from_design(d, soft=True, du_weight=mpc.du_weight, backend=name,
                                  solver_options=opts)
            m.solve(xs[0], o=o, u_prev=np.zeros(1))  # the first solve sets the solver up
            m.reset()
            ts, own, statuses, u_prev = [], [], {}, np.zeros(1)
            n = len(xs) if name != "osqp" else min(len(xs), 100)
            for x in xs[:n]:
                sol = m.solve(x, o=o, u_prev=u_prev, du_max=0.2)
                ts.append(sol.solve_time)
                own.append(sol.solver_time)
                statuses[sol.status] = statuses.get(sol.status, 0) + 1
                u_prev = sol.u
            print(_line(label, ts, own, f"  over {n} solves {statuses}"))
            if name == "daqp" and not opts:  # the binding alone: update + solve, same data
                b = m.backend_of("daqp")
                raw = []
                for x in xs[:n]:
                    b.form.update(x, o, u_prev, np.array([0.2]))
                    b._b_rows[:] = b.form.b
                    t0 = time.perf_counter()
                    b.model.update(f=b.form.f, bupper=b.bup)
                    b.model.solve()
                    raw.append(time.perf_counter() - t0)
                print(_line("  daqp binding update+solve", raw))
    if args.cvxpy > 0:
        med, p99, mx = _stats(_cvxpy_times(mpc, xs[: args.cvxpy], o))
        print(f"{'cvxpy build + Clarabel':30s} median {med:8.1f}  p99 {p99:8.1f}  max "
              f"{mx:8.1f} us  over {args.cvxpy} solves")
    return 0
