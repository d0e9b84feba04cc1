"""Campaign runner before / after: the campaign benchmark's runs on any checkout of the project.

    PYTHONPATH=<tree> python testbench/perf/_campaign_ab.py [RUNS] [WORKERS] [pool,dask]

A script run by its path, self-contained (the standard library and the campaign engine of
the tree first on ``PYTHONPATH``; nothing from ``testbench.perf``, which an older tree may lack),
so the same measurement runs on two trees one after the other, e.g. main checked out with
``git worktree add /tmp/base main`` and this one::

    PYTHONPATH=/tmp/base python testbench/perf/_campaign_ab.py 40 2 pool,dask
    PYTHONPATH=. python testbench/perf/_campaign_ab.py 40 2 pool,dask

Prints, per executor: runs/min (wall) and the CPU seconds per run of every process involved
(this one and its reaped workers, as :mod:`testbench.perf._cputime` counts them), with the
runs/min that gives on as many idle cores. The runs: the paper's 20 s slalom, uniform tires
(hold 0.5 s), GCMPC, campaign seed 2024, time series not kept (as ``testbench.perf.campaign``).
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv: list[str]) -> int:
    import testbench
    from testbench.campaign.runner import resolve_plant, run_campaign
    from testbench.campaign.spec import campaign_from_dict

    runs = int(argv[0]) if argv else 40
    workers = int(argv[1]) if len(argv) > 1 else 2
    which = argv[2].split(",") if len(argv) > 2 else ["pool", "dask"]
    spec = campaign_from_dict({
        "campaign": {"name": "perf-slalom", "seed": 2024, "runs_per_cell": runs,
                     "controllers": ["gcmpc"]},
        "maneuvers": [{"scenario": "slalom", "duration": 20.0}],
        "tires": [{"variation": "uniform", "hold": 0.5}]})
    plant = resolve_plant(spec, None)
    tree = Path(testbench.__file__).resolve().parents[1]
    for w in which:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), _cpu()
            res = run_campaign(spec, Path(tmp), workers=workers,
                               dask="local" if w == "dask" else None, plant=plant,
                               progress=False, keep_timeseries="none")
            wall = time.perf_counter() - t0
            time.sleep(1.0)  # let the executor's processes be reaped
            cpu = (_cpu() - c0) / max(res.n_done, 1)
        print(f"{tree} {w:5s} workers={workers}: {res.n_done} runs ({res.n_failed} failed) "
              f"in {wall:6.1f} s -> {res.n_done / wall * 60:6.1f} runs/min; CPU {cpu:.3f} "
              f"s/run: {workers * 60 / cpu:6.1f} runs/min on {workers} idle cores; load "
              f"{os.getloadavg()[0]:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
