"""E2E P01 receive state machine: statuses, states, timeout, recovery."""

from __future__ import annotations

import pytest

from gcmpc_fmu.can.e2e import E2EConfig, E2EReceiver, E2EStatus, RxState, protect

DID = 0x1B0


def frame(counter: int, payload: int = 0) -> bytes:
    d = bytearray(8)
    d[2] = payload
    protect(d, DID, counter % 15)
    return bytes(d)


def test_sequence_with_wraparound_is_ok() -> None:
    rx = E2EReceiver(DID)
    assert rx.state == RxState.NODATA
    assert rx.check(frame(13)) == E2EStatus.INITIAL
    assert rx.state == RxState.VALID  # min_ok_init = 1
    for c in (14, 0, 1, 2):  # 14 -> 0 is +1 modulo 15
        assert rx.check(frame(c)) == E2EStatus.OK
        rx.end_cycle()
    assert rx.counters.errors == 0 and rx.state == RxState.VALID


def test_lost_frames_within_max_delta_are_accepted() -> None:
    rx = E2EReceiver(DID, E2EConfig(max_delta_counter=3))
    rx.check(frame(0))
    assert rx.check(frame(3)) == E2EStatus.OK_SOME_LOST
    assert rx.counters.lost == 2 and rx.state == RxState.VALID


def test_repeated_counter_is_an_error_and_needs_recovery() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(4))
    assert rx.check(frame(4, payload=9)) == E2EStatus.REPEATED
    assert rx.state == RxState.INVALID and rx.counters.repeated == 1
    assert rx.check(frame(5)).accepted and rx.state == RxState.INVALID  # 1 of min_ok_recover=2
    assert rx.check(frame(6)).accepted and rx.state == RxState.VALID


def test_counter_jump_is_wrong_sequence_then_resync() -> None:
    rx = E2EReceiver(DID)  # max_delta_counter = 2
    rx.check(frame(0))
    assert rx.check(frame(5)) == E2EStatus.WRONG_SEQUENCE
    assert rx.state == RxState.INVALID and rx.counters.wrong_sequence == 1
    assert rx.check(frame(6)) == E2EStatus.OK  # resynchronized on 5
    assert rx.check(frame(7)) == E2EStatus.OK and rx.valid


def test_bad_crc_and_counter_15() -> None:
    rx = E2EReceiver(DID)
    bad = bytearray(frame(0))
    bad[0] ^= 0xFF
    assert rx.check(bytes(bad)) == E2EStatus.WRONG_CRC
    assert rx.state == RxState.NODATA  # garbage never makes a message "seen"
    d = bytearray(8)
    protect(d, DID, 0)
    d[1] |= 0x0F  # counter 15 is not a P01 counter
    assert rx.check(bytes(d)) == E2EStatus.WRONG_CRC
    rx.check(frame(1))
    assert rx.check(bytes(bad)) == E2EStatus.WRONG_CRC and rx.state == RxState.INVALID
    assert rx.counters.wrong_crc == 3


def test_timeout_after_configured_cycles_then_initial() -> None:
    rx = E2EReceiver(DID, E2EConfig(timeout_cycles=3))
    rx.check(frame(0))
    rx.end_cycle()
    for _ in range(3):  # three silent cycles: still within the timeout
        rx.end_cycle()
        assert rx.state == RxState.VALID
    rx.end_cycle()
    assert rx.state == RxState.INVALID and rx.counters.timeouts == 1
    for _ in range(5):
        rx.end_cycle()
    assert rx.counters.timeouts == 1  # one timeout event, not one per cycle
    assert rx.check(frame(9)) == E2EStatus.INITIAL  # counter reference forgotten
    assert rx.state == RxState.INVALID
    assert rx.check(frame(10)) == E2EStatus.OK and rx.valid


def test_reject_invalidates() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    rx.reject()
    assert rx.state == RxState.INVALID and rx.counters.rejected == 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_delta_counter": 0},
        {"max_delta_counter": 15},
        {"min_ok_init": 0},
        {"timeout_cycles": 0},
    ],
)
def test_config_validation(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError):
        E2EConfig(**kwargs)
