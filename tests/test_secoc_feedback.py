"""SBW_RackFeedback is authenticated like the other safety frames: with a key, a plain (or
forged) feedback frame with a correct CRC and counter never reaches the ECU's receiver, not even
as the start-up ``seen`` frame; the rack's secured feedback does. Deterministic."""

from __future__ import annotations

import can

from gcmpc_fmu.can.dbc import MSG_FEEDBACK, FrameCodec, load_dbc
from gcmpc_fmu.can.rx import Inbox
from gcmpc_fmu.can.secoc import AUTHENTICATED, SecOcConfig
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.can.tx import TxPort

KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
DB = load_dbc()


def test_plain_feedback_is_refused_and_secured_feedback_accepted() -> None:
    secoc = SecOcConfig(KEY)
    ecu = Inbox([MSG_FEEDBACK], db=DB, secoc=secoc)
    fb = ecu.get(MSG_FEEDBACK)
    attacker = FrameCodec(MSG_FEEDBACK, DB)  # no key: plain frames, correct CRC and counter
    for _ in range(5):
        data = attacker.encode({"Fb_RoadWheelAngle": 35.0})[0]
        ecu.push(can.Message(arbitration_id=attacker.frame_id, data=data, is_extended_id=False))
        ecu.process_cycle()
    assert fb.last is None and fb.seen is None  # before the fix: seen / last at 35 deg
    assert ecu.stats.unauthenticated == 5
    cfg = BusConfig().resolved()
    tx_bus, rx_bus = make_bus(cfg), make_bus(cfg)
    try:
        rack = TxPort(tx_bus, secoc, DB)
        codec = FrameCodec(MSG_FEEDBACK, DB)
        for _ in range(4):
            rack.send(codec, codec.encode({"Fb_RoadWheelAngle": 1.5})[0])
            ecu.drain(rx_bus)
            ecu.process_cycle()
        assert fb.last is not None and abs(fb.last.signals["Fb_RoadWheelAngle"] - 1.5) < 0.01
        assert fb.secoc.counts.ok == 4 and fb.secoc.counts.failed == 0
        assert MSG_FEEDBACK in AUTHENTICATED
    finally:
        tx_bus.shutdown()
        rx_bus.shutdown()
