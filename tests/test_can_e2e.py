"""E2E profile 1 check and E2E state machine against an independent model of the AUTOSAR text.

The reference model below is written from the E2E library specification (E2E_P01Check,
E2E_P01MapStatusToSM with the legacy profile behaviour, E2E_SMCheck with one window) as plain
functions over a dict, without the implementation's classes; random event sequences (good frames
with counter jumps, repeats, bad CRCs, cycles without data) must give the same P01 status, the
same mapped status and the same state-machine state at every step.
"""

from __future__ import annotations

import random

import pytest

from gcmpc_fmu.can.dbc import load_dbc
from gcmpc_fmu.can.e2e import (
    DBC_ATTRIBUTES,
    E2EConfig,
    E2EReceiver,
    E2EStatus,
    RxState,
    crc_ok,
    protect,
)

DID = 0x1B0


def frame(counter: int, payload: int = 0) -> bytes:
    d = bytearray(8)
    d[2] = payload & 0xFF
    protect(d, DID, counter % 15)
    return bytes(d)


def bad_crc(counter: int) -> bytes:
    d = bytearray(frame(counter))
    d[0] ^= 0x5A
    return bytes(d)


# ------------------------------------------------------------------ independent reference model
def ref_new(cfg: dict[str, int]) -> dict:
    return {"cfg": cfg, "last": 0, "maxdelta": 0, "wait": True, "sync": 0, "nnr": 0,
            "sm": "NODATA", "win": []}


def ref_p01(st: dict, event: tuple[str, int]) -> str:
    """E2E_P01Check on one event: ('none', 0), ('crc', c) or ('good', c)."""
    cfg = st["cfg"]
    st["maxdelta"] = min(st["maxdelta"] + 1, 14)
    kind, c = event
    if kind == "none":
        st["nnr"] = min(st["nnr"] + 1, 14)
        return "NONEWDATA"
    if kind == "crc":
        return "WRONGCRC"
    if st["wait"]:
        st["wait"] = False
        st["maxdelta"] = cfg["max_delta_counter_init"]
        st["last"] = c
        return "INITIAL"
    d = c - st["last"] if c >= st["last"] else 15 + c - st["last"]
    if d == 0:
        st["nnr"] = min(st["nnr"] + 1, 14)
        return "REPEATED"
    if d == 1 or d <= st["maxdelta"]:
        st["maxdelta"] = cfg["max_delta_counter_init"]
        st["last"] = c
        if st["nnr"] <= cfg["max_no_new_or_repeated_data"]:
            st["nnr"] = 0
            if st["sync"] > 0:
                st["sync"] -= 1
                return "SYNC"
            return "OK" if d == 1 else "OKSOMELOST"
        st["nnr"] = 0
        st["sync"] = cfg["sync_counter_init"]
        return "SYNC"
    st["nnr"] = 0
    st["sync"] = cfg["sync_counter_init"]
    if st["sync"] > 0:
        st["maxdelta"] = cfg["max_delta_counter_init"]
        st["last"] = c
    return "WRONGSEQUENCE"


REF_MAP = {"OK": "OK", "OKSOMELOST": "OK", "INITIAL": "OK", "WRONGCRC": "ERROR",
           "REPEATED": "REPEATED", "NONEWDATA": "NONEWDATA", "WRONGSEQUENCE": "WRONGSEQUENCE",
           "SYNC": "WRONGSEQUENCE"}


def ref_sm(st: dict, ps: str) -> str:
    cfg = st["cfg"]

    def add() -> tuple[int, int]:
        st["win"] = (st["win"] + [ps])[-cfg["window_size"]:]
        return st["win"].count("OK"), st["win"].count("ERROR")

    state = st["sm"]
    if state == "NODATA":
        if ps not in ("ERROR", "NONEWDATA"):
            add()
            st["sm"] = "INIT"
    elif state == "INIT":
        ok, err = add()
        if err <= cfg["max_error_state_init"] and ok >= cfg["min_ok_state_init"]:
            st["sm"] = "VALID"
        elif err > cfg["max_error_state_init"]:
            st["sm"] = "INVALID"
    elif state == "VALID":
        ok, err = add()
        if not (err <= cfg["max_error_state_valid"] and ok >= cfg["min_ok_state_valid"]):
            st["sm"] = "INVALID"
    else:
        ok, err = add()
        if err <= cfg["max_error_state_invalid"] and ok >= cfg["min_ok_state_invalid"]:
            st["sm"] = "VALID"
    return st["sm"]


def random_events(rng: random.Random, n: int) -> list[tuple[str, int]]:
    """Sender counter runs on; frames get lost, repeated, corrupted, or the counter jumps."""
    events, c = [], rng.randrange(15)
    for _ in range(n):
        u = rng.random()
        if u < 0.25:
            events.append(("none", 0))  # a cycle without data
            c = (c + 1) % 15  # the sender sent one that was lost
            continue
        if u < 0.33:
            events.append(("crc", c))
        elif u < 0.40:
            events.append(("good", (c - 1) % 15))  # repeated counter
        elif u < 0.47:
            c = (c + rng.randrange(2, 15)) % 15
            events.append(("good", c))  # a jump
        else:
            events.append(("good", c))
        c = (c + 1) % 15
    return events


CONFIGS = [
    E2EConfig(),
    E2EConfig(max_delta_counter_init=2, max_no_new_or_repeated_data=2, sync_counter_init=0,
              window_size=5, min_ok_state_init=1, max_error_state_init=0, min_ok_state_valid=1,
              max_error_state_valid=1, min_ok_state_invalid=3, max_error_state_invalid=0),
    E2EConfig(max_delta_counter_init=1, max_no_new_or_repeated_data=0, sync_counter_init=3,
              window_size=3, min_ok_state_init=3, max_error_state_init=2, min_ok_state_valid=2,
              max_error_state_valid=0, min_ok_state_invalid=3, max_error_state_invalid=0),
]


@pytest.mark.parametrize("cfg_index", range(len(CONFIGS)))
@pytest.mark.parametrize("seed", range(8))
def test_receiver_matches_the_reference_model(cfg_index: int, seed: int) -> None:
    cfg = CONFIGS[cfg_index]
    rng = random.Random(1000 * cfg_index + seed)  # fixed seeds: reproducible, printed on failure
    rx = E2EReceiver(DID, cfg)
    ref = ref_new({f: getattr(cfg, f) for f in DBC_ATTRIBUTES})
    for i, ev in enumerate(random_events(rng, 400)):
        kind, c = ev
        data = None if kind == "none" else (bad_crc(c) if kind == "crc" else frame(c, i))
        usable = rx.check(data)
        want = ref_p01(ref, ev)
        ps = REF_MAP[want]
        state = ref_sm(ref, ps)
        where = f"seed {seed}, config {cfg_index}, event {i} {ev}"
        assert rx.last_status.name == want, where
        assert rx.last_profile_status.name == ps, where
        assert rx.state.name == state, where
        assert usable == (ps == "OK" and state == "VALID"), where


def test_two_lost_frames_are_ok_some_lost_not_an_error() -> None:
    """The tolerance grows with every cycle without data (the defect the issue describes)."""
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    rx.check(frame(1))
    assert rx.state == RxState.VALID
    rx.no_data()
    rx.no_data()  # frames 2 and 3 lost
    assert rx.check(frame(4))
    assert rx.last_status == E2EStatus.OKSOMELOST and rx.counters.lost == 2
    assert rx.state == RxState.VALID and rx.counters.errors == 0


def test_jump_without_missing_cycles_is_wrong_sequence() -> None:
    rx = E2EReceiver(DID)  # MaxDeltaCounterInit 1: +2 allowed at the next call, +3 not
    rx.check(frame(0))
    rx.check(frame(1))
    assert rx.check(frame(3)) and rx.last_status == E2EStatus.OKSOMELOST
    assert not rx.check(frame(6))
    assert rx.last_status == E2EStatus.WRONGSEQUENCE
    assert not rx.check(frame(7)) and rx.last_status == E2EStatus.SYNC  # SyncCounterInit 1
    assert rx.check(frame(8)) and rx.last_status == E2EStatus.OK


def test_long_silence_needs_a_resync() -> None:
    cfg = E2EConfig()
    rx = E2EReceiver(DID, cfg)
    for c in range(3):
        rx.check(frame(c))
    for _ in range(cfg.max_no_new_or_repeated_data + 1):
        rx.no_data()
    assert rx.counters.timeouts == 1
    assert not rx.check(frame(3 + cfg.max_no_new_or_repeated_data + 1))
    assert rx.last_status == E2EStatus.SYNC


def test_window_invalidates_on_errors_and_recovers() -> None:
    cfg = E2EConfig()
    rx = E2EReceiver(DID, cfg)
    c = 0
    for _ in range(5):
        rx.check(frame(c))
        c += 1
    for _ in range(cfg.max_error_state_valid):  # tolerated inside the window
        rx.check(bad_crc(c))
    assert rx.state == RxState.VALID
    rx.check(bad_crc(c))
    assert rx.state == RxState.INVALID and rx.counters.invalid_entries == 1
    n = 0
    while rx.state != RxState.VALID:  # the errors must leave the window first
        rx.check(frame(c))
        c, n = c + 1, n + 1
        assert n < 50
    assert n == cfg.window_size  # MaxErrorStateInvalid 0: the last error has left the window


def test_garbage_never_leaves_nodata() -> None:
    rx = E2EReceiver(DID)
    for c in range(20):
        rx.check(bad_crc(c))
        rx.no_data()
    d = bytearray(8)
    protect(d, DID, 0)
    d[1] |= 0x0F  # counter 15 is not a P01 counter: an input error, mapped to ERROR
    assert not rx.check(bytes(d))
    assert rx.state == RxState.NODATA and rx.counters.wrong_crc == 21


def test_implausible_content_enters_the_window_as_error() -> None:
    rx = E2EReceiver(DID, E2EConfig(max_error_state_valid=0))
    rx.check(frame(0))
    rx.check(frame(1))
    assert not rx.check(frame(2), plausible=lambda d: False)
    assert rx.counters.rejected == 1 and rx.state == RxState.INVALID


def test_every_message_has_its_parameters_in_the_dbc() -> None:
    db = load_dbc()
    for m in db.messages:
        if m.length != 8:
            continue  # the secured CAN FD frames carry a plain message's protected payload
        for attr in DBC_ATTRIBUTES.values():
            assert attr in m.dbc.attributes, (m.name, attr)
        cfg = E2EConfig.from_message(m, db)
        assert cfg.window_size == int(m.dbc.attributes["E2EWindowSize"].value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_delta_counter_init": 0},
        {"max_delta_counter_init": 15},
        {"window_size": 0},
        {"min_ok_state_valid": 0},
        {"min_ok_state_init": 11},
        {"max_error_state_invalid": 10},
        {"sync_counter_init": -1},
    ],
)
def test_config_validation(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError):
        E2EConfig(**kwargs)


def test_protect_and_check_equal_the_library_with_every_keyword_spelled_out() -> None:
    """protect() / crc_ok() call autosar-e2e without keyword arguments (its defaults: data-ID
    mode BOTH, the counter incremented before the CRC): the same bytes and verdicts as the
    calls with the mode and no increment spelled out, for every counter, both nibbles of
    byte 1 and random payloads (seeded)."""
    from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_check, e2e_p01_protect

    seed = 20261223
    print(f"seed {seed}")
    rng = random.Random(seed)
    for data_id in (0x0000, 0x00FF, 0x1A0, 0x1234, 0xFF00, 0xFFFF):
        for counter in range(15):
            for high in range(16):
                data = bytearray(rng.randrange(256) for _ in range(8))
                data[1] = (high << 4) | rng.randrange(16)
                want = bytearray(data)
                want[1] = (high << 4) | counter
                e2e_p01_protect(want, data_id, data_id_mode=E2E_P01_DATAID_BOTH,
                                increment_counter=False)
                got = bytearray(data)
                protect(got, data_id, counter)
                assert got == want, (data_id, counter, high)
                assert crc_ok(bytes(got), data_id)
                bad = bytearray(got)
                bad[rng.randrange(1, 8)] ^= 1 << rng.randrange(8)
                assert crc_ok(bytes(bad), data_id) == bool(e2e_p01_check(
                    bytearray(bad), data_id, data_id_mode=E2E_P01_DATAID_BOTH))
