"""``CanPath``: the bench's control path over a python-can bus (the ``ControlPath`` seam).

Every exchange really crosses the bus: the rack actuator publishes its feedback (``delta_actual``),
the sensor unit the vehicle motion, the handwheel unit the driver's handwheel and road-wheel
request; the ECU (in-process, or an external ``gcmpc-ecu`` process) checks them, runs the
controller and sends the road-wheel command; the rack actuator node checks that and returns the
angle it applies (:class:`testbench.can_nodes.RackActuator`, with its fallback rule).

Modes (``CanPathConfig.mode``):

* ``lockstep``: deterministic. In-process ECU: ``exchange`` sends the car-side frames, lets the
  ECU process them and send, then the rack receives. External ECU (run it with
  ``gcmpc-ecu --trigger rx``): the bench waits up to ``wait_timeout`` (default 1 s) for the
  command that follows its handwheel frame.
* ``realtime``: the bench paces the exchanges to the wall clock (``t`` of the first exchange is
  the origin), the ECU runs its own 20 ms wall-clock cycle (a thread, or the external process);
  each exchange waits up to ``wait_timeout`` (default one period) for a command. A step with no
  command is *missed* (the rack holds / falls back); a command found at the start of the next
  exchange after a missed one is *late*. The ECU and bench cycles are not phase-locked, so a
  command is computed from the newest car-side frames the ECU had at its tick (up to one
  period of extra latency against lockstep).

Start-up: the first exchange runs one wake-up cycle before the real one (one period earlier;
in the log at the same time stamp when that would be negative), as the car-side units transmit
before the ECU's first control cycle: the E2E state machines need ``MinOkStateInit`` frames
before a message is valid, and the rack holds its measured angle until a usable command
arrives.

Fault injection (``CanPathConfig.faults``, :class:`gcmpc_fmu.can.faults.FaultConfig`): frames
lost, delayed or lost in bursts per frame, in both directions, deterministic per seed.
:meth:`CanPath.summary` (recorded by the bench in ``summary.json`` under ``can``) says what was
injected and counts every E2E status and state entry per message and node, the ECU's modes,
episodes and safe states, and the rack's rules, monitor and second-sender latch.

The bus is recorded to ``<log_dir>/sbw.log`` (candump) and ``sbw.blf`` when ``log_dir`` is given.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import can

from gcmpc_fmu.can.buslog import BusRecorder
from gcmpc_fmu.can.dbc import MSG_CMD, MSG_STATUS, load_dbc
from gcmpc_fmu.can.ecu import SOLVER_NAMES, CycleStats, EcuConfig, EcuMode, EcuNode
from gcmpc_fmu.can.faults import FaultConfig, FaultInjector
from gcmpc_fmu.can.secoc import SecOcConfig, load_key
from gcmpc_fmu.can.transport import IN_PROCESS, LOCAL, BusConfig, make_bus
from gcmpc_fmu.controller import SteeringCommand, SteeringController
from testbench.can_nodes import HandwheelUnit, RackActuator, RackStatus, SensorUnit
from testbench.control_path import PathResult, SensorFrame

MODES = ("lockstep", "realtime")
_MODE_NAMES = {int(m): m.name.lower() for m in EcuMode}  # St_Mode value -> name
_RACK_NAMES = {m: m.name for m in RackStatus}
_RACK_NAMES_LOWER = {m: m.name.lower() for m in RackStatus}
ECU_PLACES = ("inprocess", "external")


@dataclass(frozen=True)
class CanPathConfig:
    """How the CAN path is set up (see the module docstring)."""

    bus: BusConfig = field(default_factory=BusConfig)
    ecu: str = "inprocess"  # "inprocess" | "external"
    mode: str = "lockstep"  # "lockstep" | "realtime"
    ecu_config: EcuConfig = field(default_factory=EcuConfig)
    rack_hold_cycles: int = 5
    wait_timeout: float | None = None  # s; None: 1 s (lockstep external) or one period
    hands_on: bool = True
    faults: FaultConfig = field(default_factory=FaultConfig)
    secoc: SecOcConfig | None = None  # authenticated frames (gcmpc_fmu.can.secoc)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"CAN path mode must be one of {MODES}, got {self.mode!r}")
        if self.ecu not in ECU_PLACES:
            raise ValueError(f"CAN path ecu must be one of {ECU_PLACES}, got {self.ecu!r}")
        if self.wait_timeout is not None and not self.wait_timeout > 0:
            raise ValueError(f"wait_timeout must be positive, got {self.wait_timeout}")
        if self.ecu == "external" and self.bus.interface in IN_PROCESS:
            raise ValueError("an external ECU needs an inter-process interface, not "
                             f"{self.bus.interface!r}")

    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any]) -> CanPathConfig:
        """From a plain mapping (e.g. a scenario's ``[can]`` table): ``interface``, ``channel``,
        ``bus_kwargs``, ``ecu``, ``mode``, ``rack_hold_cycles``, ``wait_timeout``, ``hands_on``,
        ``period``, and the fault injection ``loss``, ``delay``, ``burst``, ``burst_period``,
        ``seed``, ``fault_direction``, and authentication: ``key_file`` or ``key_env`` (the
        SecOC key, see :func:`gcmpc_fmu.can.secoc.load_key`)."""
        fault_keys = {"loss", "delay", "burst", "burst_period", "seed", "fault_direction"}
        known = {"interface", "channel", "bus_kwargs", "period", "key_file", "key_env"} \
            | fault_keys | {f.name for f in fields(cls) if f.name not in ("faults", "secoc")}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"unknown CAN path setting(s) {sorted(unknown)}")
        bus = BusConfig(
            cfg.get("interface", LOCAL), cfg.get("channel"), dict(cfg.get("bus_kwargs", {}))
        )
        ecu_cfg = EcuConfig()
        if "period" in cfg:
            ecu_cfg = replace(ecu_cfg, period=float(cfg["period"]))
        faults = FaultConfig.from_mapping(
            {("direction" if k == "fault_direction" else k): cfg[k] for k in fault_keys
             if k in cfg})
        secoc = None
        if "key_file" in cfg or "key_env" in cfg:
            secoc = SecOcConfig(load_key(cfg.get("key_file"), cfg.get("key_env")))
            ecu_cfg = replace(ecu_cfg, secoc=secoc)
        names = ("ecu", "mode", "rack_hold_cycles", "wait_timeout", "hands_on")
        return cls(bus=bus, ecu_config=ecu_cfg, faults=faults, secoc=secoc,
                   **{k: cfg[k] for k in names if k in cfg})


@dataclass
class PathStats:
    """Bench-side bookkeeping."""

    steps: int = 0
    missed: int = 0  # exchanges without a new valid command
    late: int = 0  # commands that arrived after their exchange's window


class CanPath:
    """``ControlPath`` over CAN: ``exchange(t, SensorFrame) -> PathResult`` and ``close()``."""

    def __init__(
        self,
        controller: SteeringController | None,
        config: CanPathConfig | Mapping[str, Any] | None = None,
        log_dir: Path | None = None,
    ) -> None:
        if config is None:
            config = CanPathConfig()
        elif not isinstance(config, CanPathConfig):
            config = CanPathConfig.from_mapping(config)
        if config.ecu == "inprocess" and controller is None:
            raise ValueError("an in-process ECU needs a controller")
        self.config = config
        self.bus_config = config.bus.resolved()
        self.db = load_dbc()
        self.period = config.ecu_config.period
        self.stats = PathStats()
        self.ecu_stats = CycleStats()
        self._buses: list[can.BusABC] = []
        self.recorder = (
            BusRecorder(log_dir, self.bus_config, threaded=config.mode == "realtime")
            if log_dir is not None
            else None
        )
        self.injector = (FaultInjector(config.faults, self.period)
                         if config.faults.active else None)
        self.ecu: EcuNode | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if config.secoc is not None and config.ecu_config.secoc is None:
            config = replace(config, ecu_config=replace(config.ecu_config, secoc=config.secoc))
            self.config = config
        if config.ecu == "inprocess":
            assert controller is not None
            self.ecu = EcuNode(self._bus("from_ecu"), controller, config.ecu_config, self.db)
        vehicle = self.ecu.vehicle if self.ecu is not None else config.ecu_config.vehicle
        box = self.ecu.box if self.ecu is not None else config.ecu_config.box
        # the handwheel and sensor units only transmit
        self.handwheel = HandwheelUnit(self._bus("to_ecu", listen=False), self.db, config.secoc)
        self.sensor = SensorUnit(self._bus("to_ecu", listen=False), self.db, config.secoc)
        self.rack = RackActuator(
            self._bus("to_ecu"),
            self.db,
            e2e=config.ecu_config.e2e,
            period=self.period,
            hold_cycles=config.rack_hold_cycles,
            vehicle=vehicle,
            box=box,
            secoc=config.secoc,
        )
        self.rack_cycles: dict[str, int] = {}
        self._started = False
        if self.ecu is not None and config.mode == "realtime":
            self._thread = threading.Thread(
                target=self.ecu.run,
                args=(self._stop, "timer", self.ecu_stats),
                name="gcmpc-ecu",
                daemon=True,
            )
            self._thread.start()
        if config.wait_timeout is not None:
            self.wait_timeout = config.wait_timeout
        elif config.mode == "lockstep" and config.ecu == "external":
            self.wait_timeout = 1.0
        else:
            self.wait_timeout = self.period
        self._wall0: float | None = None
        self._t0 = 0.0
        self._closed = False
        self._prev_missed = False

    def _bus(self, direction: str, listen: bool = True) -> can.BusABC:
        bus = make_bus(self.bus_config, listen=listen)
        self._buses.append(bus)
        if self.injector is not None:
            return self.injector.wrap(bus, direction)  # type: ignore[return-value]
        return bus

    @property
    def _waits(self) -> bool:
        return self.config.mode == "realtime" or self.config.ecu == "external"

    def exchange(self, t: float, frame: SensorFrame) -> PathResult:
        """Publish the car side at time ``t`` [s], let the command cross the bus, return it."""
        if self._closed:
            raise RuntimeError("CanPath.exchange after close()")
        if not self._started:
            self._started = True
            if self.config.mode == "lockstep":
                self._cycle(t - self.period, frame)  # wake-up cycle: see the module docstring
        delta = self._cycle(t, frame)
        self.stats.steps += 1
        self._prev_missed = self.rack.new_commands == 0
        self.stats.missed += int(self._prev_missed)
        name = _RACK_NAMES[self.rack.status]  # Enum.name is a slow property
        self.rack_cycles[name] = self.rack_cycles.get(name, 0) + 1
        st = self.rack.inbox.get(MSG_STATUS)
        status = st.last.signals if st.valid and st.last is not None else None
        return PathResult(delta_applied=delta, command=self._decoded_command(status),
                          info=self._info(status))

    def _cycle(self, t: float, frame: SensorFrame) -> float:
        if self.injector is not None:
            self.injector.tick()
        if self.config.mode == "realtime":
            self._pace(t)
            self.rack.poll()
            if self.rack.inbox.get(MSG_CMD).queue and self._prev_missed:
                self.stats.late += 1
        m = frame.meas
        self.rack.send_feedback(frame.delta_actual)
        self.sensor.send(m.vx, m.vy, m.r, frame.ay)
        self.handwheel.send(
            frame.handwheel_angle,
            frame.handwheel_rate,
            frame.delta_driver,
            hands_on=self.config.hands_on,
        )
        if self.ecu is not None and self.config.mode == "lockstep":
            self.ecu.poll()
            self.ecu.step(t)
        if self._waits:
            self._wait_command()
        else:
            self.rack.poll()
        delta = self.rack.update(frame.delta_actual)
        if self.recorder is not None and self.config.mode == "lockstep":
            self.recorder.drain(max(t, 0.0))  # candump time stamps are not negative
        return delta

    def _pace(self, t: float) -> None:
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0 = now, t
            return
        wait = self._wall0 + (t - self._t0) - now
        if wait > 0:
            time.sleep(wait)

    def _wait_command(self) -> None:
        end = time.perf_counter() + self.wait_timeout
        q = self.rack.inbox.get(MSG_CMD).queue
        while not q:
            left = end - time.perf_counter()
            if left <= 0:
                return
            msg = self.rack.bus.recv(timeout=left)
            if msg is not None:
                self.rack.inbox.push(msg)
        self.rack.poll()

    def _decoded_command(self, st: Mapping[str, float] | None) -> SteeringCommand:
        """The command as the rack decoded it; ``st`` the rack's last valid ECU status
        signals (None before the first)."""
        cmd = self.rack.inbox.get(MSG_CMD).last
        if cmd is None:
            return SteeringCommand(delta=math.nan, status="none")
        sig = cmd.signals
        fyf = sig["Cmd_FyfDes"] if sig["Cmd_FyfDesValid"] else math.nan
        status = SOLVER_NAMES.get(int(st["St_SolverStatus"]), "other") if st else "none"
        delta = math.radians(sig["Cmd_RoadWheelAngle"])
        # The angle, the desired force and the solver status are what crossed the bus. With the
        # ECU in this process, its controller's internals (slack, bounds used, cost bound, solve
        # time) are read as a calibration tool would read them from a real ECU; an external
        # ECU does not publish them, so they stay NaN.
        inner = self.ecu.last.controller if (self.ecu is not None and self.ecu.last) else None
        if inner is None:
            return SteeringCommand(delta=delta, Fyf_des=fyf, status=status, slack=math.nan)
        return SteeringCommand(delta=delta, Fyf_des=fyf, status=status, slack=inner.slack,
                               r_max=inner.r_max, alpha_r_max=inner.alpha_r_max,
                               Fyf_max=inner.Fyf_max, cost_bound=inner.cost_bound,
                               solve_time=inner.solve_time)

    def _info(self, st: Mapping[str, float] | None) -> dict[str, float | str]:
        info: dict[str, float | str] = {
            "rack_status": _RACK_NAMES_LOWER[self.rack.status],
            "missed": float(self.stats.missed),
            "late": float(self.stats.late),
            "rack_cmd_e2e_errors": float(self.rack.inbox.get(MSG_CMD).receiver.counters.errors),
        }
        last = self.ecu.last if self.ecu is not None else None
        if last is not None:
            info["monitor_rate_limited"] = float(last.rate_limited)
            info["monitor_angle_limited"] = float(last.angle_limited)
        if st is not None:
            info["ecu_mode"] = _MODE_NAMES[int(st["St_Mode"])]
            info["intervention"] = float(st["St_Intervention"])
            info["e2e_err_handwheel"] = st["St_ErrHandwheel"]
            info["e2e_err_motion"] = st["St_ErrMotion"]
            info["e2e_err_feedback"] = st["St_ErrFeedback"]
            info["second_sender"] = st["St_SecondSender"]
        return info

    def summary(self) -> dict[str, Any]:
        """What was injected and what every node went through (JSON-ready)."""
        out: dict[str, Any] = {
            "faults": self.injector.summary() if self.injector is not None else None,
            "authenticated": self.config.secoc is not None,
            "path": {"steps": self.stats.steps, "missed": self.stats.missed,
                     "late": self.stats.late},
            "rack": {
                "cycles": dict(self.rack_cycles),
                "cmd_losses": self.rack.cmd_losses,
                "monitor_limited": self.rack.monitor_limited,
                "second_sender_evidence": self.rack.second_sender_seen,
                "latch_count": self.rack.latch_count,
                "ignored_commands": self.rack.ignored_commands,
                "auth_refused": self.rack.auth_refused,
                "rx": self.rack.inbox.stats.__dict__.copy(),
                "e2e": {ch.codec.name: ch.receiver.counters.as_dict()
                        for ch in self.rack.inbox.channels.values()},
                "secoc": _secoc_counts(self.rack.inbox),
            },
        }
        if self.config.mode == "realtime":
            out["realtime"] = {**(self.ecu_stats.as_dict() if self.ecu is not None else {}),
                               "bench_steps": self.stats.steps,
                               "bench_missed": self.stats.missed,
                               "bench_late": self.stats.late}
        if self.ecu is not None:
            out["ecu"] = {
                **self.ecu.stats.as_dict(),
                "controller_errors": self.ecu.controller_errors,
                "rx": self.ecu.inbox.stats.__dict__.copy(),
                "e2e": {ch.codec.name: ch.receiver.counters.as_dict()
                        for ch in self.ecu.inbox.channels.values()},
                "secoc": _secoc_counts(self.ecu.inbox),
            }
        return out

    def close(self) -> None:
        """Stop the ECU thread, flush the logs, release every bus (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.recorder is not None:
            self.recorder.close()
        for bus in self._buses:
            bus.shutdown()

    def __enter__(self) -> CanPath:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _secoc_counts(inbox: Any) -> dict[str, dict[str, int]]:
    return {ch.codec.name: dict(ch.secoc.counts.__dict__)
            for ch in inbox.channels.values() if ch.secoc is not None}
