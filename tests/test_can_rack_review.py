"""The rack node against the CAN safety review (canrev): a handwheel that reports its own sensor
failed, a speed that goes stale, a second sender sending the ECU's next counter (every cycle or
spaced), and the service reset of the latch while the second sender is still there.

Deterministic (no random draws): the frames are written by hand, as in tests/test_can_rack.py.
Angles in the DBC's degrees on the bus, radians from ``RackActuator.update``; ISO 8855 signs."""

from __future__ import annotations

import math

import can
import pytest
from test_can_rack import DB, DT  # DT [s]: the rack's period
from test_can_rack import Car as RackCar

from gcmpc_fmu import steering_limits
from gcmpc_fmu.can.dbc import MSG_CMD, MSG_STATUS, FrameCodec
from gcmpc_fmu.can.safe_state import envelope_angle
from testbench.can_nodes import RackStatus


class Car(RackCar):
    """tests/test_can_rack.py's rack on a virtual bus, its cycle in deg."""

    def cycle(self, *args, **kwargs) -> float:  # type: ignore[override]
        return math.degrees(super().cycle(*args, **kwargs))


@pytest.fixture
def car():
    c = Car(hold_cycles=3)
    c.rack.update(0.0)
    yield c
    c.close()


def _env_deg(car: Car, vx: float) -> float:
    return math.degrees(envelope_angle(car.rack.vehicle, car.rack.box, vx,
                                       steering_limits.ANGLE_MAX))


# --- finding: FollowHandwheel with a handwheel that reports its own sensor failed ---------------

def test_silent_ecu_and_a_failed_handwheel_sensor_hold_not_follow(car: Car) -> None:
    """canrev r1: ECU silent at 5 m/s, the HWU sends Hw_SensorOk = 0 with -30 deg."""
    for _ in range(10):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    for _ in range(40):
        a = car.cycle(vx=5.0, hw_deg=-30.0, hw_ok=0)
        assert a == pytest.approx(0.0)
    assert car.rack.status == RackStatus.FAULT


def test_handwheel_sensor_failing_while_followed_holds_the_last_angle(car: Car) -> None:
    for _ in range(10):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    for _ in range(60):  # ECU silent: the rack follows the driver's 10 deg (inside 35 deg)
        a = car.cycle(vx=5.0, hw_deg=10.0)
    assert car.rack.status == RackStatus.FOLLOW_HANDWHEEL and a == pytest.approx(10.0)
    for _ in range(20):  # the sensor reports a failure and a garbage -30 deg: hold 10 deg
        b = car.cycle(vx=5.0, hw_deg=-30.0, hw_ok=0)
        assert car.rack.status == RackStatus.FAULT and b == pytest.approx(10.0)
    for _ in range(3):  # the sensor recovers: the driver's request again
        b = car.cycle(vx=5.0, hw_deg=9.0)
    assert car.rack.status == RackStatus.FOLLOW_HANDWHEEL and b == pytest.approx(9.0)


def test_fault_hold_comes_inside_the_envelope_when_the_speed_rises(car: Car) -> None:
    for _ in range(10):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    for _ in range(60):
        a = car.cycle(vx=5.0, hw_deg=20.0)
    assert a == pytest.approx(20.0)
    env40 = _env_deg(car, 40.0)
    step = math.degrees(steering_limits.rate_limit(40.0) * DT)
    for _ in range(60):  # handwheel sensor failed, and the car is at 40 m/s now
        b = car.cycle(vx=40.0, hw_deg=20.0, hw_ok=0)
        assert car.rack.status == RackStatus.FAULT
        assert a - step - 1e-9 <= b <= a + 1e-9  # toward the envelope, at the rate limit
        a = b
    assert a == pytest.approx(env40)


# --- finding: the rack's speed never going stale (mutation M5 survived) -------------------------

def test_a_speed_that_stops_arriving_gives_the_smallest_limits(car: Car) -> None:
    for _ in range(60):  # 30 deg at 5 m/s (angle limit 35 deg there)
        car.cmd(30.0)
        a = car.cycle(vx=5.0)
    assert a == pytest.approx(30.0)
    small_step = math.degrees(min(steering_limits.RATE_MAX) * DT)
    small_lim = math.degrees(min(steering_limits.ANGLE_LIMIT))
    n = car.rack.speed_fresh_cycles
    for k in range(80):  # the motion frames stop; the command stays 30 deg
        car.cmd(30.0)
        b = car.cycle(vx=None)
        assert car.rack.status == RackStatus.FOLLOW_COMMAND
        if k < n:  # the last speed is still fresh: the 5 m/s limits
            assert b == pytest.approx(30.0)
        else:  # stale: the smallest limits, reached at the smallest rate
            assert b == pytest.approx(max(a - small_step, small_lim))
        a = b
    assert a == pytest.approx(small_lim)


# --- finding: the rack alone follows a next-counter impostor; spaced attacks never latch it ----

def _next_counter_attack(car: Car, spacing: int, cycles: int, ecu_deg: float = 0.0,
                         attack_deg: float = 30.0) -> list[tuple[RackStatus, float, float]]:
    """canrev r5: after each ECU frame, every ``spacing`` cycles, an impostor sends the ECU's
    next counter (sniffed) with ``attack_deg``. Returns (status, last command [deg], applied
    [deg]) per cycle."""
    att = FrameCodec(MSG_CMD, DB)
    out = []
    for k in range(cycles):
        car.cmd(ecu_deg)
        if k % spacing == 0:
            att._tx_counter = car.codec[MSG_CMD]._tx_counter
            car.cmd(attack_deg, codec=att)
        a = car.cycle(vx=5.0)
        last = car.rack.last_command()
        out.append((car.rack.status, last["Cmd_RoadWheelAngle"] if last else math.nan, a))
    return out


@pytest.mark.parametrize("spacing", [1, 3, 10])
def test_next_counter_impostor_is_never_followed_and_latches(car: Car, spacing: int) -> None:
    for _ in range(5):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    log = _next_counter_attack(car, spacing, 100)
    followed = [k for k, (st, cmd, _) in enumerate(log)
                if st == RackStatus.FOLLOW_COMMAND and cmd > 1.0]
    assert followed == [], f"spacing {spacing}: followed the impostor in cycles {followed}"
    assert max(a for *_, a in log) <= 1.0 + 1e-9  # the ECU's 0 deg or the driver's 1 deg
    assert car.rack.latched and car.rack.latch_count == 1
    first = next(k for k, (st, *_) in enumerate(log) if st == RackStatus.SECOND_SENDER_LATCHED)
    assert first <= spacing + 1  # the second attack's evidence at the latest


def test_late_ecu_frames_are_followed_and_not_evidence(car: Car) -> None:
    """A frame at most one period late comes with the next one (0 then 2 frames, also twice in
    a row): the ECU alone; no surplus, no latch, the newest command followed."""
    for _ in range(5):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    late = [k % 7 in (0, 1) for k in range(200)]  # frame 0 (mod 7) late, and the next one too
    for k in range(200):
        sent = ([0.01 * (k - 1)] if k and late[k - 1] else []) + ([] if late[k] else [0.01 * k])
        for d in sent:  # the late frame first (order kept)
            car.cmd(d)
        a = car.cycle(vx=5.0)
        if sent:
            assert car.rack.status == RackStatus.FOLLOW_COMMAND and a == pytest.approx(sent[-1])
    assert car.rack.surplus_cycles == 0 and car.rack.second_sender_seen == 0
    assert not car.rack.latched


def test_a_duplicated_ecu_frame_is_held_once_and_does_not_latch(car: Car) -> None:
    """A frame received twice (CAN's double reception) is one evidence event; two of them
    further apart than the evidence memory do not latch."""
    for _ in range(5):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    window = car.rack.second_sender_window
    for k in range(2 * window + 20):
        data = car.tx(MSG_CMD, {"Cmd_RoadWheelAngle": 2.0, "Cmd_Mode": 1})
        dup = k in (10, window + 15)
        if dup:
            car.bus.send(can.Message(arbitration_id=car.codec[MSG_CMD].frame_id, data=data,
                                     is_extended_id=False))
        car.cycle(vx=5.0)
        assert car.rack.status == (RackStatus.HOLD_LAST if dup else RackStatus.FOLLOW_COMMAND)
    assert car.rack.second_sender_seen == 2 and car.rack.surplus_cycles == 2
    assert not car.rack.latched


# --- finding: after reset_latch the rack follows again while the second sender is still there -

def _latch_with_impostor(car: Car, spacing: int = 3) -> None:
    for _ in range(5):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    _next_counter_attack(car, spacing, 30)
    assert car.rack.latched


@pytest.mark.parametrize("spacing", [1, 3, 10])
def test_reset_with_the_impostor_still_there_stays_latched(car: Car, spacing: int) -> None:
    _latch_with_impostor(car, spacing)
    car.rack.reset_latch()
    # the last attack in the last cycle of the log
    log = _next_counter_attack(car, spacing, spacing * max(6, 30 // spacing) + 1, ecu_deg=0.5)
    statuses = {st for st, *_ in log}
    assert statuses == {RackStatus.SECOND_SENDER_LATCHED}, statuses
    assert car.rack.latched and max(a for *_, a in log) <= 1.0 + 1e-9
    n = car.rack.clean_cycles
    for k in range(n + 3):  # the impostor gone: the ECU alone, a clean window, then follow
        car.cmd(0.5)
        a = car.cycle(vx=5.0)
        if k == 0:  # the ECU's frame after the last attack repeats the impostor's counter
            continue
        if k < n:
            assert car.rack.status == RackStatus.SECOND_SENDER_LATCHED, k
        else:
            assert car.rack.status == RackStatus.FOLLOW_COMMAND, k
    assert a == pytest.approx(0.5) and car.rack.latch_count == 1


def test_reset_while_the_ecu_still_flags_a_second_sender_stays_latched(car: Car) -> None:
    for _ in range(3):
        car.tx(MSG_STATUS, {"St_Mode": 1, "St_SecondSender": 1})
        car.cmd(3.0)
        car.cycle()
    assert car.rack.latched
    car.rack.reset_latch()
    for _ in range(20):
        car.tx(MSG_STATUS, {"St_Mode": 1, "St_SecondSender": 1})
        car.cmd(3.0)
        car.cycle()
        assert car.rack.status == RackStatus.SECOND_SENDER_LATCHED
    for _ in range(car.rack.clean_cycles):
        car.tx(MSG_STATUS, {"St_Mode": 1, "St_SecondSender": 0})
        car.cmd(3.0)
        a = car.cycle()
    assert car.rack.status == RackStatus.FOLLOW_COMMAND and a > 0.0


def test_after_a_lost_ecu_frame_an_impostor_is_followed_at_most_once(car: Car) -> None:
    """The residual of the surplus rule: for ``hold_cycles`` cycles after a cycle without a
    command frame, one extra frame may be the late one, so one impostor frame can be taken
    (within the monitor's limits); its evidence still latches the rack at the next attack."""
    for _ in range(5):
        car.cmd(0.0)
        car.cycle(vx=5.0)
    car.codec[MSG_CMD].encode({"Cmd_RoadWheelAngle": 0.0, "Cmd_Mode": 1})  # lost on the bus
    car.cycle(vx=5.0)
    log = _next_counter_attack(car, 1, 20)
    followed = [k for k, (st, cmd, _) in enumerate(log)
                if st == RackStatus.FOLLOW_COMMAND and cmd > 1.0]
    assert followed == [0]
    step = math.degrees(steering_limits.rate_limit(5.0) * DT)
    assert log[0][2] == pytest.approx(step)  # one rate-limit step toward the 30 deg
    assert car.rack.latched and log[2][0] == RackStatus.SECOND_SENDER_LATCHED
