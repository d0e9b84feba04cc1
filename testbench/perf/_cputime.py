"""CPU time of this process and of its reaped children (pool and cluster workers), in s.

On a machine shared with other work the wall-clock throughput says more about the other work
than about ours; the CPU seconds a run costs (every process it used, executor start-up
included) hardly depend on it, and ``workers * 60 / cpu_per_run`` is the runs/min the same
executor gives on that many otherwise idle cores (perfect scaling: an upper bound).
"""

from __future__ import annotations

import resource
import time


def cpu_seconds() -> float:
    """User + system time of this process and of its children that have been waited for."""
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def settle(seconds: float = 1.0) -> None:
    """Give shut-down worker processes the time to be reaped (their CPU time is counted then)."""
    time.sleep(seconds)
