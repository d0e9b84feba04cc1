"""Record the bus to a candump ``.log`` and a Vector ``.blf`` with python-can's writers.

:class:`BusRecorder` owns a tap bus on the network. ``threaded=False`` (lockstep): the owner calls
:meth:`BusRecorder.drain` after each step and the frames are stamped with the simulation time
(``t0 + t``), so the log is reproducible; ``threaded=True`` (real time): a :class:`can.Notifier`
writes frames with their reception time stamps.
"""

from __future__ import annotations

from pathlib import Path

import can

from gcmpc_fmu.can.transport import BusConfig, make_bus

LOG_CHANNEL = "can0"  # channel name written into the candump log


class BusRecorder:
    """Writes every frame on the bus to ``<dir>/<stem>.log`` and ``<dir>/<stem>.blf``."""

    def __init__(
        self, log_dir: Path, bus_config: BusConfig, stem: str = "sbw", threaded: bool = False
    ) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.paths = (self.log_dir / f"{stem}.log", self.log_dir / f"{stem}.blf")
        self.bus = make_bus(bus_config, raw=True)
        self.writers = [can.Logger(str(p)) for p in self.paths]
        self.frames = 0
        self._notifier = (
            can.Notifier(self.bus, [self._on_message], timeout=0.05) if threaded else None
        )

    def _on_message(self, msg: can.Message) -> None:
        msg.channel = LOG_CHANNEL
        for w in self.writers:
            w.on_message_received(msg)
        self.frames += 1

    def drain(self, t_sim: float | None = None) -> int:
        """Write what the tap bus holds (lockstep); stamp with ``t_sim`` [s] when given."""
        n = 0
        msg = self.bus.recv(timeout=0.0)
        while msg is not None:
            if t_sim is not None:
                msg.timestamp = t_sim + 1e-6 * n  # keep the frames of a step in order
            self._on_message(msg)
            n += 1
            msg = self.bus.recv(timeout=0.0)
        return n

    def close(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()
        else:
            self.drain()
        for w in self.writers:
            w.stop()
        self.bus.shutdown()
