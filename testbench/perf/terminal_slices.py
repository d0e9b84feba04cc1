"""Which designs of the README slalom's schedule can have a terminal set at all (issue #11
item 3): the maximal robust control invariant (vy, r) slice per design and form.

    python -m testbench.perf.terminal_slices                  # 5, 11.5, 27.5, 40 m/s
    python -m testbench.perf.terminal_slices --speeds all     # the 50 speeds (~10 min)
    python -m testbench.perf.terminal_slices --ball           # the additive ball (old)

Per grid point (speed, alpha_hat_r): the slice's area (scaled vy x r) or the pass that emptied
it, in the box form (exact for the vehicle's model: each tire channel |delta_i| <= 1 and the
additive box ``W_box``), the full-block form's outer bound (an empty one proves that no law has
a full-block set, with the additive box or its ball) and its sound 1-norm inner bound
(:func:`gcmpc_fmu.terminal_sets.control_invariant_slice`). ``--ball``: the additive channel as
the library's ball W = sqrt(p) W_box instead (the slices before this fix; an inner bound of
the vehicle's only).
"""

from __future__ import annotations

import argparse

import numpy as np

from gcmpc_fmu.gcmpc.terminal import TerminalSetEmpty, TerminalSetError
from gcmpc_fmu.terminal_sets import control_invariant_slice
from testbench.bundled_plant import default_plant
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

FORMS = (("box", False), ("block", True), ("block", False))
DEFAULT_SPEEDS = (5.0, 11.5, 27.5, 40.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speeds", default=",".join(str(v) for v in DEFAULT_SPEEDS),
                    help="comma-separated grid speeds [m/s], or 'all'")
    ap.add_argument("--ball", action="store_true",
                    help="the additive ball W instead of the box W_box (the old slices)")
    args = ap.parse_args(argv)
    setup = build_setup(load_scenario("slalom"), default_plant(), "gcmpc", seed=0,
                        controller_settings={"deadline": None})
    sched = make_controller_for(setup).schedule
    want = None if args.speeds == "all" else [float(v) for v in args.speeds.split(",")]
    empty: dict[tuple[str, int], int] = {}
    for row in sched.points:
        for gp in row:
            if gp.design is None or (want and not any(abs(gp.vx - v) < 1e-6 for v in want)):
                continue
            a = round(float(np.degrees(gp.alpha_hat_r)))
            out = []
            for unc, outer in FORMS:
                name = unc + ("-outer" if outer else "")
                try:
                    ci = control_invariant_slice(gp.design, unc, outer=outer,
                                                 W_box=None if args.ball else gp.system.W_box)
                    out.append(f"{name}: area {ci.volume:.3f} ({ci.iterations} passes)")
                except TerminalSetEmpty as exc:
                    empty[(name, a)] = empty.get((name, a), 0) + 1
                    out.append(f"{name}: EMPTY ({str(exc).split(': ', 1)[1][:44]})")
                except TerminalSetError as exc:  # e.g. a Qhull failure: no claim either way
                    out.append(f"{name}: FAILED ({str(exc)[:60]})")
            print(f"vx {gp.vx:6.2f} m/s, alpha_hat_r {a:+d} deg: " + "; ".join(out), flush=True)
    print("empty slices (form, alpha_hat_r deg): count:", dict(sorted(empty.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
