"""The assistance ECU node: receive and check the inputs, run the controller, send the command.

Every cycle (20 ms) :meth:`EcuNode.step`:

1. E2E-checks everything received since the last cycle (:class:`~gcmpc_fmu.can.rx.Inbox`; a
   frame is *usable* when its E2E profile status is OK, the message's E2E state machine is
   VALID, its signals are in range and its sensor-ok bit is set);
2. chooses the mode (:data:`EcuMode`, from the DBC value table) from the age of the newest usable
   frame of each input (handwheel, vehicle motion, rack feedback):

   * ``INIT``: the handwheel or the motion has never been usable. Command = the rack's measured
     angle from a usable, consistent feedback frame, else the last Init command (the rack does
     not apply Init commands; the rate limiter never starts from them).
   * ``ACTIVE``: handwheel and motion usable this cycle (after a Fault: for ``recover_cycles``
     cycles in a row). Command = the controller's output through the safety monitor.
   * ``DEGRADED``: the controller keeps running, on inputs that are not this cycle's: a lost
     motion frame is replaced by :class:`~gcmpc_fmu.can.predict.MotionPredictor` (the last usable
     state propagated by the vehicle model with the command sent) for up to
     ``motion_fresh_cycles`` while the prediction's uncertainty set (its spread over the tire
     box, widened with the age) keeps its yaw rate within ``spread_r_fraction`` of r_max;
     a lost handwheel frame by the last usable driver request for up to ``handwheel_hold_cycles``;
     a lost feedback changes nothing in the control law (the rate limiter works on the ECU's own
     last command) and is only reported.
   * ``FAULT``: an input older than its window; the safe state (:data:`SafeState`) is
     ``HOLD_DRIVER_REQUEST`` (handwheel lost, motion usable or predicted: the controller keeps
     the envelope on the last driver request), ``ENVELOPE_CLAMP`` (motion lost: controller off,
     the driver's request clipped to the smallest steady-state envelope angle,
     :func:`~gcmpc_fmu.can.safe_state.envelope_angle` of an unknown speed = that of 40 m/s: the
     car may have sped up since its last motion frame, and the rack does the same; at the
     slowest rate of the table) or
     ``HOLD_COMMAND`` (both lost: the last command clipped to that angle). The driver's raw
     request is never passed through.
3. applies :class:`~gcmpc_fmu.can.monitor.AngleRateMonitor` to every command (absolute limit,
   speed-dependent rate limit from the last command sent; NaN never passed on). At the first
   cycle after Init the limiter starts from the rack's angle only when its feedback frame is
   usable (E2E valid, at most ``feedback_fresh_cycles`` old, a rack status that measures) and
   consistent (inside the rack's angle limit at the speed and inside the envelope angle of the
   driver's request), otherwise from the driver's request clipped to the envelope angle: one
   CRC-correct frame (``RxChannel.seen``) is not evidence of the rack's angle;
4. sends ``SBW_RoadWheelCmd`` and ``SBW_EcuStatus`` (and ``SBW_EcuDiag`` every ``diag_every``
   cycles) through the clamping codec.

A command frame the ECU receives was sent by someone else (python-can and SocketCAN do not loop a
node's own frames back): it is counted and flagged (``St_SecondSender`` for
``second_sender_hold`` cycles); the rack's own monitor latches such a sender off.
A controller that raises or returns NaN gives the ``ENVELOPE_CLAMP`` command for that cycle
(solver status "fallback", ``St_SafeState`` EnvelopeClamp for the cycle, counted in
``stats.safe_states`` and ``stats.fallback_cycles``); the node never stops on bad input.
"""

from __future__ import annotations

import contextlib
import gc
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database.can import Database

from gcmpc_fmu import status, steering_limits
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
from gcmpc_fmu.can.e2e import E2EConfig
from gcmpc_fmu.can.monitor import AngleRateMonitor, MonitorConfig
from gcmpc_fmu.can.predict import MotionPredictor
from gcmpc_fmu.can.realtime import (
    ECU_PRIORITY,
    collect_in_slack,
    raise_thread_priority,
    realtime_process,
    restore_thread_priority,
)
from gcmpc_fmu.can.rx import Inbox, RxChannel
from gcmpc_fmu.can.safe_state import envelope_angle
from gcmpc_fmu.can.secoc import SecOcConfig
from gcmpc_fmu.can.tx import TxPort
from gcmpc_fmu.controller import SteeringCommand, SteeringController, VehicleMeasurement
from gcmpc_fmu.envelope import yaw_rate_limit
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

# the solver-status vocabulary of the DBC (gcmpc_fmu.status): name -> bus code and back
SOLVER_CODES = {status.name_of(s): int(s) for s in status.SolverStatus}
SOLVER_NAMES = {code: name for name, code in SOLVER_CODES.items()}


# ECU mode and safe state: the DBC's value tables are the vocabulary
EcuMode = choices_enum("EcuMode", MSG_STATUS, "St_Mode")
SafeState = choices_enum("SafeState", MSG_STATUS, "St_SafeState")
# their members as module constants (an attribute lookup on an Enum class is slow)
_M_INIT, _M_ACTIVE, _M_DEGRADED, _M_FAULT = (EcuMode[n] for n in ("INIT", "ACTIVE", "DEGRADED",
                                                                  "FAULT"))
_S_NONE, _S_HOLD_DRIVER_REQUEST, _S_ENVELOPE_CLAMP, _S_HOLD_COMMAND = (
    SafeState[n] for n in ("NONE", "HOLD_DRIVER_REQUEST", "ENVELOPE_CLAMP", "HOLD_COMMAND"))
# rack rules in which its feedback angle is a measurement the ECU may start from
_RackStatus = choices_enum("RackStatus", MSG_FEEDBACK, "Fb_Status")
_FB_STATUS_OK = frozenset(int(_RackStatus[n]) for n in ("FOLLOW_COMMAND", "HOLD_LAST",
                                                        "FOLLOW_HANDWHEEL", "NO_COMMAND"))
_MODE_NAME = {m: m.name for m in EcuMode}  # member -> name, for the per-cycle counts
_SAFE_NAME = {m: m.name for m in SafeState}


@dataclass(frozen=True)
class EcuConfig:
    """ECU timing, receive, prediction and monitor parameters (SI; windows in cycles).

    ``e2e`` None: every message's E2E parameters from its DBC attributes. ``vehicle`` / ``box``:
    the nominal vehicle and the uncertainty box of the prediction and of the envelope angle (the
    run's; :class:`EcuNode` takes the controller's design values when the controller has them).
    """

    period: float = 0.02  # s
    e2e: E2EConfig | None = None
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    motion_fresh_cycles: int = 8  # predicted motion trusted for this many cycles (160 ms)
    spread_r_fraction: float = 0.2  # ... while its yaw-rate spread <= this x robust r_max
    handwheel_hold_cycles: int = 25  # last driver request held this long in Degraded (0.5 s)
    feedback_fresh_cycles: int = 5  # feedback older than this is reported stale
    recover_cycles: int = 5  # usable inputs in a row before FAULT -> ACTIVE
    diag_every: int = 5  # cycles between SBW_EcuDiag frames (100 ms)
    second_sender_hold: int = 25  # cycles St_SecondSender stays set after a foreign frame
    vehicle: VehicleParams | None = None
    box: UncertaintyBox | None = None
    secoc: SecOcConfig | None = None  # authentication on (see gcmpc_fmu.can.secoc)

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ValueError(f"period must be positive, got {self.period}")
        for name in ("motion_fresh_cycles", "handwheel_hold_cycles", "feedback_fresh_cycles",
                     "recover_cycles"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.diag_every < 1:
            raise ValueError(f"diag_every must be >= 1, got {self.diag_every}")


@dataclass
class EcuStats:
    """What the ECU went through (counts of cycles and of episodes = entries into a mode)."""

    cycles: dict[str, int] = field(default_factory=dict)  # per mode name
    episodes: dict[str, int] = field(default_factory=dict)  # per mode name
    safe_states: dict[str, int] = field(default_factory=dict)  # cycles per safe state
    predicted_cycles: int = 0
    max_prediction_age: int = 0
    handwheel_held_cycles: int = 0
    feedback_stale_cycles: int = 0
    fallback_cycles: int = 0  # controller raised / returned NaN: EnvelopeClamp for the cycle

    def as_dict(self) -> dict[str, object]:
        return {"cycles": dict(self.cycles), "episodes": dict(self.episodes),
                "safe_states": dict(self.safe_states),
                "predicted_cycles": self.predicted_cycles,
                "max_prediction_age": self.max_prediction_age,
                "handwheel_held_cycles": self.handwheel_held_cycles,
                "feedback_stale_cycles": self.feedback_stale_cycles,
                "fallback_cycles": self.fallback_cycles}


@dataclass
class EcuOutput:
    """What one ECU cycle decided (SI)."""

    t: float
    mode: EcuMode  # type: ignore[valid-type]
    delta_cmd: float  # rad, as encoded (before quantization)
    delta_driver: float  # rad, NaN when the handwheel was never valid
    controller: SteeringCommand | None  # None when the controller was not run
    rate_limited: bool = False
    angle_limited: bool = False
    clamped: bool = False
    safe_state: int = 0  # SafeState value
    predicted: bool = False


def _sat(n: int, hi: int = 255) -> int:
    return min(int(n), hi)


class EcuNode:
    """The assistance ECU on one python-can bus."""

    def __init__(
        self,
        bus: can.BusABC,
        controller: SteeringController,
        config: EcuConfig | None = None,
        db: Database | None = None,
    ) -> None:
        self.bus = bus
        self.controller = controller
        self.config = config or EcuConfig()
        self.db = db or load_dbc()
        self.inbox = Inbox(
            receives=(MSG_HANDWHEEL, MSG_MOTION, MSG_FEEDBACK),
            sends=(MSG_CMD, MSG_STATUS, MSG_DIAG),
            db=self.db,
            e2e=self.config.e2e,
            secoc=self.config.secoc,
        )
        self.tx = TxPort(bus, self.config.secoc, self.db)
        spec = getattr(controller, "spec", None)
        self.vehicle: VehicleParams = (self.config.vehicle or getattr(spec, "params", None)
                                       or VehicleParams())
        self.box: UncertaintyBox = (self.config.box or getattr(spec, "box", None)
                                    or UncertaintyBox())
        self.monitor = AngleRateMonitor(self.config.monitor)
        self.predictor = MotionPredictor(self.vehicle, self.box, self.config.period)
        self.tx_cmd = FrameCodec(MSG_CMD, self.db)
        self.tx_status = FrameCodec(MSG_STATUS, self.db)
        self.tx_diag = FrameCodec(MSG_DIAG, self.db)
        self.mode = EcuMode.INIT
        self.safe_state = SafeState.NONE
        self.cycles = 0
        self.controller_errors = 0
        self.tx_clamped = 0
        self.stats = EcuStats()
        self._prev_cmd: float | None = None
        self._hw_data: dict[str, float] | None = None  # newest usable handwheel signals
        self._hw_age = 0  # cycles since they arrived
        self._usable_run = 0
        self._controller_on = False
        self._second_sender_left = 0
        self._started = False  # the first non-Init cycle has set the rate limiter's reference
        self.start_source = ""  # where it came from: "feedback" (the rack) or "driver"
        self._last_solver = "none"
        self.last: EcuOutput | None = None

    # ---------------------------------------------------------------- receive
    def poll(self, timeout: float = 0.0) -> int:
        """Move every frame waiting on the bus into the inbox; return how many."""
        return self.inbox.drain(self.bus, timeout)

    # ---------------------------------------------------------------- one cycle
    def step(self, t: float) -> EcuOutput:
        """One 20 ms cycle at time ``t`` [s]: process the inbox, decide, send."""
        cfg = self.config
        self.inbox.process_cycle()
        by_name = self.inbox.by_name
        hw, mot, fb = by_name[MSG_HANDWHEEL], by_name[MSG_MOTION], by_name[MSG_FEEDBACK]
        # a frame that reports its own sensor failed carries no usable value
        if hw.fresh and hw.last is not None and hw.last.signals["Hw_SensorOk"]:
            self._hw_data = hw.last.signals
            self._hw_age = 0
        elif self._hw_data is not None:
            self._hw_age += 1
        mot_fresh = bool(mot.fresh and mot.last is not None and mot.last.signals["Mot_SensorOk"])
        if mot_fresh:
            assert mot.last is not None
            s = mot.last.signals
            self.predictor.measured(s["Mot_Vx"], s["Mot_Vy"], s["Mot_YawRate"])
        elif self.predictor.age is not None:
            self.predictor.predict(self._prev_cmd if self._prev_cmd is not None else 0.0)
        if self.inbox.second_sender_seen:
            self._second_sender_left = cfg.second_sender_hold
            self.inbox.second_sender_seen = False
        elif self._second_sender_left > 0:
            self._second_sender_left -= 1

        hw_age = self._hw_age if self._hw_data is not None else None
        mot_age = self.predictor.age
        fb_age = fb.age
        hw_ok = hw_age is not None and hw_age <= cfg.handwheel_hold_cycles
        mot_ok = mot_age is not None and mot_age <= cfg.motion_fresh_cycles and (
            mot_age == 0 or self.predictor.err[1] <= cfg.spread_r_fraction * yaw_rate_limit(
                self.vehicle, max(abs(self.predictor.vx), self.vehicle.vx_min),
                self.vehicle.mu * (1 - self.box.mu)))
        fresh = hw_age == 0 and mot_age == 0
        self._usable_run = self._usable_run + 1 if fresh else 0
        fb_stale = fb_age is None or fb_age > cfg.feedback_fresh_cycles
        self.stats.feedback_stale_cycles += int(fb_stale and self.mode != _M_INIT)

        prev_mode = self.mode
        if self.mode == _M_INIT and (hw_age is None or mot_age is None):
            mode, safe = _M_INIT, _S_NONE
        elif hw_ok and mot_ok:
            if self.mode == _M_FAULT and self._usable_run < cfg.recover_cycles:
                mode, safe = _M_FAULT, self.safe_state
            else:
                mode = _M_ACTIVE if fresh else _M_DEGRADED
                safe = _S_NONE
        elif mot_ok:
            mode, safe = _M_FAULT, _S_HOLD_DRIVER_REQUEST
        elif hw_ok:
            mode, safe = _M_FAULT, _S_ENVELOPE_CLAMP
        else:
            mode, safe = _M_FAULT, _S_HOLD_COMMAND
        self.mode, self.safe_state = mode, safe
        st = self.stats
        name = _MODE_NAME[mode]  # Enum.name is a slow property
        st.cycles[name] = st.cycles.get(name, 0) + 1
        if mode != prev_mode:
            st.episodes[name] = st.episodes.get(name, 0) + 1

        delta_driver = (math.radians(self._hw_data["Hw_DriverRwaReq"])
                        if self._hw_data is not None else math.nan)
        # the speed of the envelope angle [m/s]: the usable or predicted one while the motion is
        # inside its window; past it (EnvelopeClamp, HoldCommand) inf, i.e. the smallest
        # envelope (the 40 m/s one), as the rack does for the same loss: the car may have sped
        # up since the last frame
        vx_env = self.predictor.vx if mot_ok else math.inf
        vx_rate = vx_env if mot_age == 0 else math.inf  # inf: the slowest rate of the table
        if mode != _M_INIT and not self._started:
            # the rate limiter's first reference: never the Init command (an unchecked frame)
            self._prev_cmd = self._start_angle(fb, delta_driver, vx_env)
            self._started = True

        def env() -> float:  # the steady-state envelope angle (only the safe states need it)
            return envelope_angle(self.vehicle, self.box, vx_env, cfg.monitor.angle_max)

        ctrl: SteeringCommand | None = None
        solver = "none"
        predicted = False
        run_controller = mode in (_M_ACTIVE, _M_DEGRADED) or (
            mode == _M_FAULT and safe == _S_HOLD_DRIVER_REQUEST)
        target: float
        if run_controller:
            if not self._controller_on:
                self.controller.reset()  # its memory is of another episode
                self._controller_on = True
            predicted = mot_age is not None and mot_age > 0
            vx, vy, r = self.predictor.estimate()
            if predicted:
                st.predicted_cycles += 1
                st.max_prediction_age = max(st.max_prediction_age, mot_age or 0)
            if hw_age:
                st.handwheel_held_cycles += 1
            meas = VehicleMeasurement(t=t, vx=vx, vy=vy, r=r)
            try:
                ctrl = self.controller.step(meas, delta_driver)
                target = float(ctrl.delta)
                solver = ctrl.status if math.isfinite(target) else "fallback"
            except Exception:  # a controller bug must not stop the ECU
                self.controller_errors += 1
                target, solver = math.nan, "fallback"
            if not math.isfinite(target):  # the clamp safe state for this cycle, reported
                target = self._clamp(delta_driver, env())
                vx_rate = math.inf
                safe = _S_ENVELOPE_CLAMP
                st.fallback_cycles += 1
        else:
            self._controller_on = False
            if mode == _M_INIT:  # not applied by the rack: its consistent angle, else held
                fb_angle = self._consistent_feedback(
                    fb, delta_driver, self.predictor.vx if mot_age is not None else math.inf)
                target = fb_angle if fb_angle is not None else (self._prev_cmd or 0.0)
            elif safe == _S_ENVELOPE_CLAMP:
                target = self._clamp(delta_driver, env())
                vx_rate = math.inf
            else:  # HOLD_COMMAND
                target = self._clamp(self._prev_cmd or 0.0, env())
                vx_rate = math.inf
        if safe != _S_NONE:  # the safe state of this cycle (a controller fallback included)
            sname = _SAFE_NAME[safe]
            st.safe_states[sname] = st.safe_states.get(sname, 0) + 1
        if mode == _M_INIT:
            res_delta, rate_lim, ang_lim = target, False, False
            if abs(res_delta) > cfg.monitor.angle_max:
                res_delta, ang_lim = math.copysign(cfg.monitor.angle_max, res_delta), True
        else:
            res = self.monitor.apply(target, self._prev_cmd, vx_rate, cfg.period)
            res_delta, rate_lim, ang_lim = res.delta, res.rate_limited, res.angle_limited
        self._prev_cmd = res_delta
        self._last_solver = solver

        intervention_angle = res_delta - delta_driver if math.isfinite(delta_driver) else 0.0
        intervention = (
            mode != _M_INIT
            and abs(intervention_angle) > cfg.monitor.intervention_threshold
        )
        fyf = ctrl.Fyf_des if ctrl is not None else math.nan
        cmd_values = {
            "Cmd_Mode": int(mode),
            "Cmd_Intervention": int(intervention),
            "Cmd_RoadWheelAngle": math.degrees(res_delta),
            "Cmd_FyfDes": fyf if math.isfinite(fyf) else 0.0,
            "Cmd_FyfDesValid": int(math.isfinite(fyf)),
            "Cmd_RateLimited": int(rate_lim),
            "Cmd_AngleLimited": int(ang_lim),
        }
        data, changed = self.tx_cmd.encode(
            cmd_values, fallback={"Cmd_RoadWheelAngle": math.degrees(self._prev_cmd or 0.0)}
        )
        clamped = bool(changed)
        self.tx_clamped += int(clamped)
        self.tx.send(self.tx_cmd, data)
        self._send_status(solver, intervention, rate_lim, ang_lim, intervention_angle,
                          int(safe), predicted)
        if self.cycles % cfg.diag_every == 0:
            self._send_diag()
        self.cycles += 1
        out = EcuOutput(t, mode, res_delta, delta_driver, ctrl, rate_lim, ang_lim, clamped,
                        int(safe), predicted)
        self.last = out
        return out

    def _feedback_angle(self, fb: RxChannel) -> float | None:
        """The rack's measured angle [rad] from a usable feedback frame (E2E valid, at most
        ``feedback_fresh_cycles`` old, a status in which the rack measures and follows a rule),
        None otherwise. ``fb.seen`` (CRC-correct, usable or not) is never used."""
        if not fb.valid or fb.age is None or fb.age > self.config.feedback_fresh_cycles:
            return None
        assert fb.last is not None
        s = fb.last.signals
        if int(s["Fb_Status"]) not in _FB_STATUS_OK:
            return None
        return math.radians(s["Fb_RoadWheelAngle"])

    def _consistent_feedback(self, fb: RxChannel, delta_driver: float,
                             vx: float) -> float | None:
        """The usable feedback angle [rad] (:meth:`_feedback_angle`) when it is consistent:
        within the rack's angle limit at ``vx`` [m/s] (inf: unknown, the smallest limit;
        :func:`~gcmpc_fmu.steering_limits.angle_limit`) and, when the driver's request [rad]
        is known, within the steady-state envelope angle at ``vx`` of it. None otherwise."""
        a = self._feedback_angle(fb)
        if a is None or abs(a) > steering_limits.angle_limit(vx):
            return None
        if math.isfinite(delta_driver) and abs(a - delta_driver) > envelope_angle(
                self.vehicle, self.box, vx, self.config.monitor.angle_max):
            return None
        return a

    def _start_angle(self, fb: RxChannel, delta_driver: float, vx: float) -> float:
        """The rate limiter's reference [rad] at the first cycle after Init: the rack's angle
        when its feedback is usable and consistent (:meth:`_consistent_feedback`), otherwise
        (no feedback, a spoofed or wrong frame) the driver's request clipped to the envelope
        angle at ``vx`` [m/s], the EnvelopeClamp command; the first command is rate limited
        from there."""
        a = self._consistent_feedback(fb, delta_driver, vx)
        if a is not None:
            self.start_source = "feedback"
            return a
        self.start_source = "driver"
        return self._clamp(delta_driver, envelope_angle(self.vehicle, self.box, vx,
                                                        self.config.monitor.angle_max))

    @staticmethod
    def _clamp(delta: float, limit: float) -> float:
        """``delta`` [rad] clipped to +-``limit``; NaN (no request known) gives 0."""
        if not math.isfinite(delta):
            return 0.0
        return min(max(delta, -limit), limit)

    def _send_status(
        self, solver: str, intervention: bool, rate_lim: bool, ang_lim: bool, angle: float,
        safe: int = 0, predicted: bool = False,
    ) -> None:
        by_name = self.inbox.by_name
        hw = by_name[MSG_HANDWHEEL].receiver
        mot = by_name[MSG_MOTION].receiver
        fb = by_name[MSG_FEEDBACK].receiver
        values = {
            "St_Mode": int(self.mode),
            "St_Intervention": int(intervention),
            "St_SecondSender": int(self._second_sender_left > 0),
            "St_SolverStatus": status.code_of(solver),
            "St_AngleLimited": int(ang_lim),
            "St_RateLimited": int(rate_lim),
            "St_HwRxState": int(hw.sm.state),
            "St_MotRxState": int(mot.sm.state),
            "St_FbRxState": int(fb.sm.state),
            "St_ErrHandwheel": _sat(hw.counters.errors),
            "St_ErrMotion": _sat(mot.counters.errors),
            "St_ErrFeedback": _sat(fb.counters.errors),
            "St_InterventionAngle": math.degrees(angle),
            "St_SafeState": safe,
            "St_Predicted": int(predicted),
        }
        data, _ = self.tx_status.encode(values)
        self.tx.send(self.tx_status, data)

    def _send_diag(self) -> None:
        s = self.inbox.stats
        timeouts = sum(ch.receiver.counters.timeouts for ch in self.inbox.channels.values())
        values = {
            "Dg_UnknownId": _sat(s.unknown_id),
            "Dg_WrongDlc": _sat(s.wrong_dlc),
            "Dg_SecondSender": _sat(s.second_sender),
            "Dg_BurstDropped": _sat(s.burst_dropped),
            "Dg_OutOfRange": _sat(s.out_of_range),
            "Dg_Timeouts": _sat(timeouts),
        }
        data, _ = self.tx_diag.encode(values)
        self.tx.send(self.tx_diag, data)

    # ---------------------------------------------------------------- run loops
    def run(
        self,
        stop: threading.Event,
        trigger: str = "timer",
        stats: CycleStats | None = None,
        max_cycles: int | None = None,
    ) -> CycleStats:
        """Run until ``stop`` is set.

        ``trigger="timer"``: a 20 ms wall-clock cycle (absolute schedule, no drift); ``stats``
        records whether each cycle finished before its deadline. ``trigger="rx"`` (lockstep with
        an external bench): a cycle runs as soon as a handwheel frame arrives (the bench sends it
        last of its three frames), with t = cycle index * period.
        """
        if trigger not in ("timer", "rx"):
            raise ValueError(f"trigger must be 'timer' or 'rx', got {trigger!r}")
        st = stats or CycleStats()
        period = self.config.period
        hw = self.inbox.get(MSG_HANDWHEEL)
        hw_ids = {hw.codec.frame_id} | {fid for fid, ch in self.inbox.secured.items() if ch is hw}
        timer = trigger == "timer"
        with realtime_process(timer), _thread_priority(timer, st):
            t0 = time.perf_counter()
            k = 0
            while not stop.is_set() and (max_cycles is None or k < max_cycles):
                if trigger == "timer":
                    deadline = t0 + (k + 1) * period
                    while True:  # receive until this cycle's tick
                        left = t0 + k * period - time.perf_counter()
                        if left <= 0:
                            break
                        msg = self.bus.recv(timeout=left)
                        if msg is not None:
                            self.inbox.push(msg)
                    gc0 = _gc_passes()
                    self.poll()
                    self.step(k * period)
                    end = time.perf_counter()
                    st.record(end <= deadline, end - t0 - k * period, _gc_passes() - gc0)
                    # the collector's work in this cycle's slack, not at a random allocation
                    collect_in_slack(k)
                    k += 1
                    skipped = ticks_overrun(time.perf_counter(), t0, period, k, max_cycles)
                    st.skipped += skipped
                    k += skipped
                else:
                    msg = self.bus.recv(timeout=0.1)
                    if msg is None:
                        continue
                    self.inbox.push(msg)
                    if msg.arbitration_id in hw_ids:  # plain or secured handwheel frame
                        self.poll()
                        self.step(k * period)
                        k += 1
                        st.record(True, 0.0)
        return st


def ticks_overrun(now: float, t0: float, period: float, k: int, max_cycles: int | None) -> int:
    """The ticks [0, ...) the timer loop skips at ``now`` [s] before its next cycle ``k`` (ticks
    at t0 + k period): 0 unless the last cycle overran a whole period past tick k, then every
    tick already past, but never beyond the loop's ``max_cycles`` (so that cycles run plus
    ticks skipped is the loop's length)."""
    if not now > t0 + (k + 1) * period:
        return 0
    skipped = int((now - t0) / period) - k
    if max_cycles is not None:
        skipped = min(skipped, max_cycles - k)
    return max(skipped, 0)


@contextlib.contextmanager
def _thread_priority(active: bool, st: CycleStats) -> Iterator[None]:
    """The cycle thread on the real-time class while the block runs (recorded in ``st``)."""
    if not active:
        yield
        return
    st.priority = raise_thread_priority(ECU_PRIORITY)
    try:
        yield
    finally:
        if st.priority.startswith("SCHED_FIFO"):
            restore_thread_priority()


def _gc_passes() -> int:
    """Collector passes so far (all generations)."""
    return sum(g["collections"] for g in gc.get_stats())


@dataclass
class CycleStats:
    """Real-time bookkeeping of the ECU's cycle (wall clock)."""

    cycles: int = 0
    met: int = 0
    skipped: int = 0  # cycles not run at all because an earlier one overran
    max_latency: float = 0.0  # s, from the tick to the end of the cycle
    latencies: list[float] = field(default_factory=list, repr=False)  # s, per cycle
    gc_in_cycles: int = 0  # collector passes that ran inside a cycle (tick to its end)
    priority: str = "normal"  # the cycle thread's scheduling (raise_thread_priority)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def record(self, met: bool, latency: float, gc_passes: int = 0) -> None:
        with self._lock:
            self.cycles += 1
            self.met += int(met)
            self.max_latency = max(self.max_latency, latency)
            self.latencies.append(latency)
            self.gc_in_cycles += gc_passes

    def as_dict(self) -> dict[str, Any]:
        """The figures (JSON-ready): cycles, met share, skipped, latency percentiles [ms]."""
        with self._lock:
            lat = sorted(self.latencies)

        def q(p: float) -> float:
            return 1e3 * lat[min(len(lat) - 1, int(p * len(lat)))] if lat else math.nan

        return {"cycles": self.cycles, "met": self.met, "skipped": self.skipped,
                "share_met": self.share_met, "gc_in_cycles": self.gc_in_cycles,
                "priority": self.priority,
                "latency_ms": {"median": q(0.5), "p99": q(0.99), "p99.9": q(0.999),
                               "max": 1e3 * self.max_latency}}

    @property
    def share_met(self) -> float:
        total = self.cycles + self.skipped
        return self.met / total if total else math.nan
