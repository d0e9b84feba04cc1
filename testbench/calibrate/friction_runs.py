"""The friction-unknown runs of issue #14: every case with the friction not told to the
controller, against the same case with the friction told.

    python -m testbench.calibrate.friction_runs [--seeds 0 1 2] [--frictions 0.5 0.6 0.8 1.0]
        [--controller gcmpc-adaptive] [--plant FMU] [--out results/friction]

Cases: the bundled ``slalom`` at each friction level (``[tires] friction``, a multiple of the
plant's nominal mu), and the bundled ``slalom_wet_patch`` (mu x 0.6 from 8.5 s to 11.5 s). Per
case and seed two runs on the bundled SingleTrack plant (default), lockstep, no CAN bus:

- ``untold``: ``--controller`` (default gcmpc-adaptive) with ``friction_known = false``;
- ``told``: the GCMPC designed for the run's friction level (the reference for the tracking of the
  driver's intent; the wet patch is told to no controller, so there it is the GCMPC on the dry
  level).

Printed (markdown), and written to ``OUT/table.json``: the envelope ratios against the true
friction (the bench's ``true`` limits: the tire in force), the friction estimate
(``summary.json["friction_estimate"]``: max |error| after convergence, convergence time, the
fraction of steps whose bound holds the truth), the rms yaw-rate tracking error of the driver's
intent ``r - r_ref`` of both runs and their ratio. ``OUT/friction.png``: the friction panel
(:mod:`testbench.calibrate.friction_figure`) of every untold run of seed 0.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from testbench.bundled_plant import default_plant
from testbench.calibrate.friction_figure import friction_figure
from testbench.master import run_scenario
from testbench.run_setup import build_setup
from testbench.scenario import Scenario, load_scenario

ENVELOPE = ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak",
            "max_abs_Fyf_over_limit")
SHORT = {"max_abs_r_over_r_max": "r", "max_abs_alpha_r_over_peak": "alpha_r",
         "max_abs_alpha_f_over_peak": "alpha_f", "max_abs_Fyf_over_limit": "Fyf"}


def cases(frictions: list[float]) -> list[tuple[str, Scenario, Scenario]]:
    """(name, untold scenario, told scenario) per case."""
    base = load_scenario("slalom")
    out = [(f"mu {f:g}", base.with_overrides(friction=f, friction_known=False),
            base.with_overrides(friction=f, friction_known=True)) for f in frictions]
    wet = load_scenario("slalom_wet_patch")
    out.append(("wet patch", wet.with_overrides(friction_known=False),
                wet.with_overrides(friction_known=True)))
    return out


def _run(sc: Scenario, plant: Path, controller: str, seed: int, out: Path) -> dict[str, Any]:
    if not (out / "summary.json").exists():
        run_scenario(build_setup(sc, plant, controller, seed=seed), out)
    return json.loads((out / "summary.json").read_text())


def row(name: str, seed: int, un: dict[str, Any], told: dict[str, Any]) -> dict[str, Any]:
    env = {SHORT[k]: un[k]["true"] for k in ENVELOPE}
    fe = un.get("friction_estimate", {})
    tr_u = un["tracking_rms"]["r_minus_r_ref"]
    tr_t = told["tracking_rms"]["r_minus_r_ref"]
    return {"case": name, "seed": seed, "completed": bool(un.get("completed")),
            "envelope_true": env, "max_envelope_true": max(env.values()),
            "told_max_envelope_true": max(told[k]["true"] for k in ENVELOPE),
            "friction_estimate": {k: fe.get(k) for k in ("max_abs_error", "convergence_time_s",
                                                         "inside_fraction", "final_bound",
                                                         "final_true")},
            "rms_r_untold": tr_u, "rms_r_told": tr_t, "tracking_ratio": tr_u / tr_t}


def _fmt(v: Any, f: str = ".3f") -> str:
    return "-" if v is None else format(v, f)


def markdown(rows: list[dict[str, Any]], controller: str) -> str:
    head = (f"| case | seed | {controller}, friction not told: max ratio true (r / alpha_r / "
            "alpha_f / Fyf) | estimate: max error after conv. | convergence [s] | truth in "
            "bound | final bound (true) | rms r - r_ref untold / told [rad/s] | ratio | told: "
            "max ratio true |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        e, fe = r["envelope_true"], r["friction_estimate"]
        env = " / ".join(f"{e[k]:.3f}" for k in ("r", "alpha_r", "alpha_f", "Fyf"))
        mark = "" if r["max_envelope_true"] <= 1.0 + 1e-9 else " **miss**"
        lines.append(
            f"| {r['case']} | {r['seed']} | {env}{mark} | {_fmt(fe['max_abs_error'])} | "
            f"{_fmt(fe['convergence_time_s'], '.2f')} | {_fmt(fe['inside_fraction'], '.3f')} | "
            f"[{fe['final_bound'][0]:.2f}, {fe['final_bound'][1]:.2f}] ({fe['final_true']:.2f}) | "
            f"{r['rms_r_untold']:.3f} / {r['rms_r_told']:.3f} | {r['tracking_ratio']:.2f} | "
            f"{r['told_max_envelope_true']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frictions", type=float, nargs="+", default=[0.5, 0.6, 0.8, 1.0])
    ap.add_argument("--controller", default="gcmpc-adaptive")
    ap.add_argument("--plant", default=None, help="plant FMU (default: bundled SingleTrack)")
    ap.add_argument("--out", default="results/friction")
    args = ap.parse_args(argv)
    plant = Path(args.plant) if args.plant else default_plant()
    out = Path(args.out)
    rows, seed0 = [], []
    for name, untold, told in cases(args.frictions):
        tag = name.replace(" ", "")
        for seed in args.seeds:
            du = out / f"{tag}-{args.controller}-untold-s{seed}"
            un = _run(untold, plant, args.controller, seed, du)
            tl = _run(told, plant, "gcmpc", seed, out / f"{tag}-gcmpc-told-s{seed}")
            rows.append(row(name, seed, un, tl))
            print(f"{name} seed {seed}: max ratio true {rows[-1]['max_envelope_true']:.3f}",
                  file=sys.stderr, flush=True)
            if seed == args.seeds[0]:
                seed0.append((du, f"{name}, seed {seed}, {args.controller} untold"))
    (out / "table.json").write_text(json.dumps(rows, indent=1))
    friction_figure([d for d, _ in seed0], out / "friction.png", [t for _, t in seed0])
    print(markdown(rows, args.controller))
    print(f"\nwritten {out / 'table.json'}, {out / 'friction.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
