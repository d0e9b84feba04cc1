"""GCMPC solve-time benchmark: median / p99 / max microseconds per ``solve`` for each backend,
next to the backend solver's own reported time (the ratio is the library's overhead).

System: the 6-state, 1-input augmented vehicle model (vx = 20 m/s, horizon 15, Ts = 0.02 s,
envelope constraints, soft, du penalty), from a sequence of states along a sinusoidal manoeuvre.
Also times cvxpy building and solving the same SOCP each step (the reference, not the loop).
Options: ``--solves N`` (default 400), ``--cvxpy N`` (default 20, 0 to skip).
"""

from __future__ import annotations

import argparse
import time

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


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.perf gcmpc")
    ap.add_argument("--solves", type=int, default=400)
    ap.add_argument("--cvxpy", type=int, default=20)
    args = ap.parse_args(argv)
    from gcmpc_fmu.gcmpc import GCMPC, available_backends
    from gcmpc_fmu.threads import single_blas_thread

    mpc, o, t_design = _problem()
    d = mpc.design
    print(f"system: vehicle 6 states, 1 input, N={d.N}; rows kept {mpc.cd.nrows}, "
          f"bounds {mpc.cd.nt}; eps={d.eps:.4g} ({d.eps_how}), theta={d.theta:.2f}")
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
