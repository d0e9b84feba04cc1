"""How many designs of a scenario's schedule get a terminal set (issue #11 item 3).

    python -m testbench.perf.terminal_sets                    # the README slalom, box form
    python -m testbench.perf.terminal_sets --form block       # the full-block form
    python -m testbench.perf.terminal_sets --scenario sine_with_dwell

Computes (or loads from the design cache, beside the schedule) every feasible design's terminal
set as the controller's ``terminal="invariant-box"`` / ``"invariant"`` would
(:func:`gcmpc_fmu.terminal_sets.schedule_terminal_sets`), and prints how many have one, the
reasons of those without (by exception name), and the designs with a set per grid rear slip
alpha_hat_r. The wall time is that of the computation (0 when cached).
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter

from gcmpc_fmu.terminal_sets import schedule_terminal_sets
from testbench.bundled_plant import default_plant
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="slalom")
    ap.add_argument("--form", choices=("box", "block"), default="box",
                    help="the terminal sets' uncertainty form (box: the vehicle's tire channels)")
    args = ap.parse_args(argv)
    setup = build_setup(load_scenario(args.scenario), default_plant(), "gcmpc")
    sched = make_controller_for(setup).schedule
    feasible = sum(gp.design is not None for row in sched.points for gp in row)
    t0 = time.perf_counter()
    sets = schedule_terminal_sets(sched, args.form)
    wall = time.perf_counter() - t0
    have = [k for k, v in sets.items() if not isinstance(v, str)]
    print(f"{args.scenario}, {args.form} form: {len(have)} of {len(sets)} designs have a "
          f"terminal set ({feasible} feasible designs; {wall:.0f} s)")
    why = Counter(v.split(":")[0] for v in sets.values() if isinstance(v, str))
    print("  without one, by reason: " + ", ".join(f"{k} {n}" for k, n in why.most_common()))
    per = Counter(round(math.degrees(sched.points[i][j].alpha_hat_r)) for i, j in have)
    total = Counter(round(math.degrees(sched.points[i][j].alpha_hat_r)) for i, j in sets)
    print("  with a set, per alpha_hat_r [deg]: " + ", ".join(
        f"{a:+d}: {per.get(a, 0)} of {total[a]}" for a in sorted(total)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
