"""GCMPC solve-time benchmark: median / p99 microseconds per ``solve`` for each path.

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


def _stats(ts: list[float]) -> tuple[float, float]:
    a = np.array(ts) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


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
    from gcmpc_fmu.gcmpc import GCMPC

    mpc, o, t_design = _problem()
    d = mpc.design
    print(f"system: vehicle 6 states, 1 input, N={d.N}; rows kept {mpc.cd.nrows}, "
          f"bounds {mpc.cd.nt}; eps={d.eps:.4g} ({d.eps_how}), theta={d.theta:.2f}")
    print(f"design + online setup: {t_design * 1e3:.1f} ms")
    xs = _states(args.solves)
    variants = [("socp (Clarabel, exact)", mpc, "socp")]
    for name in ("daqp", "osqp"):
        try:
            variants.append((f"qp ({name}, 1-norm)", GCMPC.from_design(
                d, soft=True, du_weight=mpc.du_weight, path="qp", qp_solver=name), "qp"))
        except ImportError:
            print(f"qp ({name}): not installed")
    for label, m, path in variants:
        m.solve(xs[0], path=path, u_prev=np.zeros(1))  # first solve builds the solver
        ts, statuses, u_prev = [], {}, np.zeros(1)
        n = len(xs) if "osqp" not in label else min(len(xs), 100)
        for x in xs[:n]:
            sol = m.solve(x, o=o, path=path, u_prev=u_prev)
            ts.append(sol.solve_time)
            statuses[sol.status] = statuses.get(sol.status, 0) + 1
            u_prev = sol.u
        med, p99 = _stats(ts)
        print(f"{label:28s} median {med:9.1f} us   p99 {p99:9.1f} us   over {n} solves  "
              f"{statuses}")
    if args.cvxpy > 0:
        med, p99 = _stats(_cvxpy_times(mpc, xs[: args.cvxpy], o))
        print(f"{'cvxpy build + Clarabel':28s} median {med:9.1f} us   p99 {p99:9.1f} us   "
              f"over {args.cvxpy} solves")
    return 0
