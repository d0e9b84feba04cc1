"""SecOC-style authentication: key loading, MAC, freshness, replay, forgery, synchronization."""

from __future__ import annotations

import random

import pytest
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from gcmpc_fmu.can.secoc import (
    ACCEPTANCE_WINDOW,
    Authenticator,
    SecOcReceiver,
    SecOcSender,
    load_key,
    sync_frame,
)

TEST_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")  # RFC 4493's test key
DID = 0x1A0


def test_aes_cmac_known_answer_and_layout() -> None:
    # RFC 4493 example 2 (16-byte message): the primitive is AES-CMAC
    c = cmac.CMAC(algorithms.AES(TEST_KEY))
    c.update(bytes.fromhex("6bc1bee22e409f96e93d7e117393172a"))
    assert c.finalize().hex() == "070a16b46b4d4144f79bdd9dd04a287c"
    # the MAC input: data ID (big endian), payload, trip counter (3 bytes) and message counter
    # (4 bytes), big endian, truncated to 24 bits
    payload = bytes(range(8))
    c = cmac.CMAC(algorithms.AES(TEST_KEY))
    c.update(bytes([0x01, 0xA0]) + payload + (7).to_bytes(3, "big") + (1234).to_bytes(4, "big"))
    assert Authenticator(TEST_KEY).mac(DID, payload, 1234, trip=7) == c.finalize()[:3]


def test_key_from_file_and_environment(tmp_path, monkeypatch) -> None:
    raw = tmp_path / "k.bin"
    raw.write_bytes(TEST_KEY)  # raw binary key files are refused (tests/test_secoc_key.py)
    hexf = tmp_path / "k.hex"
    hexf.write_text(TEST_KEY.hex().upper() + "\n")
    monkeypatch.setenv("SBW_KEY", TEST_KEY.hex())
    assert load_key(hexf) == load_key(env="SBW_KEY") == TEST_KEY
    bad = tmp_path / "bad"
    bad.write_text("xyz")
    for kw in ({"path": bad}, {"path": raw}, {"path": tmp_path / "none"},
               {"env": "SBW_NO_SUCH_KEY"}, {}):
        with pytest.raises(ValueError):
            load_key(**kw)


def test_frames_verify_in_order_and_with_losses() -> None:
    auth = Authenticator(TEST_KEY)
    tx, rx = SecOcSender(auth, DID), SecOcReceiver(auth, DID)
    rng = random.Random(3)
    delivered = 0
    for k in range(600):  # wraps the 8 transmitted freshness bits twice
        frame = tx.secure(bytes([k & 0xFF]) * 8)
        if rng.random() < 0.3:
            continue  # lost
        assert rx.verify(frame) == bytes([k & 0xFF]) * 8, k
        delivered += 1
    assert rx.counts.failed == 0 and rx.counts.ok == delivered


def test_replayed_and_forged_frames_fail_and_are_counted() -> None:
    auth = Authenticator(TEST_KEY)
    tx, rx = SecOcSender(auth, DID), SecOcReceiver(auth, DID)
    recorded = [tx.secure(bytes([i]) * 8) for i in range(15)]
    for f in recorded:
        assert rx.verify(f) is not None
    for f in recorded:  # replay of every recorded frame
        assert rx.verify(f) is None
    assert rx.counts.replayed == 15
    forged = bytearray(tx.secure(bytes(8)))
    forged[9:12] = bytes(3)  # same payload and freshness, a guessed MAC
    assert rx.verify(bytes(forged)) is None and rx.counts.forged == 1
    wrong_key = SecOcSender(Authenticator(bytes(16)), DID)
    wrong_key.fv = tx.fv
    assert rx.verify(wrong_key.secure(bytes(8))) is None and rx.counts.forged == 2
    assert rx.verify(bytes(8)) is None and rx.counts.malformed == 1
    assert rx.verify(tx.secure(bytes(8))) is not None  # the real sender still gets through


def test_sync_frame_resynchronizes_after_a_long_outage() -> None:
    auth = Authenticator(TEST_KEY)
    tx, rx = SecOcSender(auth, DID), SecOcReceiver(auth, DID)
    rx.verify(tx.secure(bytes(8)))
    for _ in range(ACCEPTANCE_WINDOW + 300):  # beyond the window: lost track
        tx.secure(bytes(8))
    assert rx.verify(tx.secure(bytes(8))) is None
    s = tx.sync()
    assert s == sync_frame(auth, DID, tx.fv)
    assert rx.sync(int.from_bytes(s[2:6], "little"), s[9:12])
    assert rx.verify(tx.secure(b"\x07" * 8)) == b"\x07" * 8
    assert not rx.sync(5, auth.sync_mac(DID, 5))  # a sync behind the receiver is refused
    assert not rx.sync(rx.fv + 10, bytes(3))  # a forged sync too
    assert rx.counts.sync_rejected == 2
