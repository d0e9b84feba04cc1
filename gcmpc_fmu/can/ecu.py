"""The assistance ECU node: receive and check the inputs, run the controller, send the command.

Every cycle (20 ms) :meth:`EcuNode.step`:

1. E2E-checks everything received since the last cycle (:class:`~gcmpc_fmu.can.rx.Inbox`);
2. chooses the mode (:class:`EcuMode`) from the receive states of the three inputs (handwheel,
   vehicle motion, rack feedback):

   * ``INIT``: the handwheel has never been valid. Command = the measured road-wheel angle (or 0
     without feedback); the rack does not apply Init commands.
   * ``ACTIVE``: all three inputs valid (entered at once from ``INIT``; from ``DEGRADED`` /
     ``FAULT`` only after all inputs have been valid for ``recover_time``). Command = the
     controller's output through the safety monitor.
   * ``DEGRADED``: the handwheel is valid but the motion or the feedback input is not (timeout,
     E2E error, implausible value), or the inputs have not yet been valid for ``recover_time``.
     Command = the driver's road-wheel request through the rate limiter; the controller is not run
     (its measurements are not trustworthy).
   * ``FAULT``: the handwheel was valid once and is not any more. Command = ramp from the last
     command to the measured road-wheel angle at the monitor's rate (hold the last command when
     the feedback is lost too).
3. applies :class:`~gcmpc_fmu.can.monitor.AngleRateMonitor` to every command (absolute limit,
   speed-dependent rate limit, NaN never passed on) and sends ``SBW_RoadWheelCmd`` and
   ``SBW_EcuStatus`` (and ``SBW_EcuDiag`` every ``diag_every`` cycles) through the clamping codec.

A command frame the ECU receives was sent by someone else (python-can and SocketCAN do not loop a
node's own frames back): it is counted and flagged (``St_SecondSender`` for
``second_sender_hold`` cycles); the mode is not changed because the ECU cannot silence the other
sender: protection is the rack's own E2E check, which sees the foreign counter sequence.
A controller that raises or returns NaN is treated like a degraded cycle (driver request through
the monitor, solver status "fallback"); the node never stops on bad input.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from enum import IntEnum

import can
from cantools.database.can import Database

from gcmpc_fmu import status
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
from gcmpc_fmu.can.monitor import AngleRateMonitor, MonitorConfig
from gcmpc_fmu.can.rx import Inbox
from gcmpc_fmu.controller import SteeringCommand, SteeringController, VehicleMeasurement

# the solver-status vocabulary of the DBC (gcmpc_fmu.status): name -> bus code and back
SOLVER_CODES = {status.name_of(s): int(s) for s in status.SolverStatus}
SOLVER_NAMES = {code: name for name, code in SOLVER_CODES.items()}


class EcuMode(IntEnum):
    """ECU mode (values as in the DBC value table ``EcuMode``)."""

    INIT = 0
    ACTIVE = 1
    DEGRADED = 2
    FAULT = 3


@dataclass(frozen=True)
class EcuConfig:
    """ECU timing, receive and monitor parameters (SI)."""

    period: float = 0.02  # s
    e2e: E2EConfig = field(default_factory=E2EConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    recover_time: float = 0.5  # s of valid inputs before DEGRADED / FAULT -> ACTIVE
    diag_every: int = 5  # cycles between SBW_EcuDiag frames (100 ms)
    second_sender_hold: int = 25  # cycles St_SecondSender stays set after a foreign frame

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ValueError(f"period must be positive, got {self.period}")
        if self.recover_time < 0:
            raise ValueError(f"recover_time must be >= 0, got {self.recover_time}")
        if self.diag_every < 1:
            raise ValueError(f"diag_every must be >= 1, got {self.diag_every}")


@dataclass
class EcuOutput:
    """What one ECU cycle decided (SI)."""

    t: float
    mode: EcuMode
    delta_cmd: float  # rad, as encoded (before quantization)
    delta_driver: float  # rad, NaN when the handwheel was never valid
    controller: SteeringCommand | None  # None when the controller was not run
    rate_limited: bool = False
    angle_limited: bool = False
    clamped: bool = False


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
        )
        self.monitor = AngleRateMonitor(self.config.monitor)
        self.tx_cmd = FrameCodec(MSG_CMD, self.db)
        self.tx_status = FrameCodec(MSG_STATUS, self.db)
        self.tx_diag = FrameCodec(MSG_DIAG, self.db)
        self.mode = EcuMode.INIT
        self.cycles = 0
        self.controller_errors = 0
        self.tx_clamped = 0
        self._prev_cmd: float | None = None
        self._valid_time = 0.0
        self._second_sender_left = 0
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
        hw = self.inbox.get(MSG_HANDWHEEL)
        mot = self.inbox.get(MSG_MOTION)
        fb = self.inbox.get(MSG_FEEDBACK)
        hw_ok = hw.valid and bool(hw.last and hw.last.signals["Hw_SensorOk"])
        mot_ok = mot.valid and bool(mot.last and mot.last.signals["Mot_SensorOk"])
        fb_ok = fb.valid
        all_ok = hw_ok and mot_ok and fb_ok
        self._valid_time = self._valid_time + cfg.period if all_ok else 0.0
        if self.inbox.second_sender_seen:
            self._second_sender_left = cfg.second_sender_hold
            self.inbox.second_sender_seen = False
        elif self._second_sender_left > 0:
            self._second_sender_left -= 1

        self.mode = self._next_mode(hw_ok, all_ok)
        delta_actual = (
            math.radians(fb.last.signals["Fb_RoadWheelAngle"]) if fb_ok and fb.last else None
        )
        delta_driver = (
            math.radians(hw.last.signals["Hw_DriverRwaReq"]) if hw.last is not None else math.nan
        )
        vx = mot.last.signals["Mot_Vx"] if mot_ok and mot.last else math.inf  # inf: slowest rate
        if self._prev_cmd is None and delta_actual is not None:
            self._prev_cmd = delta_actual

        ctrl: SteeringCommand | None = None
        solver = "none"
        if self.mode == EcuMode.ACTIVE:
            assert mot.last is not None
            s = mot.last.signals
            meas = VehicleMeasurement(t=t, vx=s["Mot_Vx"], vy=s["Mot_Vy"], r=s["Mot_YawRate"])
            try:
                ctrl = self.controller.step(meas, delta_driver)
                target = float(ctrl.delta)
                solver = ctrl.status if math.isfinite(target) else "fallback"
                if not math.isfinite(target):
                    target = delta_driver
            except Exception:  # a controller bug must not stop the ECU
                self.controller_errors += 1
                target, solver = delta_driver, "fallback"
        elif self.mode == EcuMode.DEGRADED:
            target = delta_driver
        elif self.mode == EcuMode.FAULT:
            target = delta_actual if delta_actual is not None else self._prev_cmd
        else:  # INIT: command equals the measured angle
            target = delta_actual if delta_actual is not None else 0.0
        if target is None:
            target = 0.0
        if self.mode == EcuMode.INIT:
            res_delta, rate_lim, ang_lim = target, False, False
            if abs(res_delta) > cfg.monitor.angle_max:
                res_delta, ang_lim = math.copysign(cfg.monitor.angle_max, res_delta), True
        else:
            res = self.monitor.apply(target, self._prev_cmd, vx, cfg.period)
            res_delta, rate_lim, ang_lim = res.delta, res.rate_limited, res.angle_limited
        self._prev_cmd = res_delta
        self._last_solver = solver

        intervention_angle = res_delta - delta_driver if math.isfinite(delta_driver) else 0.0
        intervention = (
            self.mode == EcuMode.ACTIVE
            and abs(intervention_angle) > cfg.monitor.intervention_threshold
        )
        fyf = ctrl.Fyf_des if ctrl is not None else math.nan
        cmd_values = {
            "Cmd_Mode": int(self.mode),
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
        self._send(self.tx_cmd.frame_id, data)
        self._send_status(solver, intervention, rate_lim, ang_lim, intervention_angle)
        if self.cycles % cfg.diag_every == 0:
            self._send_diag()
        self.cycles += 1
        out = EcuOutput(t, self.mode, res_delta, delta_driver, ctrl, rate_lim, ang_lim, clamped)
        self.last = out
        return out

    def _next_mode(self, hw_ok: bool, all_ok: bool) -> EcuMode:
        if not hw_ok:
            return EcuMode.INIT if self.mode == EcuMode.INIT else EcuMode.FAULT
        if all_ok and (
            self.mode in (EcuMode.INIT, EcuMode.ACTIVE)
            or self._valid_time >= self.config.recover_time - 1e-9
        ):
            return EcuMode.ACTIVE
        return EcuMode.DEGRADED

    def _send(self, frame_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def _send_status(
        self, solver: str, intervention: bool, rate_lim: bool, ang_lim: bool, angle: float
    ) -> None:
        hw = self.inbox.get(MSG_HANDWHEEL).receiver
        mot = self.inbox.get(MSG_MOTION).receiver
        fb = self.inbox.get(MSG_FEEDBACK).receiver
        values = {
            "St_Mode": int(self.mode),
            "St_Intervention": int(intervention),
            "St_SecondSender": int(self._second_sender_left > 0),
            "St_SolverStatus": status.code_of(solver),
            "St_AngleLimited": int(ang_lim),
            "St_RateLimited": int(rate_lim),
            "St_HwRxState": int(hw.state),
            "St_MotRxState": int(mot.state),
            "St_FbRxState": int(fb.state),
            "St_ErrHandwheel": _sat(hw.counters.errors),
            "St_ErrMotion": _sat(mot.counters.errors),
            "St_ErrFeedback": _sat(fb.counters.errors),
            "St_InterventionAngle": math.degrees(angle),
        }
        data, _ = self.tx_status.encode(values)
        self._send(self.tx_status.frame_id, data)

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
        self._send(self.tx_diag.frame_id, data)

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
        hw_id = self.inbox.get(MSG_HANDWHEEL).codec.frame_id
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
                self.poll()
                self.step(k * period)
                st.record(time.perf_counter() <= deadline, time.perf_counter() - t0 - k * period)
                k += 1
                if time.perf_counter() > t0 + k * period + period:  # overran a whole cycle
                    skipped = int((time.perf_counter() - t0) / period) - k
                    st.skipped += skipped
                    k += skipped
            else:
                msg = self.bus.recv(timeout=0.1)
                if msg is None:
                    continue
                self.inbox.push(msg)
                if msg.arbitration_id == hw_id:
                    self.poll()
                    self.step(k * period)
                    k += 1
                    st.record(True, 0.0)
        return st


@dataclass
class CycleStats:
    """Real-time bookkeeping of the ECU's cycle (wall clock)."""

    cycles: int = 0
    met: int = 0
    skipped: int = 0  # cycles not run at all because an earlier one overran
    max_latency: float = 0.0  # s, from the tick to the end of the cycle
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def record(self, met: bool, latency: float) -> None:
        with self._lock:
            self.cycles += 1
            self.met += int(met)
            self.max_latency = max(self.max_latency, latency)

    @property
    def share_met(self) -> float:
        total = self.cycles + self.skipped
        return self.met / total if total else math.nan
