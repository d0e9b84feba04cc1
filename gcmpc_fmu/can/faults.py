"""Fault injection on the bus: frames lost, delayed by one cycle, or lost in bursts.

:class:`FaultInjector` wraps each node's python-can bus (:meth:`FaultInjector.wrap`) so every
frame a node sends passes the injector first; a lost frame reaches no receiver (as a frame
destroyed on the wire, which every node rejects), a delayed one is sent at the start of the next
cycle (:meth:`FaultInjector.tick`), before that cycle's own frames, so the order of a sender's
frames is kept. Per frame, in this order:

* ``burst``: every ``burst_period`` seconds (from t = ``burst_period``) the frames of the next
  ``burst`` cycles are lost, of every sender (both directions);
* ``loss``: each frame is lost with probability ``loss``;
* ``delay``: each remaining frame is delayed by one cycle with probability ``delay``.

``direction`` says which frames are concerned: ``both`` (default), ``to_ecu`` (car-side
senders) or ``from_ecu``. The draws come from one ``random.Random(seed)``; in lockstep the frames
are sent in a fixed order, so a run is reproducible per seed. Counts per direction are in
:attr:`FaultInjector.counts`.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import can

DIRECTIONS = ("both", "to_ecu", "from_ecu")


@dataclass(frozen=True)
class FaultConfig:
    """What to inject (probabilities per frame, burst length in cycles, period in s)."""

    loss: float = 0.0
    delay: float = 0.0
    burst: int = 0
    burst_period: float = 1.0
    seed: int = 0
    direction: str = "both"

    def __post_init__(self) -> None:
        for name in ("loss", "delay"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"CAN fault {name} must be a probability in [0, 1], got {v}")
        if self.burst < 0:
            raise ValueError(f"CAN fault burst must be >= 0 frames, got {self.burst}")
        if not self.burst_period > 0:
            raise ValueError(f"CAN fault burst_period must be positive, got {self.burst_period}")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"CAN fault direction must be one of {DIRECTIONS}, "
                             f"got {self.direction!r}")

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.delay > 0 or self.burst > 0

    @classmethod
    def from_mapping(cls, cfg: Mapping[str, Any]) -> FaultConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"unknown CAN fault setting(s) {sorted(unknown)}")
        return cls(**dict(cfg))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DirectionCounts:
    sent: int = 0
    lost: int = 0
    burst_lost: int = 0
    delayed: int = 0


class FaultInjector:
    """Shared by every node of one network; see the module docstring."""

    def __init__(self, config: FaultConfig, period: float) -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        self.config = config
        self.period = float(period)
        self.rng = random.Random(config.seed)
        self.cycle = -1
        self.counts = {"to_ecu": DirectionCounts(), "from_ecu": DirectionCounts()}
        self._pending: list[tuple[can.BusABC, can.Message]] = []
        self._burst_every = max(1, round(config.burst_period / self.period))

    def wrap(self, bus: can.BusABC, direction: str) -> FaultyBus:
        """The bus of a node that sends in ``direction`` (``to_ecu`` or ``from_ecu``)."""
        if direction not in self.counts:
            raise ValueError(f"direction must be 'to_ecu' or 'from_ecu', got {direction!r}")
        return FaultyBus(bus, self, direction)

    def tick(self) -> None:
        """Start of a cycle: send the frames delayed in the last one."""
        self.cycle += 1
        pending, self._pending = self._pending, []
        for bus, msg in pending:
            bus.send(msg)

    def _in_burst(self) -> bool:
        b = self.config.burst
        if b <= 0 or self.cycle < self._burst_every:
            return False
        return self.cycle % self._burst_every < b

    def route(self, bus: can.BusABC, msg: can.Message, direction: str) -> None:
        c = self.counts[direction]
        c.sent += 1
        cfg = self.config
        if cfg.direction not in ("both", direction):
            bus.send(msg)
            return
        if self._in_burst():
            c.burst_lost += 1
            return
        if cfg.loss > 0 and self.rng.random() < cfg.loss:
            c.lost += 1
            return
        if cfg.delay > 0 and self.rng.random() < cfg.delay:
            c.delayed += 1
            self._pending.append((bus, msg))
            return
        bus.send(msg)

    def summary(self) -> dict[str, Any]:
        return {"config": self.config.as_dict(),
                "counts": {k: asdict(v) for k, v in self.counts.items()}}


class FaultyBus:
    """A node's bus whose ``send`` goes through the injector; everything else is the bus's."""

    def __init__(self, bus: can.BusABC, injector: FaultInjector, direction: str) -> None:
        self.bus = bus
        self.injector = injector
        self.direction = direction

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.injector.route(self.bus, msg, self.direction)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.bus.recv(timeout=timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)
