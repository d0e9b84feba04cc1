"""The real-time loop's process set-up (gcmpc_fmu.can.realtime) and the ECU's timer loop."""

from __future__ import annotations

import gc
import sys
import threading

from gcmpc_fmu.can.ecu import CycleStats, EcuNode, ticks_overrun
from gcmpc_fmu.can.realtime import (
    SWITCH_INTERVAL,
    raise_thread_priority,
    realtime_process,
    restore_thread_priority,
)
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.controller import PassThrough


def test_process_setup_is_restored_by_the_last_loop_to_leave():
    enabled, interval = gc.isenabled(), sys.getswitchinterval()
    with realtime_process():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert sys.getswitchinterval() == min(interval, SWITCH_INTERVAL)
        with realtime_process():  # a second loop (ECU thread and bench) overlapping
            pass
        assert not gc.isenabled(), "the inner loop's exit must not restore the collector"
    assert gc.isenabled() == enabled and sys.getswitchinterval() == interval
    assert gc.get_freeze_count() == 0
    with realtime_process(active=False):
        assert gc.isenabled() == enabled


def test_thread_priority_is_reported_and_restored():
    out: list[str] = []

    def body() -> None:
        out.append(raise_thread_priority(10))
        restore_thread_priority()

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert out[0] == "SCHED_FIFO 10" or out[0].startswith("normal (")


def test_timer_loop_runs_no_collection_inside_a_cycle():
    """Garbage made by another thread during the loop is collected in the cycles' slack, never
    inside a cycle (automatic collection is off while the loop runs), and the collector is
    back on afterwards."""
    cfg = BusConfig().resolved()
    bus = make_bus(cfg)
    try:
        ecu = EcuNode(bus, PassThrough())
        stop = threading.Event()
        st = CycleStats()
        t = threading.Thread(target=ecu.run, args=(stop, "timer", st, 25))
        t.start()
        while t.is_alive():  # cyclic garbage from this thread meanwhile
            for _ in range(2000):
                a: list[object] = []
                a.append(a)
        t.join()
        assert st.cycles + st.skipped == 25
        assert st.gc_in_cycles == 0
        assert st.priority == "SCHED_FIFO 20" or st.priority.startswith("normal (")
        assert gc.isenabled()
    finally:
        bus.shutdown()


def test_an_overrun_skips_the_ticks_past_but_not_past_the_loops_end():
    """The timer loop's skip after a cycle that overran (``ticks_overrun``): none within a
    period of the next tick; every tick already past otherwise; never beyond ``max_cycles``,
    so cycles run + ticks skipped is the loop's length (seen: 20 + 6 for a 25-cycle loop whose
    cycle 20 overran under load)."""
    T = 0.02
    assert ticks_overrun(0.0 + 20 * T, 0.0, T, 20, 25) == 0  # on time
    assert ticks_overrun(21 * T, 0.0, T, 20, 25) == 0  # late, within a period: no skip
    assert ticks_overrun(22.5 * T, 0.0, T, 20, None) == 2  # ticks 20 and 21 are past
    assert ticks_overrun(40.0 * T, 0.0, T, 20, 25) == 5  # to the end, not 20
    assert ticks_overrun(40.0 * T, 0.0, T, 25, 25) == 0
