"""The in-process ``local`` bus: the same message object to every other bus on the channel, none
to the sender, waits across threads; python-can's virtual bus stays selectable and equivalent."""

from __future__ import annotations

import threading
import time

import can
import numpy as np
import pytest
from test_can_path import closed_loop

from gcmpc_fmu.can.transport import BusConfig, LocalBus, available_interfaces, make_bus
from gcmpc_fmu.controller import PassThrough
from testbench.can_path import CanPath, CanPathConfig


def test_local_bus_shares_the_message_with_the_others_only() -> None:
    cfg = BusConfig().resolved()
    assert cfg.interface == "local" and "local" in available_interfaces()
    a, b, c = (make_bus(cfg) for _ in range(3))
    other = make_bus(BusConfig().resolved())  # a fresh channel: isolated
    try:
        assert isinstance(a, LocalBus) and isinstance(a, can.BusABC)
        m = can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False)
        a.send(m)
        assert b.recv(0.0) is m and c.recv(0.0) is m
        assert a.recv(0.0) is None and other.recv(0.0) is None
        for k in range(5):
            a.send(can.Message(arbitration_id=k, data=b"", is_extended_id=False))
        assert [b.recv(0.0).arbitration_id for _ in range(5)] == list(range(5))  # in order
    finally:
        for bus in (a, b, c, other):
            bus.shutdown()


def test_local_bus_recv_waits_across_threads_and_times_out() -> None:
    cfg = BusConfig().resolved()
    a, b = make_bus(cfg), make_bus(cfg)
    try:
        t0 = time.monotonic()
        assert b.recv(0.05) is None and time.monotonic() - t0 >= 0.04
        m = can.Message(arbitration_id=7, data=b"", is_extended_id=False)
        threading.Timer(0.05, a.send, args=(m,)).start()
        assert b.recv(2.0) is m
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("interface", ["local", "virtual"])
def test_both_in_process_buses_give_the_same_closed_loop(interface: str) -> None:
    ref = closed_loop(CanPath(PassThrough(), CanPathConfig()), 50)
    got = closed_loop(CanPath(PassThrough(), {"interface": interface}), 50)
    assert np.array_equal(ref[1], got[1]) and np.array_equal(ref[0], got[0])


def test_fast_frames_equal_python_can_messages():
    """A node's frame (TxFrame) has every attribute python-can's constructor gives the same
    arguments, classic and FD; python-can's Message has exactly the attributes TxFrame sets
    (else the nodes build can.Message itself)."""
    import can as _can

    from gcmpc_fmu.can.tx import FAST_FRAMES, TxFrame, frame

    assert FAST_FRAMES
    for fd, data in ((False, bytes(range(8))), (True, bytes(range(12)))):
        ref = _can.Message(arbitration_id=0x0A8, data=data, is_extended_id=False, is_fd=fd)
        got = frame(0x0A8, data, is_fd=fd)
        assert isinstance(got, TxFrame) and isinstance(got, _can.Message)
        for name in _can.Message.__slots__:
            if name != "__weakref__":
                assert getattr(got, name) == getattr(ref, name), name
        assert got.equals(ref)
