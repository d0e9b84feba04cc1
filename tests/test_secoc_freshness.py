"""SecOC freshness across sender restarts and at the end of the counters (trip counter plus
message counter, AUTOSAR FVM style): a restarted sender is accepted at once, an older trip and a
replay inside a trip are refused, and nothing at the counters' ends raises out of the receive
path. Deterministic (no random numbers)."""

from __future__ import annotations

import can
import pytest

from gcmpc_fmu.can.dbc import MSG_HANDWHEEL, FrameCodec, load_dbc
from gcmpc_fmu.can.rx import Inbox
from gcmpc_fmu.can.secoc import (
    FRESHNESS_EXHAUSTED,
    FV_MAX,
    SECURED_LENGTH,
    TRIP_MAX,
    Authenticator,
    FileTripStore,
    MemoryTripStore,
    SecOcConfig,
    SecOcReceiver,
    SecOcSender,
    parse_sync,
)
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.can.tx import TxPort

KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")  # RFC 4493's test key
DID = 0x1B0
DB = load_dbc()


def _sync(rx: SecOcReceiver, frame: bytes) -> bool:
    _, fv, trip, mac = parse_sync(frame)
    return rx.sync(fv, mac, trip)


class _Link:
    """A handwheel unit (TxPort) and a receiver (Inbox) on one local bus."""

    def __init__(self, secoc: SecOcConfig) -> None:
        cfg = BusConfig().resolved()
        self.secoc = secoc
        self.tx_bus, self.rx_bus = make_bus(cfg), make_bus(cfg)
        self.codec = FrameCodec(MSG_HANDWHEEL, DB)
        self.inbox = Inbox([MSG_HANDWHEEL], db=DB, secoc=secoc)
        self.ch = self.inbox.get(MSG_HANDWHEEL)
        self.port = TxPort(self.tx_bus, secoc, DB)

    def reboot(self) -> None:
        self.port = TxPort(self.tx_bus, self.secoc, DB)  # a new start: counters from 0
        self.codec = FrameCodec(MSG_HANDWHEEL, DB)

    def cycle(self) -> bool:
        self.port.send(self.codec, self.codec.encode({"Hw_DriverRwaReq": 1.0, "Hw_SensorOk": 1})[0])
        self.inbox.drain(self.rx_bus)
        self.inbox.process_cycle()
        return self.ch.fresh

    def close(self) -> None:
        self.tx_bus.shutdown()
        self.rx_bus.shutdown()


def test_rebooted_sender_is_accepted_at_once() -> None:
    link = _Link(SecOcConfig(KEY))
    try:
        for _ in range(600):
            link.cycle()
        assert link.ch.secoc.fv == 600
        link.reboot()
        refused = sum(not link.cycle() for _ in range(600))
        counts = link.ch.secoc.counts
        print("refused after reboot", refused, counts)
        # before the fix: refused for ~600 cycles (the sender's uptime); now only the E2E
        # re-start of the handwheel's alive counter (2 cycles), and no SecOC refusal at all
        assert refused <= 3
        assert counts.forged == counts.sync_rejected == counts.replayed == 0
        assert counts.new_trips == 2  # the first start and the reboot
    finally:
        link.close()


def test_file_trip_store_survives_a_restart_and_refuses_a_corrupt_file(tmp_path) -> None:
    path = tmp_path / "hwu.trip"
    assert FileTripStore(path).next_trip() == 1
    assert FileTripStore(path).next_trip() == 2  # a new object: the process restarted
    assert path.read_text().strip() == "2"
    # a sender restarted with the file store (a new process) is accepted after its sync
    auth = Authenticator(KEY)
    rx = SecOcReceiver(auth, DID)
    for _ in range(2):
        store = FileTripStore(path)
        tx = SecOcSender(auth, DID, store.next_trip(), store.next_trip)
        for _ in range(300):
            if tx.sync_due():
                assert _sync(rx, tx.sync())
            assert rx.verify(tx.secure(bytes(8))) == bytes(8)
    path.write_text("garbage")
    with pytest.raises(ValueError, match="corrupt"):
        FileTripStore(path).next_trip()


def test_older_trip_and_replays_inside_a_trip_are_refused() -> None:
    auth = Authenticator(KEY)
    store = MemoryTripStore()
    rx = SecOcReceiver(auth, DID)
    old = SecOcSender(auth, DID, store.next_trip(), store.next_trip)
    assert _sync(rx, old.sync())
    recorded = [old.secure(bytes([i]) * 8) for i in range(20)]
    for f in recorded:
        assert rx.verify(f) is not None
    late_old_sync = old.sync()
    new = SecOcSender(auth, DID, store.next_trip(), store.next_trip)  # the sender restarted
    assert _sync(rx, new.sync()) and rx.trip == 2 and rx.fv == 0
    assert rx.verify(new.secure(b"\x05" * 8)) == b"\x05" * 8
    # the old trip's sync (valid MAC) and its frames are refused: the receiver never goes back
    assert not _sync(rx, late_old_sync)
    assert all(rx.verify(f) is None for f in recorded)
    # a replay inside the new trip too
    f = new.secure(b"\x06" * 8)
    assert rx.verify(f) == b"\x06" * 8
    assert rx.verify(f) is None
    assert rx.counts.sync_rejected == 1 and rx.counts.replayed >= 1
    assert rx.verify(new.secure(b"\x07" * 8)) == b"\x07" * 8  # the real sender goes on


def test_message_counter_wrap_rolls_the_trip_and_is_accepted() -> None:
    link = _Link(SecOcConfig(KEY))
    try:
        assert all(link.cycle() or k < 2 for k in range(5))
        tx = link.port._senders[link.codec.frame_id][1]
        rx = link.ch.secoc
        tx.fv = rx.fv = FV_MAX - 3  # near the end of the 32-bit message counter
        assert all(link.cycle() for _ in range(10))  # before the fix: OverflowError from push
        print("trip 1 ->", tx.trip, rx.counts)
        assert tx.trip == rx.trip == 2  # the first start was trip 1
        assert tx.fv == rx.fv == 7  # 3 frames up to FV_MAX, then 7 in the new trip
        assert rx.counts.new_trips == 2 and rx.counts.failed == 0
    finally:
        link.close()


def test_receiver_at_the_counter_end_never_raises() -> None:
    auth = Authenticator(KEY)
    rx = SecOcReceiver(auth, DID)
    rx.fv = FV_MAX - 2
    for low in range(256):  # every truncated FV: some rebuild to an FV past 2**32 - 1
        frame = bytes(8) + bytes([low]) + bytes(3)
        assert rx.verify(frame) is None
    assert rx.counts.exhausted > 0 and rx.counts.ok == 0
    assert not rx.sync(1 << 32, bytes(3)) and not rx.sync(0, bytes(3), 1 << 24)
    # the same through the Inbox (any frame on the secured identifier)
    cfg = BusConfig().resolved()
    a, b = make_bus(cfg), make_bus(cfg)
    try:
        inbox = Inbox([MSG_HANDWHEEL], db=DB, secoc=SecOcConfig(KEY))
        inbox.get(MSG_HANDWHEEL).secoc.fv = FV_MAX
        sec_id = DB.get_message_by_name(MSG_HANDWHEEL + "Sec").frame_id
        for low in range(256):
            inbox.push(can.Message(arbitration_id=sec_id, is_fd=True, is_extended_id=False,
                                   data=bytes(8) + bytes([low]) + bytes(SECURED_LENGTH - 9)))
        inbox.process_cycle()
        assert inbox.get(MSG_HANDWHEEL).secoc.counts.exhausted == 256
    finally:
        a.shutdown()
        b.shutdown()


def test_last_trip_used_up_is_the_named_exhausted_state() -> None:
    auth = Authenticator(KEY)
    store = MemoryTripStore(TRIP_MAX - 1)
    tx = SecOcSender(auth, DID, store.next_trip(), store.next_trip)
    assert tx.trip == TRIP_MAX
    tx.fv = FV_MAX - 1
    assert tx.secure(bytes(8)) is not None  # the last FV of the last trip
    assert tx.state == FRESHNESS_EXHAUSTED and tx.secure(bytes(8)) is None
    assert not tx.sync_due()
