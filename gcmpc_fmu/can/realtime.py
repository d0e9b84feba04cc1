"""The process and thread set-up of a wall-clock control loop (the ECU's 20 ms cycle, the
bench paced at real time).

* :func:`realtime_process`: while a loop runs, the objects that exist when it starts (the
  designs, the tables) are frozen out of the garbage collector's scans (``gc.freeze``),
  automatic collection is off (the loop collects in its cycle's slack, :func:`collect_in_slack`),
  and the interpreter's thread switch interval is cut to :data:`SWITCH_INTERVAL` so that a
  loop's thread gets the interpreter within 0.5 ms of its tick when another thread of the
  process (the bench) is running Python. Process-wide; the first loop to enter sets it up, the
  last to leave restores it.
* :func:`raise_thread_priority`: the calling thread on the ``SCHED_FIFO`` real-time class at
  the given priority where the OS permits it (Linux with CAP_SYS_NICE or an RLIMIT_RTPRIO),
  else left as it is; the answer says which. A loop of 1 ms work per 20 ms cycle does not
  starve the machine, and the kernel's real-time throttling bounds it anyway.

Causes of missed 20 ms cycles this removes (``python -m testbench.perf realtime``): a full
collection of the whole heap (tens of ms with the designs loaded) at a random allocation inside
a cycle; the default 5 ms switch interval, paid whenever the other thread held the interpreter
at a tick; the scheduler of a loaded machine preferring other processes' threads.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
from collections.abc import Iterator

FULL_GC_EVERY = 500  # loop cycles between full collections (10 s at 20 ms)
SWITCH_INTERVAL = 0.0005  # s, the interpreter's thread switch interval while a loop runs
ECU_PRIORITY = 20  # SCHED_FIFO priority of the ECU's cycle thread
BENCH_PRIORITY = 10  # ... of the bench's real-time pacing thread (below the ECU's)

_LOCK = threading.Lock()
_SAVED: list[tuple[bool, float]] = []  # (collector enabled, switch interval) before
_USERS = [0]  # loops running


@contextlib.contextmanager
def realtime_process(active: bool = True) -> Iterator[None]:
    """The process set up for a wall-clock loop while the block runs (see the module
    docstring); nothing when not ``active``."""
    if not active:
        yield
        return
    with _LOCK:
        if not _SAVED:
            _SAVED.append((gc.isenabled(), sys.getswitchinterval()))
            gc.collect()
            gc.freeze()
            gc.disable()
            sys.setswitchinterval(min(_SAVED[0][1], SWITCH_INTERVAL))
        _USERS[0] += 1
    try:
        yield
    finally:
        with _LOCK:
            _USERS[0] -= 1
            if _USERS[0] == 0:
                was_enabled, interval = _SAVED.pop()
                sys.setswitchinterval(interval)
                gc.unfreeze()
                if was_enabled:
                    gc.enable()


def collect_in_slack(cycle: int) -> None:
    """The collector's work after cycle ``cycle``'s own (in its slack, not at a random
    allocation inside a cycle): the young objects every cycle, everything not frozen every
    :data:`FULL_GC_EVERY` cycles."""
    gc.collect(2 if cycle % FULL_GC_EVERY == FULL_GC_EVERY - 1 else 0)


def raise_thread_priority(priority: int) -> str:
    """Put the calling thread on ``SCHED_FIFO`` at ``priority`` where permitted; return
    "SCHED_FIFO <priority>", or "normal (<why not>)"."""
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no sched_setscheduler on this platform)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
    except OSError as exc:
        return f"normal ({exc.strerror or exc})"
    return f"SCHED_FIFO {priority}"


def restore_thread_priority() -> None:
    """The calling thread back on the normal time-sharing class."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
