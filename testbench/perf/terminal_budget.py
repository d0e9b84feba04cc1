"""How much deterministic work (redundancy LPs) the terminal sets of the README slalom's designs
take, against the CPU-time limits they had before (3 s for the default law, 10 s for the
control invariant slice's law): the LP budgets ``DEFAULT_LAW_LPS`` / ``SLICE_LAW_LPS`` of
:mod:`gcmpc_fmu.terminal_sets` must lie above every count that finished and below every count
that the old clock stopped, so that the budgets keep this machine's outcomes.

    python -m testbench.perf.terminal_budget                      # 5, 11.5, 27.5, 40 m/s, box
    python -m testbench.perf.terminal_budget --forms box,block --du 0.25

Per design and law: "set" (the LPs it took, ``ts.lps``), a named refusal (empty, ...; the LPs
solved until then) or "CPU" (the LPs solved when the old CPU limit was reached). The LPs are
those ``max_lps`` counts: the mapped-row LPs of the pre-set iteration, not those of
``remove_redundant`` / ``verify_invariance``. The slice and its law use the grid point's
additive box ``W_box``, as ``design_set`` does. The clock here is the old behaviour, measured;
the library itself has no clock.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from gcmpc_fmu.gcmpc import terminal as _terminal
from gcmpc_fmu.gcmpc.terminal import TerminalSetError, design_terminal_set
from gcmpc_fmu.terminal_sets import (
    CONSTANT_STATE,
    DEFAULT_LAW_LPS,
    SLICE_LAW_LPS,
    control_invariant_slice,
    invariant_law,
    terminal_gain,
)
from testbench.bundled_plant import default_plant
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

DEFAULT_SPEEDS = (5.0, 11.5, 27.5, 40.0)
OLD_LIMITS = {"default": 3.0, "slice": 10.0}  # [s CPU] the limits the LP budgets replaced


class _Stop(Exception):  # noqa: N818
    pass


class _Counter:
    """Counts the LPs that ``max_lps`` counts: the mapped-row LPs of the pre-set iteration
    (``_LP.max`` called from ``rpi_polytope`` itself, right after its ``lps += 1``; not the
    LPs of ``remove_redundant`` / ``verify_invariance``, which the budget does not count).
    Raises _Stop past ``limit`` s of CPU (the old rule; the clock is read at every _LP.max)."""

    def __init__(self) -> None:
        self.n, self.t_end = 0, np.inf
        self._orig = _terminal._LP.max
        counter = self
        budgeted = _terminal.rpi_polytope.__code__

        def counted(lp, c):
            if time.process_time() > counter.t_end:
                raise _Stop
            if sys._getframe(1).f_code is budgeted:
                counter.n += 1
            return counter._orig(lp, c)

        _terminal._LP.max = counted  # type: ignore[method-assign]

    def run(self, limit: float, fn):
        self.n, self.t_end = 0, time.process_time() + limit
        try:
            ts = fn()
            if ts.lps != self.n:  # the tool's count must be the budget's
                raise RuntimeError(f"counted {self.n} LPs, the set says ts.lps = {ts.lps}")
            return "set", ts.lps, ts
        except _Stop:
            return "CPU", self.n, None
        except TerminalSetError as exc:
            return type(exc).__name__, self.n, None
        finally:
            self.t_end = np.inf


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speeds", default=",".join(str(v) for v in DEFAULT_SPEEDS),
                    help="comma-separated grid speeds [m/s], or 'all'")
    ap.add_argument("--forms", default="box", help="comma-separated: box, block")
    ap.add_argument("--du", type=float, default=None, help="rate-aware sets at this du_max")
    ap.add_argument("--default-limit", type=float, default=OLD_LIMITS["default"],
                    help="[s CPU] the default law's limit (larger: how many LPs it needs)")
    ap.add_argument("--alphas", default=None, help="comma-separated alpha_hat_r [deg] only")
    args = ap.parse_args(argv)
    setup = build_setup(load_scenario("slalom"), default_plant(), "gcmpc", seed=0,
                        controller_settings={"deadline": None})
    sched = make_controller_for(setup).schedule
    want = None if args.speeds == "all" else [float(v) for v in args.speeds.split(",")]
    cnt = _Counter()
    big = 10**9
    found: dict[str, list[int]] = {"default": [], "slice": []}
    stopped: dict[str, list[int]] = {"default": [], "slice": []}
    for unc in args.forms.split(","):
        for row in sched.points:
            for gp in row:
                if gp.design is None or (want and not any(abs(gp.vx - v) < 1e-6
                                                          for v in want)):
                    continue
                d = gp.design
                a = round(float(np.degrees(gp.alpha_hat_r)))
                if args.alphas and a not in [int(v) for v in args.alphas.split(",")]:
                    continue
                try:
                    ci = control_invariant_slice(d, unc, W_box=gp.system.W_box)
                except TerminalSetError as exc:
                    print(f"{unc} vx {gp.vx:6.2f} a {a:+d}: slice {type(exc).__name__}",
                          flush=True)
                    continue
                out = []
                what, n, _ = cnt.run(args.default_limit, lambda d=d, unc=unc: (
                    design_terminal_set(d, unc, Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0},
                                        max_lps=big, du_max=args.du)))
                out.append(f"default law: {what} ({n} LPs)")
                {"set": found, "CPU": stopped}.get(what, {}).setdefault("default", []).append(n)
                if what != "set":
                    def slice_set(d=d, unc=unc, ci=ci):
                        Kf, Kp = invariant_law(d, ci, unc)
                        return design_terminal_set(d, unc, Kf=Kf, fixed={CONSTANT_STATE: 1.0},
                                                   max_lps=big, du_max=args.du, Kp=Kp)
                    what, n, _ = cnt.run(OLD_LIMITS["slice"], slice_set)
                    out.append(f"slice law: {what} ({n} LPs)")
                    {"set": found, "CPU": stopped}.get(what, {}).setdefault("slice",
                                                                             []).append(n)
                print(f"{unc} vx {gp.vx:6.2f} a {a:+d}: " + "; ".join(out), flush=True)
    for law, budget in (("default", DEFAULT_LAW_LPS), ("slice", SLICE_LAW_LPS)):
        f, s = found[law], stopped[law]
        print(f"{law} law: largest LPs of a set found {max(f, default=0)}, fewest LPs at the old "
              f"CPU limit {min(s, default='-')}; budget {budget}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
