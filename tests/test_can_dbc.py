"""The steer-by-wire DBC: strict load, round trips, signal ranges, E2E P01 CRC cross-check."""

from __future__ import annotations

import math

import cantools
import numpy as np
import pytest
from crccheck.crc import Crc8SaeJ1850

from gcmpc_fmu.can.dbc import (
    DBC_PATH,
    MSG_CMD,
    MSG_FEEDBACK,
    MSG_HANDWHEEL,
    MSG_MOTION,
    FrameCodec,
    data_id_of,
    load_dbc,
)
from gcmpc_fmu.can.e2e import crc_ok, protect
from gcmpc_fmu.can.secoc import AUTHENTICATED

DB = load_dbc()
PLAIN = [m for m in DB.messages if m.length == 8]  # E2E-protected classic frames


def test_secured_messages_carry_the_plain_layout() -> None:
    secured = [m for m in DB.messages if m.name.endswith("Sec")]
    assert {m.name[:-3] for m in secured} == set(AUTHENTICATED)
    for m in secured:
        plain = DB.get_message_by_name(m.name[:-3])
        assert m.is_fd and m.length == 12 and not plain.is_fd
        assert m.dbc.attributes["SecOCPlainMessage"].value == plain.name
        assert data_id_of(m) == data_id_of(plain)
        lay = {s.name: (s.start, s.length, s.is_signed, s.scale, s.offset) for s in m.signals}
        for s in plain.signals:
            assert lay.pop(s.name) == (s.start, s.length, s.is_signed, s.scale, s.offset)
        prefix = plain.signals[0].name.split("_")[0]
        assert lay == {f"{prefix}_Fv": (64, 8, False, 1, 0), f"{prefix}_Mac": (72, 24, False, 1, 0)}
    sync = DB.get_message_by_name("SBW_SecOcSync")
    assert sync.is_fd and sync.length == 12


def test_strict_load_and_structure() -> None:
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert {m.name for m in db.messages} == {m.name for m in DB.messages}
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids)
    plain = [m for m in db.messages if m.length == 8]
    data_ids = [data_id_of(m) for m in plain]
    assert len(set(data_ids)) == len(data_ids)
    for m in plain:
        assert not m.is_fd and not m.is_extended_frame
        assert m.cycle_time in (20, 100)
        prefix = m.signals[0].name.split("_")[0]
        crc = m.get_signal_by_name(f"{prefix}_CRC")
        ctr = m.get_signal_by_name(f"{prefix}_Counter")
        # E2E P01 layout: CRC byte 0, counter low nibble of byte 1, Intel order
        assert (crc.start, crc.length, ctr.start, ctr.length) == (0, 8, 8, 4)
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, s.name
            assert m.senders, m.name


def test_strict_mode_is_really_on(tmp_path) -> None:
    """A copy with one overlapping signal must be refused by the same loader."""
    text = DBC_PATH.read_text().replace(
        "SG_ Cmd_FyfDes : 32|16@1-", "SG_ Cmd_FyfDes : 24|16@1-"
    )
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(cantools.database.errors.Error):
        cantools.database.load_file(str(bad), strict=True)


@pytest.mark.parametrize("name", [m.name for m in PLAIN])
def test_every_message_round_trips(name: str) -> None:
    codec = FrameCodec(name, DB)
    rng = np.random.default_rng(7)
    for _ in range(200):
        values = {}
        for s in codec.message.signals:
            if s.name.endswith(("_CRC", "_Counter", "_Clamped")):
                continue
            if s.length == 1:
                values[s.name] = float(rng.integers(0, 2))
            else:
                values[s.name] = float(rng.uniform(s.minimum, s.maximum))
        data, changed = codec.encode(values)
        assert changed == []
        assert crc_ok(data, codec.data_id)
        dec = codec.decode(data)
        assert dec.out_of_range == ()
        for k, v in values.items():
            scale = codec.message.get_signal_by_name(k).scale
            assert abs(dec.signals[k] - v) <= scale / 2 + 1e-9, k


# The values a hard slalom produces (SI, converted to DBC units in the check).
SLALOM_RANGES = {
    (MSG_MOTION, "Mot_Vx"): (0.0, 35.0),  # m/s
    (MSG_MOTION, "Mot_Vy"): (-10.0, 10.0),  # m/s
    (MSG_MOTION, "Mot_YawRate"): (-1.5, 1.5),  # rad/s
    (MSG_MOTION, "Mot_LatAccel"): (-12.0, 12.0),  # m/s^2
    (MSG_CMD, "Cmd_RoadWheelAngle"): (-30.0, 30.0),  # deg
    (MSG_CMD, "Cmd_FyfDes"): (-10000.0, 10000.0),  # N (mu Fz_f is about 6.8 kN)
    (MSG_FEEDBACK, "Fb_RoadWheelAngle"): (-30.0, 30.0),  # deg
    (MSG_HANDWHEEL, "Hw_Angle"): (-720.0, 720.0),  # deg
    (MSG_HANDWHEEL, "Hw_DriverRwaReq"): (-30.0, 30.0),  # deg
    (MSG_HANDWHEEL, "Hw_Rate"): (-1500.0, 1500.0),  # deg/s
}


@pytest.mark.parametrize(("key", "rng"), list(SLALOM_RANGES.items()))
def test_ranges_cover_a_hard_slalom(key: tuple[str, str], rng: tuple[float, float]) -> None:
    name, sig = key
    codec = FrameCodec(name, DB)
    scale = codec.message.get_signal_by_name(sig).scale
    for v in np.linspace(rng[0], rng[1], 41):
        data, changed = codec.encode({sig: float(v)})
        assert changed == [], (sig, v)
        assert abs(codec.decode(data).signals[sig] - v) <= scale / 2 + 1e-9


def test_encode_clamps_nan_and_out_of_range_and_flags() -> None:
    codec = FrameCodec(MSG_CMD, DB)
    data, changed = codec.encode(
        {"Cmd_RoadWheelAngle": math.nan, "Cmd_FyfDes": 1e9},
        fallback={"Cmd_RoadWheelAngle": 3.0},
    )
    dec = codec.decode(data)
    assert set(changed) == {"Cmd_RoadWheelAngle", "Cmd_FyfDes"}
    assert dec.signals["Cmd_RoadWheelAngle"] == pytest.approx(3.0)
    assert dec.signals["Cmd_FyfDes"] == 20000.0
    assert dec.signals["Cmd_Clamped"] == 1.0
    with pytest.raises(ValueError, match="unknown signal"):
        codec.encode({"Cmd_Nope": 1.0})
    with pytest.raises(ValueError, match="not in the DBC"):
        FrameCodec("SBW_Nope", DB)


def test_crccheck_anchor() -> None:
    assert Crc8SaeJ1850.calc(b"123456789") == 0x4B  # the catalogued check value


def test_e2e_p01_crc_matches_crccheck() -> None:
    """autosar-e2e's P01 (data-ID mode BOTH) equals CRC-8 SAE J1850 over [id lo, id hi, 1..7]
    computed with crccheck (AUTOSAR chains the chunks: start 0x00, no final XOR)."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        data = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
        data_id = int(rng.integers(0, 0x10000))
        counter = int(rng.integers(0, 15))
        protect(data, data_id, counter)
        seq = bytes([data_id & 0xFF, data_id >> 8]) + bytes(data[1:])
        assert data[0] == Crc8SaeJ1850.calc(seq, initvalue=0x00) ^ 0xFF
        assert data[1] & 0x0F == counter
        assert crc_ok(data, data_id)
        assert not crc_ok(data, data_id ^ 0x0001)  # masquerade under another data ID
        flipped = bytearray(data)
        flipped[int(rng.integers(1, 8))] ^= 1 << int(rng.integers(0, 8))
        assert not crc_ok(flipped, data_id)  # CRC-8 detects every single-bit error


def test_protect_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="counter"):
        protect(bytearray(8), 1, 15)
    with pytest.raises(ValueError, match="data ID"):
        protect(bytearray(8), 0x10000, 0)
    with pytest.raises(ValueError, match="2 bytes"):
        protect(bytearray(1), 1, 0)


@pytest.mark.parametrize("name", [m.name for m in PLAIN])
def test_compiled_encoder_equals_sanitize_then_pack(name: str) -> None:
    """The unrolled encoder gives sanitize + pack's bytes and changed names on random values:
    in range, out of range, NaN / inf, missing, with and without fallbacks (seed printed)."""
    print("seed=12")
    codec = FrameCodec(name, DB)
    rng = np.random.default_rng(12)
    value_signals = [s for s in codec.message.signals
                     if s.name not in (codec._crc, codec._counter)]
    specials = (math.nan, math.inf, -math.inf)
    for _ in range(600):
        values: dict[str, float] = {}
        fallback: dict[str, float] = {}
        for s in value_signals:
            span = float(s.maximum) - float(s.minimum)
            kind = rng.integers(6)
            if kind == 0:
                continue  # missing
            if kind == 1:
                values[s.name] = float(rng.choice(specials))
            elif kind == 2:
                values[s.name] = float(rng.uniform(s.minimum - span, s.maximum + span))
            else:
                values[s.name] = float(rng.uniform(s.minimum, s.maximum))
            if rng.random() < 0.4:
                fallback[s.name] = float(rng.choice((*specials, 0.5 * float(s.maximum),
                                                     2.0 * span + float(s.maximum))))
        fb = fallback if rng.random() < 0.7 else None
        clean, changed_ref = codec.sanitize(values, fb)
        assert codec._encode is not None
        data, changed = codec._encode(values, fb or {})
        assert bytes(data) == bytes(codec._pack(clean)), (values, fb)
        assert changed == changed_ref


@pytest.mark.parametrize("name", [m.name for m in PLAIN])
def test_compiled_packer_equals_cantools(name: str) -> None:
    """The fast packer gives the same bytes as cantools' encode and the same values as its
    decode, for random in-range values and for random payloads."""
    codec = FrameCodec(name, DB)
    assert codec._fast
    rng = np.random.default_rng(11)
    for _ in range(300):
        values = {
            s.name: float(rng.uniform(s.minimum, s.maximum)) if s.length > 1
            else float(rng.integers(0, 2))
            for s in codec.message.signals
        }
        clean, _ = codec.sanitize(values)
        assert bytes(codec._pack(clean)) == codec.message.encode(clean, strict=True)
        payload = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        ref = codec.message.decode(payload, decode_choices=False, scaling=True)
        got = codec._unpack(payload).signals
        # the compiled range check (only where a raw value can leave the range) flags what
        # the loop over every signal flags
        assert codec._unpack(payload).out_of_range == FrameCodec._unpack(codec, payload) \
            .out_of_range
        assert got.keys() == ref.keys()
        for k in ref:
            assert got[k] == pytest.approx(float(ref[k]), abs=1e-12)
