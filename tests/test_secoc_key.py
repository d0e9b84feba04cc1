"""The SecOC key format is explicit (32 hex digits, nothing else), and repeated MAC failures are
counted per received message (one sender each) over a sliding window the ECU / monitor can
read. Deterministic."""

from __future__ import annotations

import pytest

from gcmpc_fmu.can.secoc import (
    MAC_FAILURE_LIMIT,
    MAC_FAILURE_WINDOW,
    Authenticator,
    SecOcReceiver,
    SecOcSender,
    load_key,
)

KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
DID = 0x1B0


def test_key_file_must_be_32_hex_digits(tmp_path) -> None:
    ok = tmp_path / "k.hex"
    ok.write_text(" 2b7e1516 28aed2a6\nabf71588 09cf4f3c\n")  # whitespace is ignored
    assert load_key(ok) == KEY
    truncated = tmp_path / "short.hex"
    truncated.write_bytes(KEY.hex()[:16].encode())  # 16 bytes: was silently an ASCII key
    with pytest.raises(ValueError, match="32 hex digits, found 16"):
        load_key(truncated)
    raw = tmp_path / "k.bin"
    raw.write_bytes(bytes(range(0x70, 0x80)))  # 16 raw bytes, not all ASCII hex
    with pytest.raises(ValueError, match="32 hex digits"):
        load_key(raw)
    binary = tmp_path / "k2.bin"
    binary.write_bytes(bytes(range(0xF0, 0x100)))
    with pytest.raises(ValueError, match="not hex text"):
        load_key(binary)


def test_repeated_mac_failures_raise_the_alarm_and_it_clears() -> None:
    auth = Authenticator(KEY)
    tx, rx = SecOcSender(auth, DID), SecOcReceiver(auth, DID)
    assert rx.verify(tx.secure(bytes(8))) is not None
    forger = SecOcSender(Authenticator(bytes(16)), DID)
    for k in range(MAC_FAILURE_LIMIT):
        assert not rx.mac_alarm, k
        forger.fv = tx.fv
        assert rx.verify(forger.secure(bytes(8))) is None
        assert rx.verify(tx.secure(bytes(8))) is not None  # interleaved genuine frames
    assert rx.mac_alarm and rx.recent_mac_failures == MAC_FAILURE_LIMIT
    assert rx.counts.mac_alarms == 1 and rx.counts.forged == MAC_FAILURE_LIMIT
    assert not rx.sync(rx.fv + 5, bytes(3))  # a forged sync is a MAC failure too
    assert rx.recent_mac_failures == MAC_FAILURE_LIMIT + 1
    for _ in range(MAC_FAILURE_WINDOW):  # one window of genuine frames clears it
        assert rx.verify(tx.secure(bytes(8))) is not None
    assert not rx.mac_alarm and rx.recent_mac_failures == 0 and rx.counts.mac_alarms == 1
