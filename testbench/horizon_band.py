"""How much of the predicted horizon lies where the rear axle's linearization covers the tire.

    python -m testbench.horizon_band [--scenario slalom] [--seeds 0] [--variation uniform]

Runs the GCMPC on the bundled plant, and at every step takes the solution's nominal prediction
z_1..z_{N-1} (the rows the margins protect) at the design's speed and computes each predicted
rear slip alpha_k = atan((vy_k - b r_k) / vx). The design's rear model (the AFI linearization
at the grid slip alpha_hat with the channels of :mod:`gcmpc_fmu.afi`) says

    Fyr in [Fr_bar - Cz (z - z_hat) - (dFr + dCz |z - z_hat|),
            Fr_bar - Cz (z - z_hat) + (dFr + dCz |z - z_hat|)],   z = tan(alpha)

and the tire box says Fyr in [F_inf(alpha), F_sup(alpha)] (the envelopes over W). A predicted
point is inside the band when the box's interval lies inside the model's: there the
uncertainty set describes every tire of the box at that slip. Prints the share of predicted
points outside the band (all, and by prediction step), the largest excess of the box's
interval over the model's [N], and the share whose excess the additive channel of the box
(``add_vy``, ``add_r``: a rear-force error of min(add_vy m, add_r Iz / b) / Ts) does not
absorb. A measurement of item 2 of issue #11 (``docs/guarantee.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np

from gcmpc_fmu.gcmpc import mpc as mpc_module
from gcmpc_fmu.threads import single_blas_thread
from testbench.bundled_plant import default_plant
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

__all__ = ["band_excess", "measure"]


def band_excess(gp, rear, alpha: np.ndarray) -> np.ndarray:
    """Per slip [rad]: how far [N] the box's rear-force interval leaves the design model's
    (0: inside the band). ``gp`` a schedule grid point, ``rear`` its rear envelope."""
    lin = gp.system.rear
    z = np.tan(alpha) if gp.system.rear_slip == "tan" else alpha
    mid = lin.Fr_bar - lin.Cz_bar * (z - lin.z_hat)
    half = lin.dFr + lin.dCz * np.abs(z - lin.z_hat)
    f_sup = np.interp(alpha, rear.alpha, rear.F_sup)
    f_inf = np.interp(alpha, rear.alpha, rear.F_inf)
    return np.maximum(np.maximum(f_sup - (mid + half), (mid - half) - f_inf), 0.0)


def measure(scenario: str, seeds: list[int], variation: str, plant: Path,
            settings: dict | None = None) -> dict[str, object]:
    sc = load_scenario(scenario)
    if variation != "uniform":
        sc = dataclasses.replace(sc, tire_variation=variation, tire_hold=0.1)
    per_k: list[list[float]] = []
    worst = 0.0
    orig_solve = mpc_module.GCMPC.solve
    for seed in seeds:
        setup = build_setup(sc, plant, "gcmpc", seed=seed, controller_settings=settings)
        ctrl = make_controller_for(setup)
        last: dict[str, object] = {}

        def solve(self, *a, _last=last, **kw):
            sol = orig_solve(self, *a, **kw)
            _last["sol"] = sol
            return sol

        original = ctrl.one_step_model

        def record(original=original, ctrl=ctrl, last=last):
            nonlocal worst
            m = original()
            sol = last.pop("sol", None)
            if m is not None and sol is not None and ctrl._last_model is not None:
                gp = ctrl._last_model[0]
                z = sol.x_pred  # (N+1, n): z_0 = x0 ... z_N
                b = ctrl.spec.params.b
                alpha = np.arctan((z[1:-1, 3] - b * z[1:-1, 4]) / gp.vx)
                ex = band_excess(gp, ctrl.schedule.rear, alpha)
                worst = max(worst, float(ex.max()))
                while len(per_k) < ex.size:
                    per_k.append([])
                for k, e in enumerate(ex):
                    per_k[k].append(float(e))
            return m

        ctrl.one_step_model = record
        mpc_module.GCMPC.solve = solve  # type: ignore[method-assign]
        try:
            with tempfile.TemporaryDirectory() as out:
                res = run_scenario(setup, Path(out), controller=ctrl)
        finally:
            mpc_module.GCMPC.solve = orig_solve  # type: ignore[method-assign]
        if not res.ok:
            raise RuntimeError(f"run {scenario} seed {seed}: {res.summary['error']}")
    shares = [float(np.mean(np.array(v) > 1e-6)) for v in per_k]
    allv = np.concatenate([np.array(v) for v in per_k]) if per_k else np.zeros(0)
    # the rear force error the additive channel absorbs per step (its box on the rows vy, r
    # along h_r = [1/m, -b/Iz]): e Ts / m <= add_vy and e Ts b / Iz <= add_r
    p, Ts, box = setup.design_vehicle, setup.step, setup.box
    cover = min(box.add_vy * p.m / Ts, box.add_r * p.Iz / (p.b * Ts))
    beyond = [float(np.mean(np.array(v) > cover + 1e-6)) for v in per_k]
    return {"points": int(allv.size), "share_outside": float(np.mean(allv > 1e-6)),
            "share_by_step": shares, "max_excess_N": worst, "additive_covers_N": cover,
            "share_beyond_additive": float(np.mean(allv > cover + 1e-6)),
            "beyond_by_step": beyond}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--variation", default="uniform")
    ap.add_argument("--plant", default=None)
    args = ap.parse_args(argv)
    plant = Path(args.plant) if args.plant else default_plant()
    with single_blas_thread():
        r = measure(args.scenario, args.seeds, args.variation, plant)
    print(f"{r['points']} predicted rear-slip points (steps 1..N-1): "
          f"{100 * r['share_outside']:.1f} % outside the linearization band, max excess "
          f"{r['max_excess_N']:.0f} N")
    sh, be = r["share_by_step"], r["beyond_by_step"]
    print("by prediction step k = 1..: " + " ".join(f"{100 * s:.0f}%" for s in sh))  # type: ignore[union-attr]
    print(f"beyond the additive channel's {r['additive_covers_N']:.0f} N of rear force per step: "
          f"{100 * r['share_beyond_additive']:.1f} %; by step: "
          + " ".join(f"{100 * s:.0f}%" for s in be))  # type: ignore[union-attr]
    assert math.isfinite(float(r["max_excess_N"]))  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
