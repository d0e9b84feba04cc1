"""The ECU node under good and bad input: modes, monitors, counters, nothing bad on the bus."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import can
import pytest

from gcmpc_fmu.can.dbc import (
    MSG_CMD,
    MSG_DIAG,
    MSG_FEEDBACK,
    MSG_HANDWHEEL,
    MSG_MOTION,
    MSG_STATUS,
    FrameCodec,
    load_dbc,
)
from gcmpc_fmu.can.e2e import RxState, crc_ok, protect
from gcmpc_fmu.can.ecu import EcuConfig, EcuMode, EcuNode, SafeState
from gcmpc_fmu.can.safe_state import envelope_angle
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.controller import PassThrough, SteeringCommand, VehicleMeasurement

DB = load_dbc()
ECU_TX = {DB.get_message_by_name(n).frame_id: n for n in (MSG_CMD, MSG_STATUS, MSG_DIAG)}
PERIOD = 0.02


class Harness:
    """An ECU on a fresh virtual bus, a raw car-side sender and a spy on the ECU's output."""

    def __init__(self, controller=None, config: EcuConfig | None = None) -> None:
        cfg = BusConfig().resolved()
        self.buses = [make_bus(cfg) for _ in range(3)]
        ecu_bus, self.car, self.spy = self.buses
        self.config = config or replace(EcuConfig(), diag_every=1)
        self.ecu = EcuNode(ecu_bus, controller or PassThrough(), self.config, DB)
        self.codecs = {n: FrameCodec(n, DB) for n in (MSG_HANDWHEEL, MSG_MOTION, MSG_FEEDBACK)}
        self.rx = {n: FrameCodec(n, DB) for n in ECU_TX.values()}
        self.t = 0.0
        self.out: dict[str, dict[str, float]] = {}
        self.foreign: list[tuple[int, bytes]] = []

    def raw(self, frame_id: int, data: bytes, **kw) -> None:
        if frame_id in ECU_TX:
            self.foreign.append((frame_id, bytes(data)))  # the spy must not check these
        self.car.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kw))

    def send(self, name: str, values: dict[str, float]) -> bytes:
        data, _ = self.codecs[name].encode(values)
        self.raw(self.codecs[name].frame_id, data)
        return data

    def inputs(
        self, delta_driver_deg: float = 0.0, vx: float = 20.0, actual_deg: float = 0.0,
        skip: tuple[str, ...] = (),
    ) -> None:
        if MSG_FEEDBACK not in skip:
            self.send(MSG_FEEDBACK, {"Fb_RoadWheelAngle": actual_deg})
        if MSG_MOTION not in skip:
            self.send(MSG_MOTION, {"Mot_Vx": vx, "Mot_SensorOk": 1})
        if MSG_HANDWHEEL not in skip:
            self.send(
                MSG_HANDWHEEL,
                {"Hw_DriverRwaReq": delta_driver_deg, "Hw_Angle": 15 * delta_driver_deg,
                 "Hw_SensorOk": 1, "Hw_HandsOn": 1},
            )

    def cycle(self) -> dict[str, dict[str, float]]:
        """Run one ECU cycle; check every frame it sent; return the decoded frames by name."""
        self.ecu.poll()
        self.ecu.step(self.t)
        self.t += PERIOD
        out: dict[str, dict[str, float]] = {}
        msg = self.spy.recv(timeout=0.0)
        while msg is not None:
            name = ECU_TX.get(msg.arbitration_id)
            key = (msg.arbitration_id, bytes(msg.data))
            if key in self.foreign:
                self.foreign.remove(key)
            elif name is not None:
                codec = self.rx[name]
                assert msg.dlc == 8 and crc_ok(msg.data, codec.data_id)
                dec = codec.decode(msg.data)
                assert dec.out_of_range == (), (name, dec.out_of_range)
                assert all(math.isfinite(v) for v in dec.signals.values())
                out[name] = dec.signals
            msg = self.spy.recv(timeout=0.0)
        assert MSG_CMD in out and MSG_STATUS in out
        self.out = out
        return out

    @property
    def cmd_deg(self) -> float:
        return self.out[MSG_CMD]["Cmd_RoadWheelAngle"]

    @property
    def mode(self) -> EcuMode:
        return EcuMode(int(self.out[MSG_STATUS]["St_Mode"]))

    def diag(self, name: str) -> float:
        return self.out[MSG_DIAG][name]

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def run_active(h: Harness, n: int = 3, deg: float = 0.0) -> None:
    for _ in range(n):
        h.inputs(deg)
        h.cycle()
    assert h.mode == EcuMode.ACTIVE


def test_init_then_active_passes_the_driver_request(h: Harness) -> None:
    h.cycle()  # nothing received yet
    assert h.mode == EcuMode.INIT and h.cmd_deg == 0.0
    assert h.out[MSG_STATUS]["St_HwRxState"] == RxState.NODATA
    h.inputs(0.37)
    h.cycle()  # E2E state machines in Init: MinOkStateInit = 2 frames
    assert h.mode == EcuMode.INIT and h.out[MSG_STATUS]["St_HwRxState"] == RxState.INIT
    h.inputs(0.37)
    h.cycle()
    assert h.mode == EcuMode.ACTIVE and h.cmd_deg == pytest.approx(0.37)
    assert h.out[MSG_STATUS]["St_SolverStatus"] == 0  # passthrough
    assert h.out[MSG_STATUS]["St_HwRxState"] == RxState.VALID


def test_rate_limiter_starts_from_the_racks_angle(h: Harness) -> None:
    # 5 m/s: 20 deg is inside the rack's range and the envelope of the driver's 0 deg, so the
    # feedback is consistent (tests/test_can_ecu_start.py: when it is not)
    for _ in range(2):
        h.inputs(0.0, vx=5.0, actual_deg=20.0)
        h.cycle()
    step = math.degrees(h.ecu.monitor.rate_limit(5.0) * PERIOD)
    assert h.mode == EcuMode.ACTIVE
    assert h.cmd_deg == pytest.approx(20.0 - step, abs=0.006)  # not a jump from 0 or to 0


def test_wrong_dlc_is_rejected_and_counted(h: Harness) -> None:
    run_active(h, deg=2.0)
    good = h.codecs[MSG_HANDWHEEL].encode({"Hw_DriverRwaReq": 9.0, "Hw_SensorOk": 1})[0]
    h.inputs(skip=(MSG_HANDWHEEL,))
    h.raw(h.codecs[MSG_HANDWHEEL].frame_id, good[:7])
    h.cycle()
    assert h.diag("Dg_WrongDlc") == 1
    assert h.cmd_deg == pytest.approx(2.0)  # the short frame was not used: request held
    assert h.mode == EcuMode.DEGRADED  # one lost handwheel frame: the last request held


def test_unknown_ids_are_ignored_and_counted(h: Harness) -> None:
    run_active(h)
    h.raw(0x7FF, bytes(8))
    h.car.send(can.Message(arbitration_id=0x0B0, data=bytes(8), is_extended_id=True))
    h.car.send(can.Message(arbitration_id=0x0B0, is_remote_frame=True, is_extended_id=False))
    h.inputs()
    h.cycle()
    assert h.diag("Dg_UnknownId") == 3 and h.mode == EcuMode.ACTIVE


def _bad_handwheel(h: Harness, deg: float) -> None:
    data = bytearray(h.codecs[MSG_HANDWHEEL].encode({"Hw_DriverRwaReq": deg, "Hw_SensorOk": 1})[0])
    data[4] ^= 0x10
    h.raw(h.codecs[MSG_HANDWHEEL].frame_id, bytes(data))


def test_handwheel_crc_errors_hold_the_request_then_fault_then_recover() -> None:
    h = Harness(config=replace(EcuConfig(), diag_every=1, handwheel_hold_cycles=5))
    try:
        _crc_errors_then_recover(h)
    finally:
        h.close()


def _crc_errors_then_recover(h: Harness) -> None:
    run_active(h, deg=3.0)
    e2e = h.ecu.inbox.get(MSG_HANDWHEEL).receiver.config
    cfg = h.config
    for _ in range(e2e.max_error_state_valid + 1):  # errors beyond the window's tolerance
        h.inputs(skip=(MSG_HANDWHEEL,))
        _bad_handwheel(h, 30.0)
        h.cycle()
        assert h.mode == EcuMode.DEGRADED and h.cmd_deg == pytest.approx(3.0)
    assert h.out[MSG_STATUS]["St_HwRxState"] == RxState.INVALID
    assert h.out[MSG_STATUS]["St_ErrHandwheel"] == e2e.max_error_state_valid + 1
    n = e2e.max_error_state_valid + 1
    while h.mode != EcuMode.FAULT:  # good frames now, but the message is Invalid
        h.inputs(30.0)
        h.cycle()
        n += 1
        assert h.cmd_deg == pytest.approx(3.0)  # the 30 deg of an invalid message never used
    assert n == cfg.handwheel_hold_cycles + 1
    assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.HOLD_DRIVER_REQUEST
    cycles = 0
    while h.mode != EcuMode.ACTIVE:
        h.inputs(3.0)
        h.cycle()
        cycles += 1
        assert cycles < 100
    assert h.ecu.stats.episodes["FAULT"] == 1


def test_repeated_counter_on_motion_is_counted_and_ignored(h: Harness) -> None:
    run_active(h)
    h.inputs(skip=(MSG_MOTION,))
    codec = h.codecs[MSG_MOTION]
    data = bytearray(codec.encode({"Mot_Vx": 20.0, "Mot_SensorOk": 1})[0])
    h.raw(codec.frame_id, bytes(data))
    h.raw(codec.frame_id, bytes(data))  # the same frame again: REPEATED, not usable
    h.cycle()
    assert h.out[MSG_STATUS]["St_ErrMotion"] == 1
    assert h.ecu.inbox.get(MSG_MOTION).receiver.counters.repeated == 1
    assert h.mode == EcuMode.ACTIVE  # the first copy was a good frame
    assert h.out[MSG_STATUS]["St_MotRxState"] == RxState.VALID


def test_counter_jump_on_feedback_is_counted(h: Harness) -> None:
    run_active(h)
    codec = h.codecs[MSG_FEEDBACK]
    codec._tx_counter = (codec._tx_counter + 6) % 15  # skip 6 counters
    h.inputs()
    h.cycle()
    assert h.out[MSG_STATUS]["St_ErrFeedback"] == 1
    assert h.mode == EcuMode.ACTIVE  # the control law does not use the feedback


def test_lost_motion_is_predicted_then_the_envelope_clamp(h: Harness) -> None:
    run_active(h)
    for k in range(h.config.motion_fresh_cycles):
        h.inputs(10.0, skip=(MSG_MOTION,))
        h.cycle()
        assert h.mode == EcuMode.DEGRADED and h.out[MSG_STATUS]["St_Predicted"] == 1
        assert h.ecu.predictor.age == k + 1
    # past the motion window the smallest envelope (speed unknown: the 40 m/s one), as the rack
    env = math.degrees(envelope_angle(h.ecu.vehicle, h.ecu.box, math.inf))
    assert env < 10.0  # the driver asks for more than the steady-state envelope
    seen = []
    for _ in range(200):
        h.inputs(10.0, skip=(MSG_MOTION,))
        h.cycle()
        assert h.mode == EcuMode.FAULT
        assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.ENVELOPE_CLAMP
        # the raw request is never passed through: from what the (pass-through) controller
        # commanded while predicting, the command goes to the envelope angle and stays there
        assert not seen or abs(h.cmd_deg) <= max(abs(seen[-1]), env) + 0.006
        seen.append(h.cmd_deg)
    assert seen[-1] == pytest.approx(env, abs=0.006)
    step = math.degrees(min(h.config.monitor.rate_max) * PERIOD)
    assert max(abs(b - a) for a, b in itertools.pairwise(seen)) <= step + 0.006


def test_all_inputs_lost_holds_the_command(h: Harness) -> None:
    run_active(h, deg=1.0)
    for _ in range(h.config.handwheel_hold_cycles + 2):
        h.inputs(skip=(MSG_MOTION, MSG_HANDWHEEL))
        h.cycle()
    assert h.mode == EcuMode.FAULT
    assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.HOLD_COMMAND
    assert h.cmd_deg == pytest.approx(1.0)


def test_out_of_range_signal_is_rejected_and_counted(h: Harness) -> None:
    run_active(h, deg=1.0)
    msg = DB.get_message_by_name(MSG_HANDWHEEL)
    data = bytearray(
        msg.encode({s.name: 0 for s in msg.signals} | {"Hw_Angle": 1500.0, "Hw_SensorOk": 1,
                                                       "Hw_DriverRwaReq": 20.0},
                   strict=False)
    )
    protect(data, h.codecs[MSG_HANDWHEEL].data_id, h.codecs[MSG_HANDWHEEL]._tx_counter)
    h.codecs[MSG_HANDWHEEL]._tx_counter += 1
    h.inputs(skip=(MSG_HANDWHEEL,))
    h.raw(msg.frame_id, bytes(data))
    h.cycle()
    assert h.diag("Dg_OutOfRange") == 1 and h.mode == EcuMode.DEGRADED
    assert h.cmd_deg == pytest.approx(1.0)  # its request was not used


def test_second_sender_of_the_command_is_flagged(h: Harness) -> None:
    run_active(h)
    foreign = FrameCodec(MSG_CMD, DB).encode({"Cmd_RoadWheelAngle": 25.0, "Cmd_Mode": 1})[0]
    h.raw(DB.get_message_by_name(MSG_CMD).frame_id, foreign)
    h.inputs()
    h.cycle()
    assert h.diag("Dg_SecondSender") == 1 and h.out[MSG_STATUS]["St_SecondSender"] == 1
    assert h.cmd_deg == 0.0  # the ECU's own command is unaffected
    for _ in range(h.config.second_sender_hold):
        h.inputs()
        h.cycle()
    assert h.out[MSG_STATUS]["St_SecondSender"] == 0  # flag released after the hold


def test_burst_uses_only_the_newest_valid_frame(h: Harness) -> None:
    run_active(h)
    h.inputs(skip=(MSG_HANDWHEEL,))
    for deg in (0.1, 0.2, 0.3):  # within one rate-limit step
        h.send(MSG_HANDWHEEL, {"Hw_DriverRwaReq": deg, "Hw_SensorOk": 1})
    h.cycle()
    assert h.cmd_deg == pytest.approx(0.3) and h.diag("Dg_BurstDropped") == 2
    assert h.mode == EcuMode.ACTIVE and h.out[MSG_STATUS]["St_ErrHandwheel"] == 0


def test_absolute_angle_limit_with_an_aggressive_controller() -> None:
    class Wild:
        name = "wild"

        def reset(self) -> None: ...

        def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
            return SteeringCommand(delta=math.radians(80.0), status="optimal", Fyf_des=5e5)

    h = Harness(Wild())
    try:
        for _ in range(200):
            h.inputs(0.0, vx=1.0)
            h.cycle()
        assert h.cmd_deg == pytest.approx(35.0)  # angle_max
        assert h.out[MSG_CMD]["Cmd_AngleLimited"] == 1
        assert h.out[MSG_CMD]["Cmd_Clamped"] == 1  # Fyf 5e5 N clamped before encoding
        assert h.out[MSG_STATUS]["St_Intervention"] == 1
    finally:
        h.close()


@pytest.mark.parametrize("failure", ["nan", "raise"])
def test_broken_controller_never_puts_nan_on_the_bus(failure: str) -> None:
    class Broken:
        name = "broken"

        def reset(self) -> None: ...

        def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
            if failure == "raise":
                raise RuntimeError("solver blew up")
            return SteeringCommand(delta=math.nan, Fyf_des=math.nan)

    h = Harness(Broken())
    try:
        for _ in range(6):
            h.inputs(2.0)
            h.cycle()  # checks finiteness and ranges of every frame
        # the envelope clamp for the cycle: the request (inside the envelope angle at 20 m/s)
        # reached at the slowest rate
        assert h.cmd_deg == pytest.approx(2.0)
        assert h.out[MSG_STATUS]["St_SolverStatus"] == 4  # fallback
        assert h.out[MSG_CMD]["Cmd_FyfDesValid"] == 0
    finally:
        h.close()


def test_sensor_fault_bit_degrades(h: Harness) -> None:
    run_active(h)
    h.inputs(skip=(MSG_MOTION,))
    h.send(MSG_MOTION, {"Mot_Vx": 20.0, "Mot_SensorOk": 0})
    h.cycle()
    assert h.mode == EcuMode.DEGRADED and h.out[MSG_STATUS]["St_Predicted"] == 1


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="period"):
        EcuConfig(period=0.0)
