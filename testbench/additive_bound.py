"""The additive bound the controller's model needs beyond the tire box, measured in closed loop.

    python -m testbench.additive_bound [--scenario slalom] [--seeds 10 11 12 13 14]
                                       [--variations uniform switching] [--plant FMU]

Runs the GCMPC (its defaults with the refined speed grid of a box with an additive channel,
``vx_refine`` = :data:`gcmpc_fmu.das.DEFAULT_VX_REFINE`, but the scenario's box WITHOUT the
additive channel) on the bundled
plant for each seed and tire variation ("switching": vertices held 0.1 s), records each step's
one-step model (:meth:`gcmpc_fmu.das.GCMPCController.one_step_model`) and the plant's measured
(vy, r) at the next step, and computes per step the smallest additive front-axle force t [N]
that, on top of the tire box, explains the residual:

    min t  s.t.  r = H d + W1 a,  |d_i| <= |(Ex x + Eu u)_i|,  |a_j| <= t,
    W1 = Ts diag(1/m, a/Iz) on the rows (vy, r)

(a box on the rows with the shape of a front-force error held over the step; an LP per step).
It prints the maximum and percentiles of t and the per-row bounds it gives, ``add_vy = t Ts / m``
[m/s] and ``add_r = t Ts a / Iz`` [rad/s] per step: the values for the scenario's ``[tires]
add_vy / add_r`` (``docs/guarantee.md``: sized on these seeds, checked on others). What the box
leaves is the model's structure error: the front force varying over the step around its
mid-step value, the speed within the design's speed cell, cos(delta), the tires varying within
the step.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from gcmpc_fmu.das import DEFAULT_VX_REFINE
from gcmpc_fmu.threads import single_blas_thread
from testbench.bundled_plant import default_plant
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

__all__ = ["additive_force_needed", "measure"]


def additive_force_needed(model: dict, x_next: np.ndarray, w1: np.ndarray) -> float:
    """min t with x_next - F x - G u = H d + diag(w1) a on the model's rows, |d_i| <= b_i,
    |a_j| <= t (``w1`` per row, per unit of t); 0 when the box alone explains it."""
    rows = list(model["rows"])
    F, G, H, Ex, Eu = (np.asarray(model[k]) for k in ("F", "G", "H", "Ex", "Eu"))
    x, u = np.asarray(model["x"]), np.asarray(model["u"])
    r = np.asarray(x_next, dtype=float) - (F @ x + G @ u)[rows]
    Hr = H[rows]
    b = np.abs(Ex @ x + Eu @ u)
    q, nr = Hr.shape[1], len(rows)
    # variables [d (q), a (nr), t]: min t, Hr d + diag(w1) a = r, |d| <= b, |a_j| <= t
    c = np.zeros(q + nr + 1)
    c[-1] = 1.0
    A_eq = np.hstack([Hr, np.diag(w1), np.zeros((nr, 1))])
    sc = np.linalg.norm(A_eq, axis=1)
    A_ub = np.vstack([np.hstack([np.zeros((nr, q)), np.eye(nr), -np.ones((nr, 1))]),
                      np.hstack([np.zeros((nr, q)), -np.eye(nr), -np.ones((nr, 1))])])
    bounds = [(-bi, bi) for bi in b] + [(None, None)] * nr + [(0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * nr), A_eq=A_eq / sc[:, None], b_eq=r / sc,
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"additive-bound LP failed: {res.message}")
    return float(res.x[-1])


def measure(scenario: str, seeds: list[int], variations: list[str], plant: Path,
            hold: float = 0.1) -> dict[str, object]:
    """Per (seed, variation) and overall: the steps, max and percentiles of t [N] and the per-row
    bounds (module docstring)."""
    base = load_scenario(scenario)
    base = dataclasses.replace(base, box=dataclasses.replace(base.box, add_vy=0.0, add_r=0.0))
    all_t: list[float] = []
    runs = []
    w1 = None
    for var in variations:
        sc = base if var == "uniform" else dataclasses.replace(base, tire_variation=var,
                                                               tire_hold=hold)
        for seed in seeds:
            # the model the additive channel is for: the refined speed grid (the "gcmpc"
            # default with an additive channel), mid-step front angle
            setup = build_setup(sc, plant, "gcmpc", seed=seed,
                                controller_settings={"vx_refine": DEFAULT_VX_REFINE})
            ctrl = make_controller_for(setup)
            p, Ts = ctrl.spec.params, ctrl.spec.Ts
            w1 = np.array([Ts / p.m, Ts * p.a / p.Iz])
            models: list[dict | None] = []
            original = ctrl.one_step_model

            def record(original=original, models=models):
                m = original()
                models.append(None if m is None else {k: (v.copy() if isinstance(v, np.ndarray)
                                                          else v) for k, v in m.items()})
                return m

            ctrl.one_step_model = record  # the master asks for it once per step
            with tempfile.TemporaryDirectory() as out:
                res = run_scenario(setup, Path(out), controller=ctrl)
                ts = np.genfromtxt(Path(out) / "timeseries.csv", delimiter=",", names=True,
                                   dtype=None, encoding="utf-8")
            if not res.ok:
                raise RuntimeError(f"run {scenario} seed {seed} {var}: {res.summary['error']}")
            ts_vy, ts_r = np.asarray(ts["vy"], float), np.asarray(ts["r"], float)
            t_run = []
            for k, m in enumerate(models):
                if m is None or k + 1 >= len(ts_vy):
                    continue
                t_run.append(additive_force_needed(m, np.array([ts_vy[k + 1], ts_r[k + 1]]), w1))
            t_arr = np.array(t_run)
            all_t += t_run
            runs.append({"seed": seed, "variation": var, "steps": int(t_arr.size),
                         "steps_needing": int(np.sum(t_arr > 1e-9)),
                         "max_N": float(t_arr.max()) if t_arr.size else 0.0})
    t_all = np.array(all_t)
    assert w1 is not None
    tmax = float(t_all.max()) if t_all.size else 0.0
    return {"runs": runs, "steps": int(t_all.size),
            "steps_needing": int(np.sum(t_all > 1e-9)), "max_N": tmax,
            "p99_N": float(np.percentile(t_all, 99)) if t_all.size else 0.0,
            "add_vy": tmax * float(w1[0]), "add_r": tmax * float(w1[1])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12, 13, 14])
    ap.add_argument("--variations", nargs="+", default=["uniform", "switching"])
    ap.add_argument("--plant", default=None, help="plant FMU (default: the bundled SingleTrack)")
    args = ap.parse_args(argv)
    plant = Path(args.plant) if args.plant else default_plant()
    with single_blas_thread():
        res = measure(args.scenario, args.seeds, args.variations, plant)
    for r in res["runs"]:  # type: ignore[union-attr]
        print(f"  {args.scenario} seed {r['seed']} {r['variation']}: {r['steps_needing']} of "
              f"{r['steps']} steps need an additive part, max {r['max_N']:.1f} N")
    print(f"{res['steps']} steps, {res['steps_needing']} beyond the box; front-force equivalent "
          f"max {res['max_N']:.1f} N, p99 {res['p99_N']:.1f} N")
    print(f"add_vy = {res['add_vy']:.6f} m/s, add_r = {res['add_r']:.6f} rad/s per step "
          f"(max over the runs)")
    assert math.isfinite(float(res["max_N"]))  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
