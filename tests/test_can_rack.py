"""The rack node's own safety: start-up hold, speed-dependent limits from its own motion frames,
fallback when the ECU is silent, the second-sender latch."""

from __future__ import annotations

import math

import can
import pytest

from gcmpc_fmu import steering_limits
from gcmpc_fmu.can.dbc import MSG_CMD, MSG_HANDWHEEL, MSG_MOTION, MSG_STATUS, FrameCodec, load_dbc
from gcmpc_fmu.can.safe_state import envelope_angle
from gcmpc_fmu.can.transport import BusConfig, make_bus
from testbench.can_nodes import RackActuator, RackStatus

DB = load_dbc()
DT = 0.02


class Car:
    """A rack on a virtual bus and raw senders of every message it receives."""

    def __init__(self, **rack_kw) -> None:
        cfg = BusConfig().resolved()
        self.rack_bus, self.bus = make_bus(cfg), make_bus(cfg)
        self.rack = RackActuator(self.rack_bus, DB, **rack_kw)
        self.codec = {n: FrameCodec(n, DB) for n in (MSG_CMD, MSG_HANDWHEEL, MSG_MOTION,
                                                      MSG_STATUS)}

    def tx(self, name: str, values: dict[str, float], codec: FrameCodec | None = None) -> bytes:
        c = codec or self.codec[name]
        data = c.encode(values)[0]
        self.bus.send(can.Message(arbitration_id=c.frame_id, data=data, is_extended_id=False))
        return data

    def cmd(self, deg: float, codec: FrameCodec | None = None) -> None:
        self.tx(MSG_CMD, {"Cmd_RoadWheelAngle": deg, "Cmd_Mode": 1}, codec=codec)

    def cycle(self, measured: float | None = None, vx: float | None = 30.0,
              hw_deg: float | None = 1.0, hw_ok: int = 1) -> float:
        """One rack cycle: motion and handwheel frames (None: not sent), then the rack; [rad]."""
        if vx is not None:
            self.tx(MSG_MOTION, {"Mot_Vx": vx, "Mot_SensorOk": 1})
        if hw_deg is not None:
            self.tx(MSG_HANDWHEEL, {"Hw_DriverRwaReq": hw_deg, "Hw_SensorOk": hw_ok})
        self.rack.poll()
        return self.rack.update(measured)

    def close(self) -> None:
        self.rack_bus.shutdown()
        self.bus.shutdown()


@pytest.fixture
def car():
    c = Car(hold_cycles=3)
    yield c
    c.close()


def test_start_up_holds_the_measured_angle(car: Car) -> None:
    for _ in range(5):  # no command yet, a 45 deg handwheel request: the rack does not move
        a = car.cycle(measured=math.radians(12.0), hw_deg=45.0)
        assert math.degrees(a) == pytest.approx(12.0)
        assert car.rack.status == RackStatus.NO_COMMAND
    car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 5.0, "Cmd_Mode": 0})  # Init: no steering request
    assert math.degrees(car.cycle(hw_deg=45.0)) == pytest.approx(12.0)


def test_commands_are_rate_and_angle_limited_at_the_racks_own_speed(car: Car) -> None:
    car.rack.update(0.0)
    step = math.degrees(steering_limits.rate_limit(30.0) * DT)
    lim = math.degrees(steering_limits.angle_limit(30.0))
    prev = 0.0
    for k in range(60):  # a 40 deg command at 30 m/s (the signal's maximum)
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 40.0, "Cmd_Mode": 1})
        a = math.degrees(car.cycle())
        if k >= 1:  # usable from the 2nd frame (MinOkStateInit)
            assert car.rack.status == RackStatus.FOLLOW_COMMAND
        assert a - prev <= step + 1e-9 and a <= lim + 1e-9
        prev = a
    assert prev == pytest.approx(lim)
    assert car.rack.monitor_limited >= 59


def test_without_a_speed_the_smallest_limits(car: Car) -> None:
    car.rack.update(0.0)
    for _ in range(3):
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 40.0, "Cmd_Mode": 1})
        a = car.cycle(vx=None)
    assert math.degrees(a) == pytest.approx(math.degrees(min(steering_limits.RATE_MAX) * DT * 2))


def test_silent_ecu_hold_then_the_handwheel_inside_the_envelope(car: Car) -> None:
    car.rack.update(0.0)
    for _ in range(10):
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 2.0, "Cmd_Mode": 1})
        car.cycle(vx=20.0)
    for _ in range(3):  # ECU silent: hold
        assert math.degrees(car.cycle(vx=20.0, hw_deg=10.0)) == pytest.approx(2.0)
        assert car.rack.status == RackStatus.HOLD_LAST
    env = math.degrees(envelope_angle(car.rack.vehicle, car.rack.box, 20.0))
    for _ in range(50):
        a = math.degrees(car.cycle(vx=20.0, hw_deg=10.0))
        assert car.rack.status == RackStatus.FOLLOW_HANDWHEEL
        assert a <= env + 1e-9  # the driver's 10 deg are not passed through
    assert a == pytest.approx(env)
    assert car.rack.cmd_losses == 1
    for _ in range(car.rack.hold_cycles + 2):  # handwheel lost too: hold
        b = math.degrees(car.cycle(vx=20.0, hw_deg=None))
    assert b == pytest.approx(a) and car.rack.status == RackStatus.FAULT


def test_second_sender_latches_the_commands_off_until_reset(car: Car) -> None:
    car.rack.update(0.0)
    for _ in range(5):
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 1.0, "Cmd_Mode": 1})
        car.cycle()
    attacker = FrameCodec(MSG_CMD, DB)
    attacker._tx_counter = car.codec[MSG_CMD]._tx_counter  # sniffed: the next counter
    held = []
    for _ in range(20):  # the attacker sends the same counter, a larger angle
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 1.0, "Cmd_Mode": 1})
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 30.0, "Cmd_Mode": 1}, codec=attacker)
        held.append(math.degrees(car.cycle(hw_deg=1.0)))
    assert car.rack.latched and car.rack.latch_count == 1
    assert car.rack.status == RackStatus.SECOND_SENDER_LATCHED
    assert car.rack.ignored_commands >= 18 and car.rack.second_sender_seen >= 20
    assert max(held) <= 1.0 + 1e-9  # never followed the 30 deg
    car.rack.reset_latch()
    for _ in range(12):  # the attacker gone, the ECU's frames alone
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 1.5, "Cmd_Mode": 1})
        a = car.cycle()
    assert car.rack.status == RackStatus.FOLLOW_COMMAND and math.degrees(a) == pytest.approx(1.5)


def test_ecu_status_second_sender_flag_latches(car: Car) -> None:
    car.rack.update(0.0)
    for _ in range(3):
        car.tx(MSG_STATUS, {"St_Mode": 1, "St_SecondSender": 1})
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 3.0, "Cmd_Mode": 1})
        car.cycle()
    assert car.rack.latched


def test_a_lower_angle_limit_is_reached_at_the_rate_limit(car: Car) -> None:
    car.rack.update(0.0)
    for _ in range(80):  # at 5 m/s up to 30 deg
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 30.0, "Cmd_Mode": 1})
        a = math.degrees(car.cycle(vx=5.0))
    assert a == pytest.approx(30.0)
    step = math.degrees(steering_limits.rate_limit(40.0) * DT)
    for _ in range(60):  # the speed (or a spoofed one) jumps to 40 m/s: no jump of the rack
        car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 30.0, "Cmd_Mode": 1})
        b = math.degrees(car.cycle(vx=40.0))
        assert a - b <= step + 1e-9
        a = b
    assert a == pytest.approx(math.degrees(steering_limits.angle_limit(40.0)))
