"""Why the hard-constrained vehicle problem becomes infeasible: the first infeasible step of a
slalom run, re-solved with a slack on every row (issue #11 item 3).

    python -m testbench.perf.terminal_diagnose                      # hard, invariant-box
    python -m testbench.perf.terminal_diagnose --terminal none --seed 3

One bench run (bundled plant, no deadline) with ``soft=False``; every solve of the library is
recorded (``GCMPC.solve`` wrapped). At the first solve with status "infeasible" the same
problem (same design, x0, o, u_prev, du_max) is solved again with soft rows and a linear slack
weight far above the cost (a weighted phase 1: the rows that must give, and by how much), and
hard again without the rate bound, without the terminal rows, and without both: which of the
three groups (envelope rows, terminal rows, the first input's rate bound) conflict.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.envelope import ROW_NAMES
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.settings_arg import parse_settings
from testbench.bundled_plant import default_plant
from testbench.master import run_scenario
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario

PHASE1_WEIGHTS = (1e7, 1e5, 1e3)  # linear slack weights >> cost: minimal slack first


class _Stop(BaseException):
    """Ends the run at the first infeasible solve (past the bench's ``except Exception``)."""


def _row_name(i: int) -> str:
    return ROW_NAMES[i] if i < len(ROW_NAMES) else f"window{i - len(ROW_NAMES)}"


def record_first_infeasible(settings: dict[str, Any], seed: int,
                            scenario: str = "slalom") -> dict[str, Any] | None:
    """Run the slalom; return the problem of the first infeasible solve of the first STEP
    whose command is infeasible (or None) and the counts. With ``switch_rule="hold"`` a step
    may solve two designs: the scheduled one and the held one; the record is the last
    infeasible solve of the step (the held design's when it was tried, ``held``), with the
    scheduled design's solve kept as ``scheduled``."""
    from gcmpc_fmu.das import GCMPCController

    rec: dict[str, Any] = {"steps": 0, "infeasible": 0, "du_max": [], "controller_steps": 0}
    orig = GCMPC.solve
    orig_step = GCMPCController.step
    pending: list[dict[str, Any]] = []

    def solve(self, x0, o=None, u_prev=None, backend=None, du_max=None, **kw):
        sol = orig(self, x0, o=o, u_prev=u_prev, backend=backend, du_max=du_max, **kw)
        rec["steps"] += 1
        prev, rec["last"] = rec.get("last"), (self, sol.status)
        if du_max is not None:
            rec["du_max"].append(float(np.min(du_max)))
        if sol.status == "infeasible":
            rec["infeasible"] += 1
            pending.append(dict(mpc=self, x0=np.array(x0, float),
                                o=None if o is None else np.array(o, float),
                                u_prev=None if u_prev is None else np.array(u_prev, float),
                                dm=None if du_max is None else np.array(du_max, float),
                                index=rec["steps"] - 1,
                                switched=prev is not None and prev[0] is not self,
                                prev_status=None if prev is None else prev[1],
                                prev_had_set=prev is not None
                                and prev[0].terminal_set is not None))
        return sol

    def step(self, meas, delta_driver):
        pending.clear()
        cmd = orig_step(self, meas, delta_driver)
        rec["controller_steps"] += 1
        if cmd.status == "infeasible" and pending:
            rec.update(pending[-1])
            rec["held"] = len(pending) > 1
            rec["scheduled"] = pending[0]
            rec["holds"] = getattr(self, "holds", 0)
            rec["t_step"] = rec["controller_steps"] - 1
            rec["ctrl"] = self
            raise _Stop
        return cmd

    GCMPC.solve = solve  # type: ignore[method-assign]
    GCMPCController.step = step  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory(prefix="terminal-diag-") as tmp:
            setup = build_setup(load_scenario(scenario), default_plant(), "gcmpc", seed=seed,
                                controller_settings={**settings, "deadline": None})
            run_scenario(setup, Path(tmp))
    except _Stop:
        pass
    finally:
        GCMPC.solve = orig  # type: ignore[method-assign]
        GCMPCController.step = orig_step  # type: ignore[method-assign]
    return rec


def _grid_point(ctrl: Any, mpc: GCMPC) -> str:
    """"vx .. m/s, alpha_hat_r .. deg" of the controller's grid point whose problem is mpc."""
    if ctrl is None:
        return "?"
    for row in ctrl.schedule.points:
        for gp in row:
            if ctrl._mpcs.get(id(gp)) is mpc:
                return f"vx {gp.vx:.2f} m/s, alpha_hat_r {np.degrees(gp.alpha_hat_r):+.0f} deg"
    return "?"


def phase1(rec: dict[str, Any]) -> None:
    """Print the rows that must give at the recorded step, and which groups conflict."""
    mpc: GCMPC = rec["mpc"]
    d, ts = mpc.design, mpc.terminal_set
    x0, o, up, dm = rec["x0"], rec["o"], rec["u_prev"], rec["dm"]
    hist = np.array(rec["du_max"])
    if hist.size:
        print(f"du_max of the {hist.size} rate-bounded solves before: min {hist.min():.4g}, "
              f"1 % {np.quantile(hist, 0.01):.4g}, median {np.median(hist):.4g}")
    print(f"first infeasible solve #{rec['index']} of {rec['steps']} ({rec['infeasible']} "
          f"infeasible): x0 = {np.array2string(x0, precision=4)}, u_prev = {up}, du_max = {dm}, "
          f"o = {np.array2string(o, precision=4)}, terminal facets "
          f"{0 if ts is None else ts.A.shape[0]}")
    print(f"  design switched since the previous solve: {rec['switched']} (previous status "
          f"{rec['prev_status']}, previous design had a terminal set: {rec['prev_had_set']})")
    print(f"  controller step {rec.get('t_step')} (t = {rec.get('t_step', 0) * 0.02:.2f} s at "
          f"Ts = 20 ms); held design also infeasible: {rec.get('held', False)} "
          f"(steps held before: {rec.get('holds', 0)})")
    for name, mm in (("this design", mpc), ("scheduled design", rec.get("scheduled", {})
                                             .get("mpc"))):
        if mm is not None:
            print(f"  {name}: {_grid_point(rec.get('ctrl'), mm)}, terminal set "
                  f"{'yes' if mm.terminal_set is not None else 'no'}")
    if ts is not None:
        xi = x0 if ts.rate is None else np.concatenate([x0, up])  # (x, u_prev)
        viol = ts.A @ xi - ts.b
        print(f"  x0 in the terminal set: {bool(np.all(viol <= 1e-9))} (max facet excess "
              f"{viol.max():.3g}; rate-aware: {ts.rate is not None})")
    base = dataclasses.replace(mpc.settings, time_limit=None, iter_limit=None, backup=None)
    for wt in PHASE1_WEIGHTS:  # the largest weight the solver handles
        soft = GCMPC.from_design(d, dataclasses.replace(base, soft=True,
                                                        slack_weights=(wt, 0.0),
                                                        du_slack_weights=(wt, 0.0)),
                                 terminal_set=ts)
        sol = soft.solve(x0, o=o, u_prev=up, du_max=dm)
        print(f"  phase 1 (soft, linear slack weight {wt:g}): status {sol.status}, "
              f"rate excess {sol.du_slack:.4g}, plan slack {sol.extra.get('plan_slack', 0.0)}")
        if sol.status != "fallback":
            break
    cd = soft.cd
    nd = cd.n_design_rows
    s = np.zeros(cd.nrows) if sol._s is None else sol._s / cd.rs
    for r in np.flatnonzero(s[:nd] > 1e-7):
        print(f"    envelope row {_row_name(int(cd.rows_i[r]))} at step {int(cd.rows_k[r])}: "
              f"slack {s[r]:.4g} (bound {o[cd.rows_i[r]]:.4g})")
    for r in np.flatnonzero(s[nd:] > 1e-7):
        row = "" if ts is None or r >= ts.A.shape[0] else \
            f" (row {np.array2string(ts.A[r], precision=3)} <= {ts.b[r]:.4g})"
        kind = "terminal facet" if ts is not None and r < ts.A.shape[0] else "rate row"
        margin = float(cd.coef_rows[nd + r] @ sol.phi + cd.const_rows[nd + r])
        print(f"    {kind} {r} (step {int(cd.rows_k[nd + r])}): slack {s[nd + r]:.4g}, its "
              f"margin at the solution {margin:.4g}{row}")
    none = dataclasses.replace(base, terminal="none", terminal_du_max=None)
    variants = {"hard, as run": (base, ts, dm),
                "hard, no rate bound": (base, ts, None),
                "hard, no planning rate rows (du_horizon off)":
                    (dataclasses.replace(base, du_horizon=False), ts, dm),
                "hard, no terminal rows": (none, None, dm),
                "hard, no terminal rows, no planning rate rows":
                    (dataclasses.replace(none, du_horizon=False), None, dm),
                "hard, neither": (none, None, None)}
    for name, (st, tset, dmax) in variants.items():
        m = GCMPC.from_design(d, st, terminal_set=tset)
        r = m.solve(x0, o=o, u_prev=up, du_max=dmax)
        print(f"  {name}: {r.status}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--terminal", default="invariant-box")
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--no-rate", action="store_true", help="rate_fraction None")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="another controller setting (gcmpc_fmu.settings_arg)")
    args = ap.parse_args(argv)
    cs: dict[str, Any] = {"soft": False, "terminal": args.terminal}
    if args.terminal != "none":
        cs["terminal_lazy"] = True  # only the designs the run visits
    if args.no_rate:
        cs["rate_fraction"] = None
    cs.update(parse_settings(args.set))
    rec = record_first_infeasible(cs, args.seed, args.scenario)
    if rec is None or "mpc" not in rec:
        print(f"no infeasible solve in {0 if rec is None else rec['steps']} solves")
        return 0
    phase1(rec)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
