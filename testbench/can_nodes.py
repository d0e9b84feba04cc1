"""The car side of the steer-by-wire network as CAN nodes: handwheel unit, sensor unit, rack.

Each node is a small class on its own python-can bus, transmitting E2E-protected frames through
:class:`gcmpc_fmu.can.dbc.FrameCodec` (clamped, never NaN) and, for the rack, receiving through
the same :class:`gcmpc_fmu.can.rx.Inbox` as the ECU. SI units at the Python side, DBC units on
the bus; ISO 8855 signs.

Rack actuator fallback rule (``RackActuator.applied``), by the age of the last valid,
non-Init command in rack cycles:

* age 0 (a valid command arrived this cycle): apply it (``FollowCommand``);
* age 1 .. ``hold_cycles``: hold the last valid command (``HoldLast``): real-time jitter;
* older, or no command ever: follow the driver's road-wheel request from the handwheel frame
  through the rack's own rate limit ``follow_rate``, starting from the last applied (or, at
  start-up, the last measured) angle (``FollowHandwheel``; ``NoCommand`` before
  the first command);
* and no valid handwheel either: hold the last applied angle (``Fault``).
"""

from __future__ import annotations

import math
from enum import IntEnum

import can
from cantools.database.can import Database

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
from gcmpc_fmu.can.e2e import E2EConfig
from gcmpc_fmu.can.rx import Inbox


def _send(bus: can.BusABC, frame_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))


class HandwheelUnit:
    """Publishes ``SBW_Handwheel``: handwheel angle / rate, driver torque, the driver's request."""

    def __init__(self, bus: can.BusABC, db: Database | None = None) -> None:
        self.bus = bus
        self.codec = FrameCodec(MSG_HANDWHEEL, db)
        self.clamped = 0

    def send(
        self,
        handwheel_angle: float,
        handwheel_rate: float,
        delta_driver: float,
        driver_torque: float = 0.0,
        hands_on: bool = True,
        sensor_ok: bool = True,
    ) -> bytes:
        """Angles [rad], rate [rad/s], torque [Nm]; returns the frame sent."""
        data, changed = self.codec.encode(
            {
                "Hw_Angle": math.degrees(handwheel_angle),
                "Hw_Rate": math.degrees(handwheel_rate),
                "Hw_DriverRwaReq": math.degrees(delta_driver),
                "Hw_DriverTorque": driver_torque,
                "Hw_HandsOn": int(hands_on),
                "Hw_SensorOk": int(sensor_ok),
            }
        )
        self.clamped += bool(changed)
        _send(self.bus, self.codec.frame_id, data)
        return data


class SensorUnit:
    """Publishes ``SBW_VehicleMotion``: vx, vy [m/s], yaw rate [rad/s], ay [m/s^2]."""

    def __init__(self, bus: can.BusABC, db: Database | None = None) -> None:
        self.bus = bus
        self.codec = FrameCodec(MSG_MOTION, db)
        self.clamped = 0

    def send(self, vx: float, vy: float, r: float, ay: float, sensor_ok: bool = True) -> bytes:
        data, changed = self.codec.encode(
            {
                "Mot_Vx": vx,
                "Mot_Vy": vy,
                "Mot_YawRate": r,
                "Mot_LatAccel": ay,
                "Mot_SensorOk": int(sensor_ok),
            }
        )
        self.clamped += bool(changed)
        _send(self.bus, self.codec.frame_id, data)
        return data


class RackStatus(IntEnum):
    """Values of ``Fb_Status`` (DBC value table)."""

    FOLLOW_COMMAND = 0
    HOLD_LAST = 1
    FOLLOW_HANDWHEEL = 2
    NO_COMMAND = 3
    FAULT = 4


class RackActuator:
    """Receives the command (and the handwheel, for its fallback), publishes the feedback."""

    def __init__(
        self,
        bus: can.BusABC,
        db: Database | None = None,
        e2e: E2EConfig | None = None,
        period: float = 0.02,
        hold_cycles: int = 5,
        follow_rate: float = math.radians(40.0),
    ) -> None:
        if hold_cycles < 0:
            raise ValueError(f"hold_cycles must be >= 0, got {hold_cycles}")
        if not (period > 0 and follow_rate > 0):
            raise ValueError("period and follow_rate must be positive")
        self.bus = bus
        self.db = db or load_dbc()
        self.inbox = Inbox(
            receives=(MSG_CMD, MSG_HANDWHEEL, MSG_STATUS),
            sends=(MSG_FEEDBACK,),
            ignores=(MSG_MOTION, MSG_DIAG),
            db=self.db,
            e2e=e2e,
        )
        self.tx = FrameCodec(MSG_FEEDBACK, self.db)
        self.period = period
        self.hold_cycles = hold_cycles
        self.follow_rate = follow_rate
        self.status = RackStatus.NO_COMMAND
        self.applied_angle: float | None = None
        self.command_age: int | None = None  # cycles since the last valid command
        self.cmd_losses = 0
        self.new_commands = 0  # valid commands taken in the last :meth:`update`
        self.measured: float | None = None  # rad, last angle published as feedback

    def poll(self, timeout: float = 0.0) -> int:
        return self.inbox.drain(self.bus, timeout)

    def send_feedback(self, delta_actual: float) -> bytes:
        """Publish the measured road-wheel angle [rad] and the rule currently followed."""
        cmd = self.inbox.get(MSG_CMD).receiver
        self.measured = delta_actual if math.isfinite(delta_actual) else self.measured
        data, _ = self.tx.encode(
            {
                "Fb_RoadWheelAngle": math.degrees(delta_actual),
                "Fb_Status": int(self.status),
                "Fb_CmdLossCount": min(self.cmd_losses, 255),
                "Fb_CmdE2eErrors": min(cmd.counters.errors, 255),
            }
        )
        _send(self.bus, self.tx.frame_id, data)
        return data

    def update(self) -> float:
        """One rack cycle: check what arrived, apply the fallback rule; return the angle [rad]."""
        self.inbox.process_cycle()
        cmd = self.inbox.get(MSG_CMD)
        hw = self.inbox.get(MSG_HANDWHEEL)
        took = cmd.fresh and cmd.valid and cmd.last is not None
        if took and cmd.last is not None and int(cmd.last.signals["Cmd_Mode"]) == 0:
            took = False  # an Init command is no steering request
        self.new_commands = int(took)
        if took:
            self.command_age = 0
        elif self.command_age is not None:
            self.command_age += 1
            if self.command_age == self.hold_cycles + 1:
                self.cmd_losses += 1
        if took and cmd.last is not None:
            angle = math.radians(cmd.last.signals["Cmd_RoadWheelAngle"])
            self.status = RackStatus.FOLLOW_COMMAND
        elif self.command_age is not None and self.command_age <= self.hold_cycles:
            angle = self.applied_angle if self.applied_angle is not None else 0.0
            self.status = RackStatus.HOLD_LAST
        elif hw.valid and hw.last is not None:
            target = math.radians(hw.last.signals["Hw_DriverRwaReq"])
            prev = self.applied_angle if self.applied_angle is not None else self.measured
            if prev is None:
                prev = target
            step = self.follow_rate * self.period
            angle = min(max(target, prev - step), prev + step)
            self.status = (
                RackStatus.NO_COMMAND if self.command_age is None else RackStatus.FOLLOW_HANDWHEEL
            )
        else:
            angle = self.applied_angle if self.applied_angle is not None else 0.0
            self.status = RackStatus.FAULT
        self.applied_angle = angle
        return angle

    def ecu_status(self) -> dict[str, float] | None:
        """The last valid ``SBW_EcuStatus`` signals (None before the first)."""
        st = self.inbox.get(MSG_STATUS)
        return dict(st.last.signals) if st.valid and st.last is not None else None

    def last_command(self) -> dict[str, float] | None:
        cmd = self.inbox.get(MSG_CMD)
        return dict(cmd.last.signals) if cmd.last is not None else None
