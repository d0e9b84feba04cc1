"""The README slalom with and without the terminal set, hard and soft (issue #11 item 3).

    python -m testbench.perf.terminal_slalom            # seed 0, the variants below
    python -m testbench.perf.terminal_slalom --seed 3
    python -m testbench.perf.terminal_slalom --variant rate-aware
    python -m testbench.perf.terminal_slalom --variant "no planning rate rows, hold"

One bench run per variant (bundled SingleTrack FMI 2.0 plant, no CAN bus, no compute deadline
so that the figures do not depend on the machine's load): status counts (infeasible steps),
the first infeasible instant, the envelope ratios and the tracking rms r - r_ref.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from testbench.bundled_plant import default_plant
from testbench.master import run_scenario
from testbench.results import read_timeseries
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario

# [scaled force per step] the rate-aware sets' bound: under the smallest du_max the rate guard
# gave on the README slalom (0.28, ``python -m testbench.perf.terminal_diagnose``)
RATE_SET_DU = 0.25
LAZY = {"terminal_lazy": True}  # the sets of the designs a run visits only

VARIANTS = {
    "soft, no terminal (default)": {"soft": True},
    "soft, invariant-box": {"soft": True, "terminal": "invariant-box", **LAZY},
    "hard, no terminal": {"soft": False},
    "hard, invariant-box": {"soft": False, "terminal": "invariant-box", **LAZY},
    "hard, no terminal, no rate limit": {"soft": False, "rate_fraction": None},
    "hard, invariant-box, no rate limit": {"soft": False, "terminal": "invariant-box",
                                           "rate_fraction": None, **LAZY},
    "hard, no terminal, no planning rate rows": {"soft": False, "rate_horizon": False},
    "hard, invariant-box, no planning rate rows": {"soft": False, "terminal": "invariant-box",
                                                   "rate_horizon": False, **LAZY},
    "hard, rate-aware invariant-box, no planning rate rows": {
        "soft": False, "terminal": "invariant-box", "terminal_du_max": RATE_SET_DU,
        "rate_horizon": False, **LAZY},
    "hard, invariant": {"soft": False, "terminal": "invariant", **LAZY},
    "hard, invariant, no planning rate rows": {"soft": False, "terminal": "invariant",
                                               "rate_horizon": False, **LAZY},
    # switch_rule "hold": stay in the previous design while the scheduled one is infeasible
    "hard, no terminal, hold": {"soft": False, "switch_rule": "hold"},
    "hard, invariant, hold": {"soft": False, "terminal": "invariant", "switch_rule": "hold",
                              **LAZY},
    "hard, no terminal, no planning rate rows, hold": {"soft": False, "rate_horizon": False,
                                                       "switch_rule": "hold"},
    "hard, invariant, no planning rate rows, hold": {
        "soft": False, "terminal": "invariant", "rate_horizon": False, "switch_rule": "hold",
        **LAZY},
    "hard, invariant-box, no planning rate rows, hold": {
        "soft": False, "terminal": "invariant-box", "rate_horizon": False,
        "switch_rule": "hold", **LAZY},
    "hard, invariant-box, no rate limit, hold": {
        "soft": False, "terminal": "invariant-box", "rate_fraction": None,
        "switch_rule": "hold", **LAZY},
    "hard, invariant, no rate limit, hold": {
        "soft": False, "terminal": "invariant", "rate_fraction": None, "switch_rule": "hold",
        **LAZY},
    "hard, rate-aware invariant-box, no planning rate rows, hold": {
        "soft": False, "terminal": "invariant-box", "terminal_du_max": RATE_SET_DU,
        "rate_horizon": False, "switch_rule": "hold", **LAZY},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--variant", action="append", default=[],
                    help="run only the variants whose name contains this (repeatable)")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    plant = default_plant()
    for name, cs in VARIANTS.items():
        if args.variant and not any(v in name for v in args.variant):
            continue
        with tempfile.TemporaryDirectory(prefix="terminal-slalom-") as tmp:
            setup = build_setup(scenario, plant, "gcmpc", seed=args.seed,
                                controller_settings={**cs, "deadline": None})
            res = run_scenario(setup, Path(tmp))
            s = res.summary
            ts = read_timeseries(Path(tmp) / "timeseries.csv")
            bad = np.flatnonzero(np.asarray(ts["status"]) == "infeasible")
            first = float(np.asarray(ts["t"])[bad[0]]) if bad.size else None
            print(f"{name}: statuses {json.dumps(s['status_counts'])}, first infeasible t = "
                  f"{first} s, rms r - r_ref {s['tracking_rms']['r_minus_r_ref']:.3f} rad/s, "
                  f"max |r|/r_max (robust) {s['max_abs_r_over_r_max']['robust']:.3f}, "
                  f"max |alpha_r|/peak (robust) "
                  f"{s['max_abs_alpha_r_over_peak']['robust']:.3f}, max |Fyf|/limit (robust) "
                  f"{s['max_abs_Fyf_over_limit']['robust']:.3f}, slack steps "
                  f"{s['slack']['steps_with_slack']} (max {s['slack']['max']:.3g})",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
