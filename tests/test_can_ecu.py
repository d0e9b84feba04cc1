"""The ECU node under good and bad input: modes, monitors, counters, nothing bad on the bus."""

from __future__ import annotations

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
from gcmpc_fmu.can.e2e import crc_ok, protect
from gcmpc_fmu.can.ecu import EcuConfig, EcuMode, EcuNode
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
    assert h.out[MSG_STATUS]["St_HwRxState"] == 0  # NoData
    h.inputs(0.37)
    h.cycle()
    assert h.mode == EcuMode.ACTIVE and h.cmd_deg == pytest.approx(0.37)
    assert h.out[MSG_STATUS]["St_SolverStatus"] == 0  # passthrough


def test_wrong_dlc_is_rejected_and_counted(h: Harness) -> None:
    run_active(h, deg=2.0)
    good = h.codecs[MSG_HANDWHEEL].encode({"Hw_DriverRwaReq": 9.0, "Hw_SensorOk": 1})[0]
    h.inputs(skip=(MSG_HANDWHEEL,))
    h.raw(h.codecs[MSG_HANDWHEEL].frame_id, good[:7])
    h.cycle()
    assert h.diag("Dg_WrongDlc") == 1
    assert h.cmd_deg == pytest.approx(2.0)  # the short frame was not used
    assert h.mode == EcuMode.ACTIVE  # a lost frame within the timeout is not a failure


def test_unknown_ids_are_ignored_and_counted(h: Harness) -> None:
    run_active(h)
    h.raw(0x7FF, bytes(8))
    h.car.send(can.Message(arbitration_id=0x0B0, data=bytes(8), is_extended_id=True))
    h.car.send(can.Message(arbitration_id=0x0B0, is_remote_frame=True, is_extended_id=False))
    h.inputs()
    h.cycle()
    assert h.diag("Dg_UnknownId") == 3 and h.mode == EcuMode.ACTIVE


def test_bad_crc_on_the_handwheel_is_a_fault_then_recovers(h: Harness) -> None:
    run_active(h, deg=3.0)
    h.inputs(skip=(MSG_HANDWHEEL,), actual_deg=0.0)
    data = bytearray(h.codecs[MSG_HANDWHEEL].encode({"Hw_DriverRwaReq": 3.0, "Hw_SensorOk": 1})[0])
    data[4] ^= 0x10
    h.raw(h.codecs[MSG_HANDWHEEL].frame_id, bytes(data))
    h.cycle()
    assert h.mode == EcuMode.FAULT and h.out[MSG_STATUS]["St_ErrHandwheel"] == 1
    # fault: ramp from the last command (3 deg) towards the measured angle (0 deg)
    step = math.degrees(h.ecu.monitor.rate_limit(20.0) * PERIOD)
    assert h.cmd_deg == pytest.approx(max(3.0 - step, 0.0), abs=0.006)
    cycles_to_active = 0
    while h.mode != EcuMode.ACTIVE:
        h.inputs(3.0)
        h.cycle()
        cycles_to_active += 1
        assert cycles_to_active < 100
    # 2 frames to re-validate the handwheel (the 2nd one is already valid), then recover_time
    assert cycles_to_active == 1 + round(h.config.recover_time / PERIOD)


def test_repeated_counter_on_motion_degrades(h: Harness) -> None:
    run_active(h)
    h.inputs(skip=(MSG_MOTION,))
    codec = h.codecs[MSG_MOTION]
    data = bytearray(codec.encode({"Mot_Vx": 20.0, "Mot_SensorOk": 1})[0])
    h.raw(codec.frame_id, bytes(data))
    h.raw(codec.frame_id, bytes(data))  # the same frame again: frozen sender
    h.cycle()
    assert h.mode == EcuMode.DEGRADED and h.out[MSG_STATUS]["St_ErrMotion"] == 1
    assert h.out[MSG_STATUS]["St_MotRxState"] == 3  # Invalid
    assert h.out[MSG_CMD]["Cmd_Mode"] == int(EcuMode.DEGRADED)


def test_counter_jump_on_feedback_degrades(h: Harness) -> None:
    run_active(h)
    codec = h.codecs[MSG_FEEDBACK]
    codec._tx_counter = (codec._tx_counter + 6) % 15  # skip 6 counters
    h.inputs()
    h.cycle()
    assert h.mode == EcuMode.DEGRADED and h.out[MSG_STATUS]["St_ErrFeedback"] == 1


def test_stale_motion_times_out_and_degraded_follows_the_driver_rate_limited(h: Harness) -> None:
    run_active(h)
    n_timeout = h.config.e2e.timeout_cycles
    for _ in range(n_timeout):  # data held for timeout_cycles cycles
        h.inputs(skip=(MSG_MOTION,))
        h.cycle()
        assert h.mode == EcuMode.ACTIVE
    h.inputs(10.0, skip=(MSG_MOTION,))
    h.cycle()
    assert h.mode == EcuMode.DEGRADED and h.diag("Dg_Timeouts") == 1
    # no trustworthy speed: the slowest rate of the table
    step = math.degrees(min(h.config.monitor.rate_max) * PERIOD)
    assert h.cmd_deg == pytest.approx(step, abs=0.006)
    assert h.out[MSG_CMD]["Cmd_RateLimited"] == 1
    for _ in range(200):
        h.inputs(10.0, skip=(MSG_MOTION,))
        h.cycle()
    assert h.cmd_deg == pytest.approx(10.0)  # reached the driver's request
    assert h.mode == EcuMode.DEGRADED


def test_out_of_range_signal_is_rejected_and_counted(h: Harness) -> None:
    run_active(h, deg=1.0)
    msg = DB.get_message_by_name(MSG_HANDWHEEL)
    data = bytearray(
        msg.encode({s.name: 0 for s in msg.signals} | {"Hw_Angle": 1500.0, "Hw_SensorOk": 1},
                   strict=False)
    )
    protect(data, h.codecs[MSG_HANDWHEEL].data_id, h.codecs[MSG_HANDWHEEL]._tx_counter)
    h.codecs[MSG_HANDWHEEL]._tx_counter += 1
    h.inputs(skip=(MSG_HANDWHEEL,))
    h.raw(msg.frame_id, bytes(data))
    h.cycle()
    assert h.diag("Dg_OutOfRange") == 1 and h.mode == EcuMode.FAULT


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
        for _ in range(3):
            h.inputs(2.0)
            h.cycle()  # checks finiteness and ranges of every frame
        assert h.cmd_deg == pytest.approx(2.0)  # the driver's request through the monitor
        assert h.out[MSG_STATUS]["St_SolverStatus"] == 4  # fallback
        assert h.out[MSG_CMD]["Cmd_FyfDesValid"] == 0
    finally:
        h.close()


def test_sensor_fault_bit_degrades(h: Harness) -> None:
    run_active(h)
    h.inputs(skip=(MSG_MOTION,))
    h.send(MSG_MOTION, {"Mot_Vx": 20.0, "Mot_SensorOk": 0})
    h.cycle()
    assert h.mode == EcuMode.DEGRADED


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="period"):
        EcuConfig(period=0.0)
