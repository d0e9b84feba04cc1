"""The car side of the steer-by-wire network as CAN nodes: handwheel unit, sensor unit, rack.

Each node is a small class on its own python-can bus, transmitting E2E-protected frames through
:class:`gcmpc_fmu.can.dbc.FrameCodec` (clamped, never NaN) and, for the rack, receiving through
the same :class:`gcmpc_fmu.can.rx.Inbox` as the ECU. SI units at the Python side, DBC units on
the bus; ISO 8855 signs. The handwheel frame carries handwheel degrees (``Hw_Angle``) and the
driver's road-wheel request (``Hw_DriverRwaReq`` = handwheel / steering ratio).

The rack actuator (:class:`RackActuator`) does not trust the ECU. Its rule, by the age of the
last usable, non-Init command in rack cycles (:data:`RackStatus`, from the DBC value table):

* ``NO_COMMAND`` (start-up, no usable command yet): hold the measured angle;
* ``FOLLOW_COMMAND`` (a usable command this cycle): apply it through the rack's own monitor;
* ``HOLD_LAST`` (age 1 .. ``hold_cycles``): hold the last applied angle (real-time jitter);
* ``FOLLOW_HANDWHEEL`` (older: the ECU is silent): follow the driver's request clipped to the
  steady-state envelope angle at the rack's own speed
  (:func:`gcmpc_fmu.can.safe_state.envelope_angle`) at the table's rate;
* ``SECOND_SENDER_LATCHED``: someone else sends on the command identifier (the ECU's
  ``St_SecondSender``, or ``second_sender_events`` command frames inside the last
  ``second_sender_window`` cycles with a correct CRC but a repeated / out-of-sequence counter):
  every command is ignored until :meth:`RackActuator.reset_latch` and then ``clean_cycles``
  cycles in a row (default: the E2E window, 10) without evidence or a surplus frame; the rack
  follows the handwheel as when the ECU is silent. Before the latch: a cycle with more command
  frames than the ECU can have sent (one per period, plus one late frame within ``hold_cycles``
  after a cycle without any) follows none of them (``surplus_cycles``; held as on a lost frame),
  so an impostor sending the ECU's next counter is not followed while the evidence (the ECU's
  next frame, now repeated) builds.
  With authentication only verified frames are evidence (a sender holding the key): frames that
  fail verification cannot steer, are counted (``auth_refused``) and do not cost the assistance;
* ``FAULT`` (no usable handwheel either, when the rule needs it: none for ``hold_cycles``,
  E2E invalid, or the newest frame reports its own sensor failed, ``Hw_SensorOk`` = 0): hold
  the applied angle, bounded by the envelope angle at the rack's own speed (a rack outside it,
  because the speed rose, comes back at the rate limit; never toward the failed sensor's value).

The rack's monitor bounds every applied angle by the speed-dependent angle and rate limits of
:mod:`gcmpc_fmu.steering_limits` at the speed of the motion frames the rack receives itself (no
usable speed for ``speed_fresh_cycles``: the smallest limits of the tables).
"""

from __future__ import annotations

import math
from collections import deque

import can
from cantools.database.can import Database

from gcmpc_fmu import steering_limits
from gcmpc_fmu.can.dbc import (
    MSG_CMD,
    MSG_DIAG,
    MSG_FEEDBACK,
    MSG_HANDWHEEL,
    MSG_MOTION,
    MSG_STATUS,
    FrameCodec,
    choices_enum,
    load_dbc,
)
from gcmpc_fmu.can.e2e import E2EConfig, E2EStatus
from gcmpc_fmu.can.rx import Inbox
from gcmpc_fmu.can.safe_state import envelope_angle
from gcmpc_fmu.can.secoc import SecOcConfig
from gcmpc_fmu.can.tx import TxPort
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams


class HandwheelUnit:
    """Publishes ``SBW_Handwheel``: handwheel angle / rate, driver torque, the driver's request."""

    def __init__(self, bus: can.BusABC, db: Database | None = None,
                 secoc: SecOcConfig | None = None) -> None:
        self.bus = bus
        self.codec = FrameCodec(MSG_HANDWHEEL, db)
        self.tx = TxPort(bus, secoc, self.codec.db)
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
        self.tx.send(self.codec, data)
        return data


class SensorUnit:
    """Publishes ``SBW_VehicleMotion``: vx, vy [m/s], yaw rate [rad/s], ay [m/s^2]."""

    def __init__(self, bus: can.BusABC, db: Database | None = None,
                 secoc: SecOcConfig | None = None) -> None:
        self.bus = bus
        self.codec = FrameCodec(MSG_MOTION, db)
        self.tx = TxPort(bus, secoc, self.codec.db)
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
        self.tx.send(self.codec, data)
        return data


RackStatus = choices_enum("RackStatus", MSG_FEEDBACK, "Fb_Status")


class RackActuator:
    """Receives the command, the handwheel and the motion; applies; publishes the feedback."""

    def __init__(
        self,
        bus: can.BusABC,
        db: Database | None = None,
        e2e: E2EConfig | None = None,
        period: float = 0.02,
        hold_cycles: int = 5,
        vehicle: VehicleParams | None = None,
        box: UncertaintyBox | None = None,
        speed_fresh_cycles: int = 5,
        second_sender_events: int = 2,
        secoc: SecOcConfig | None = None,
        second_sender_window: int = 250,
        clean_cycles: int | None = None,
    ) -> None:
        if hold_cycles < 0 or speed_fresh_cycles < 0 or second_sender_events < 1:
            raise ValueError("hold_cycles, speed_fresh_cycles >= 0 and second_sender_events >= 1")
        if second_sender_window < 1 or (clean_cycles is not None and clean_cycles < 0):
            raise ValueError("second_sender_window >= 1 and clean_cycles >= 0")
        if not period > 0:
            raise ValueError("period must be positive")
        self.bus = bus
        self.db = db or load_dbc()
        self.inbox = Inbox(
            receives=(MSG_CMD, MSG_HANDWHEEL, MSG_STATUS, MSG_MOTION),
            sends=(MSG_FEEDBACK,),
            ignores=(MSG_DIAG,),
            db=self.db,
            e2e=e2e,
            secoc=secoc,
        )
        self.tx = FrameCodec(MSG_FEEDBACK, self.db)
        self.port = TxPort(bus, secoc, self.db)
        self.period = period
        self.hold_cycles = hold_cycles
        self.vehicle = vehicle or VehicleParams()
        self.box = box or UncertaintyBox()
        self.speed_fresh_cycles = speed_fresh_cycles
        self.second_sender_events = second_sender_events
        self.second_sender_window = second_sender_window  # rack cycles of evidence memory
        self.status = RackStatus.NO_COMMAND
        self.applied_angle: float | None = None
        self.command_age: int | None = None  # cycles since the last usable command
        self.cmd_losses = 0
        self.new_commands = 0  # usable commands taken in the last :meth:`update`
        self.measured: float | None = None  # rad, last angle published as feedback
        self.latched = False
        self.latch_count = 0  # times the second-sender latch engaged
        self.ignored_commands = 0  # usable commands ignored while latched
        self.second_sender_seen = 0  # evidence events (foreign frames on the command ID)
        self.monitor_limited = 0  # cycles the rack's monitor changed the angle
        self.auth_refused = 0  # command frames refused by authentication (forged, replayed)
        self.surplus_cycles = 0  # cycles with more command frames than periods (not followed)
        # after reset_latch: clean cycles (no evidence, no surplus) needed before commands count
        self.clean_cycles = (self.inbox.get(MSG_CMD).receiver.config.window_size
                             if clean_cycles is None else clean_cycles)
        self._clean_left = 0  # clean cycles still needed (0: no reset pending)
        self._evidence: deque[int] = deque()  # evidence per cycle, last second_sender_window
        self._evidence_sum = 0
        # cycles in which a late command frame may still arrive with the next one (a run of
        # frames each one period late after a cycle without any), at most hold_cycles
        self._late_credit = 0
        self._limited = False
        self._cmd_statuses: list[E2EStatus] = []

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
                "Fb_MonitorLimited": int(self._limited),
                "Fb_SecondSender": min(self.second_sender_seen, 255),
            },
            fallback={"Fb_RoadWheelAngle": math.degrees(self.measured or 0.0)},
        )
        self.port.send(self.tx, data)
        return data

    def reset_latch(self) -> None:
        """Service reset of the second-sender latch (e.g. an ignition cycle). The evidence is
        cleared; the latch opens after ``clean_cycles`` cycles in a row without evidence or a
        surplus command frame (any restarts the count), so a second sender that is still
        there never steers in between."""
        self._evidence.clear()
        self._evidence_sum = 0
        if self.latched:
            self._clean_left = self.clean_cycles
            if self._clean_left == 0:
                self.latched = False

    def _speed(self) -> float:
        mot = self.inbox.get(MSG_MOTION)
        if mot.last is None or mot.age is None or mot.age > self.speed_fresh_cycles \
                or not mot.last.signals["Mot_SensorOk"]:
            return math.inf  # unknown speed: the smallest limits of the tables
        return float(mot.last.signals["Mot_Vx"])

    def _surplus(self) -> bool:
        """More command frames (correct CRC) this cycle than the ECU can have sent: one per
        period, plus one late frame if a cycle without any came at most ``hold_cycles``
        cycles ago and no cycle since brought two (a frame is at most one period late, so a
        run of late frames arrives one per cycle and catches up with two). The newest of them
        may be a second sender's, so none of this cycle's commands is followed (they are held,
        as on a lost frame)."""
        sts = [s for s in self._cmd_statuses if s is not E2EStatus.WRONGCRC]
        n = len(sts)
        available = 1 + int(self._late_credit > 0)
        if n == 0:
            self._late_credit = self.hold_cycles
        elif n >= available:
            self._late_credit = 0
        elif sts[0] in (E2EStatus.OK, E2EStatus.OKSOMELOST):  # maybe a late one: the run goes on
            self._late_credit -= 1
        else:  # a first frame, a repeated or out-of-sequence counter: no credit
            self._late_credit = 0
        return n > available

    def _second_sender_evidence(self) -> int:
        """Foreign frames on the command ID this cycle: correct CRC, counter repeated or out of
        sequence (a second sender interleaving its own counter with the ECU's)."""
        st = self.inbox.get(MSG_STATUS)
        n = sum(1 for s in self._cmd_statuses
                if s in (E2EStatus.REPEATED, E2EStatus.WRONGSEQUENCE))
        if self.inbox.secoc is not None:
            # authenticated: only frames that verified count (a sender with the key); frames
            # that fail verification are counted by the inbox and ignored, and cannot steer
            self.auth_refused += self.inbox.get(MSG_CMD).auth_failures
            return n
        if st.fresh and st.last is not None and st.last.signals["St_SecondSender"]:
            n += 1
        return n

    def update(self, measured: float | None = None) -> float:
        """One rack cycle: check what arrived, apply the rule and the monitor; return the angle
        [rad]. ``measured``: the rack's measured angle now (default: the last one published)."""
        if measured is not None and math.isfinite(measured):
            self.measured = measured
        cmd = self.inbox.get(MSG_CMD)
        n_frames = len(cmd.queue)
        self.inbox.process_cycle()
        rs = cmd.receiver.recent_statuses  # the statuses of this cycle's command frames
        self._cmd_statuses = ([rs[-1]] if n_frames == 1 else
                              list(rs)[-n_frames:] if n_frames else [])
        surplus = self._surplus()
        self.surplus_cycles += int(surplus)
        ev = self._second_sender_evidence()
        self.second_sender_seen += ev
        self._evidence.append(ev)
        self._evidence_sum += ev
        if len(self._evidence) > self.second_sender_window:
            self._evidence_sum -= self._evidence.popleft()
        if self._clean_left:  # after a reset: open only after a clean window
            if ev or surplus:
                self._clean_left = self.clean_cycles
            else:
                self._clean_left -= 1
                if self._clean_left == 0:  # open, with a clean memory
                    self.latched = False
                    self._evidence.clear()
                    self._evidence_sum = 0
        if not self.latched and self._evidence_sum >= self.second_sender_events:
            self.latched = True
            self.latch_count += 1
        hw = self.inbox.get(MSG_HANDWHEEL)
        took = cmd.fresh and cmd.last is not None and int(cmd.last.signals["Cmd_Mode"]) != 0
        if took and self.latched:
            self.ignored_commands += 1
            took = False
        elif took and surplus:
            took = False
        self.new_commands = int(took)
        if took:
            self.command_age = 0
        elif self.command_age is not None:
            self.command_age += 1
            if self.command_age == self.hold_cycles + 1:
                self.cmd_losses += 1
        vx = self._speed()
        start = self.applied_angle if self.applied_angle is not None else self.measured
        if took and cmd.last is not None:
            target: float | None = math.radians(cmd.last.signals["Cmd_RoadWheelAngle"])
            self.status = RackStatus.FOLLOW_COMMAND
        elif self.latched or (self.command_age is not None
                              and self.command_age > self.hold_cycles):
            env = envelope_angle(self.vehicle, self.box, vx, steering_limits.ANGLE_MAX)
            if (hw.fresh or (hw.valid and hw.age is not None and hw.age <= self.hold_cycles)) \
                    and hw.last is not None and hw.last.signals["Hw_SensorOk"]:
                req = math.radians(hw.last.signals["Hw_DriverRwaReq"])
                target = min(max(req, -env), env)
                self.status = (RackStatus.SECOND_SENDER_LATCHED if self.latched
                               else RackStatus.FOLLOW_HANDWHEEL)
            else:
                # no usable driver request (lost, invalid, or its own sensor reports a
                # failure): hold the applied angle, never beyond the envelope angle at the
                # rack's own speed (reached at the rate limit if the speed rises)
                target = None if start is None else min(max(start, -env), env)
                self.status = RackStatus.FAULT
        elif self.command_age is not None:
            target = None
            self.status = RackStatus.HOLD_LAST
        else:
            target = None
            self.status = RackStatus.NO_COMMAND
        angle = self._monitor(target, start, vx)
        self.applied_angle = angle
        return angle

    def _monitor(self, target: float | None, start: float | None, vx: float) -> float:
        """The rack's own limits: hold (``target`` None), else rate- and angle-limited."""
        if start is None or not math.isfinite(start):
            start = 0.0  # nothing known of the rack's angle: centred
        if target is None or not math.isfinite(target):
            self._limited = False
            return start
        step = steering_limits.rate_limit(vx) * self.period
        lim = steering_limits.angle_limit(vx)
        # the angle limit bounds the target; the rate limit then moves there without a jump
        # (a rack beyond a lower limit, after a speed increase, comes back at the rate limit)
        angle = min(max(min(max(target, -lim), lim), start - step), start + step)
        self._limited = abs(angle - target) > 1e-12
        self.monitor_limited += int(self._limited)
        return angle

    def ecu_status(self) -> dict[str, float] | None:
        """The last valid ``SBW_EcuStatus`` signals (None before the first)."""
        st = self.inbox.get(MSG_STATUS)
        return dict(st.last.signals) if st.valid and st.last is not None else None

    def last_command(self) -> dict[str, float] | None:
        cmd = self.inbox.get(MSG_CMD)
        return dict(cmd.last.signals) if cmd.last is not None else None
