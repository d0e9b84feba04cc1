"""Where a run's soft-constraint slack is used: which rows, at which prediction steps, and why.

    python -m testbench.slack_use [--scenario slalom] [--seeds 0 3 5] [--variation switching]
                                  [--set qp_norm=\\"polygon\\"]

Runs the GCMPC (the bench's lockstep run without a bus, ``gcmpc-bench run ... --bus none``) on
the bundled plant; ``--variation switching`` holds each random tire vertex 0.1 s (the
closing note's switching runs). For every solve that ended "soft" it records the rows whose
slack is used (name, prediction step k), the slack as a fraction of the row's bound, the
row's margin (``Solution.margins``, coef @ phi + const at the solution's phi) as a fraction of
the bound (>= 1: the tube alone is wider than the envelope at that step, both rows of a pair
cannot hold), and whether the HARD problem of that step is feasible on the same QP
(the primary backend, no backup) and on the exact SOCP (Clarabel). ``--set key=json`` passes
controller settings (e.g. ``qp_norm="polygon"``). Prints per run the summary's rms r - r_ref,
envelope ratios, slack steps, ``model_validity`` (steps, steps outside, largest ratio) and the
counts above. A measurement (issue #11), not a test.

``--base-schedule FILE`` (a cached schedule pickle of the run's spec with the library's
margins, e.g. that of the commit before a change of the design sources): the run's schedule is
derived from it by :func:`gcmpc_fmu.schedule.rederive_schedule` with the ``--set`` fields of
:data:`gcmpc_fmu.schedule.MARGIN_FIELDS` (``tube_channels``, ``error_gain``,
``rear_slip_steps``): the designs ``build_schedule`` would compute, without rebuilding their
nominal part (minutes instead of the 350 designs' ~25 min).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu import das
from gcmpc_fmu.envelope import ROW_NAMES
from gcmpc_fmu.gcmpc import mpc as mpc_module
from gcmpc_fmu.schedule import GainSchedule, rederive_schedule
from gcmpc_fmu.settings_arg import parse_settings
from testbench.bundled_plant import default_plant
from testbench.master import run_scenario
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

__all__ = ["measure"]

SWITCH_HOLD = 0.1  # s, the switching variation's vertex hold of the target runs


_DERIVED: dict[tuple[str, str], GainSchedule] = {}


def _derived_schedule(setup: Any, base_schedule: Path) -> GainSchedule:
    """The schedule of the setup's spec derived from the cached ``base_schedule`` (once per
    file and spec)."""
    spec = das.design_spec(setup.design_vehicle, setup.box, setup.step,
                           **setup.controller_settings)
    key = (str(base_schedule), repr(spec))
    if key not in _DERIVED:
        with Path(base_schedule).open("rb") as fh:
            base = pickle.load(fh)
        _DERIVED[key] = rederive_schedule(base, spec)
    return _DERIVED[key]


def measure(scenario: str, seed: int, variation: str, plant: Path,
            settings: dict[str, Any] | None = None,
            base_schedule: Path | None = None) -> dict[str, Any]:
    """One run with the soft solves recorded (module docstring)."""
    sc = load_scenario(scenario)
    if variation != "uniform":
        sc = dataclasses.replace(sc, tire_variation=variation, tire_hold=SWITCH_HOLD)
    soft: list[dict[str, Any]] = []
    hard: dict[int, tuple[Any, Any]] = {}
    orig = mpc_module.GCMPC.solve

    def solve(self, *args, **kw):  # the DAS calls solve(x0, o=, u_prev=, du_max=, ...)
        sol = orig(self, *args, **kw)
        if sol.status != "soft" or getattr(self, "_slack_use_probe", False):
            return sol
        o = np.asarray(kw["o"], dtype=float)
        S, M = sol.slacks, sol.margins
        ks, iis = np.nonzero(S > 1e-9)
        if id(self) not in hard:
            probes = []
            for backend in (self.settings.backend, "clarabel"):
                p = mpc_module.GCMPC.from_design(self.design, dataclasses.replace(
                    self.settings, soft=False, backup=None, backend=backend))
                p._slack_use_probe = True
                probes.append(p)
            hard[id(self)] = tuple(probes)
        kw_hard = {k: v for k, v in kw.items() if k not in ("deadline", "clock")}
        soft.append({
            "rows": [(int(k), ROW_NAMES[i] if i < len(ROW_NAMES) else f"row{i}",
                      float(S[k, i] / abs(o[i])), float(M[k, i] / abs(o[i])))
                     for k, i in zip(ks, iis, strict=True)],
            "hard": tuple(orig(p, *args, **kw_hard).status for p in hard[id(self)])})
        return sol

    setup = build_setup(sc, plant, "gcmpc", seed=seed, controller_settings=settings)
    if base_schedule is None:
        ctrl = make_controller_for(setup)
    else:
        sched = _derived_schedule(setup, base_schedule)
        ctrl = make_controller_for(dataclasses.replace(setup, controller_settings={
            **setup.controller_settings, "schedule": sched}))
    mpc_module.GCMPC.solve = solve
    try:
        with tempfile.TemporaryDirectory() as out:
            res = run_scenario(setup, Path(out), controller=ctrl)
            summary = json.loads((Path(out) / "summary.json").read_text())
    finally:
        mpc_module.GCMPC.solve = orig
    if not res.ok:
        raise RuntimeError(f"run {scenario} seed {seed} {variation}: {summary.get('error')}")
    rows = [r for s in soft for r in s["rows"]]
    return {
        "seed": seed, "variation": variation, "steps": summary["steps"],
        "rms_r": summary["tracking_rms"]["r_minus_r_ref"],
        "r": summary["max_abs_r_over_r_max"]["robust"],
        "alpha_r": summary["max_abs_alpha_r_over_peak"]["robust"],
        "Fyf": summary["max_abs_Fyf_over_limit"]["robust"],
        "slack_steps": summary["slack"]["steps_with_slack"], "slack_max": summary["slack"]["max"],
        "model_validity": {k: summary["model_validity"].get(k)
                           for k in ("steps", "steps_outside", "max_ratio")},
        "soft_solves": len(soft),
        "by_step": dict(sorted(Counter(k for k, _, _, _ in rows).items())),
        "by_row": dict(sorted(Counter(n for _, n, _, _ in rows).items())),
        "margin_over_bound_ge_1": float(np.mean([m >= 1.0 for *_, m in rows])) if rows else 0.0,
        "margin_over_bound_median": float(np.median([m for *_, m in rows])) if rows else 0.0,
        "hard_feasible": dict(Counter(f"qp {a} / socp {b}" for a, b in
                                      (s["hard"] for s in soft))),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 3, 5])
    ap.add_argument("--variation", default="switching")
    ap.add_argument("--plant", type=Path, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="controller setting, e.g. qp_norm=\\\"polygon\\\"")
    ap.add_argument("--base-schedule", type=Path, default=None, metavar="FILE",
                    help="derive the schedule from this cached one (module docstring)")
    args = ap.parse_args(argv)
    settings = parse_settings(args.set) or None
    plant = args.plant or default_plant()
    for seed in args.seeds:
        r = measure(args.scenario, seed, args.variation, plant, settings, args.base_schedule)
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
