"""python-can buses chosen by configuration.

``interface`` is any python-can interface name: ``virtual`` (in-process, the default; every Bus
on the same ``channel`` string sees the others' frames, not its own), ``socketcan`` (Linux; the
default channel is ``vcan0``), ``udp_multicast``, or any other installed one. Extra keyword
arguments go to :class:`can.Bus` unchanged.
"""

from __future__ import annotations

import collections
import itertools
import os
import time
from dataclasses import dataclass, field
from typing import Any

import can

# Interfaces that deliver a bus's own frames back to it; make_bus filters those echoes so that a
# node never mistakes its own frame for a second sender.
ECHOING_INTERFACES = frozenset({"udp_multicast"})
DEFAULT_CHANNELS = {"virtual": "sbw", "socketcan": "vcan0", "udp_multicast": "239.74.163.2"}
_unique = itertools.count()


@dataclass(frozen=True)
class BusConfig:
    """Where the steer-by-wire network lives."""

    interface: str = "virtual"
    channel: str | None = None  # None: the interface's default (a fresh one for "virtual")
    kwargs: dict[str, Any] = field(default_factory=dict)

    def resolved(self) -> BusConfig:
        """Fill in the default channel; a virtual bus gets a name unique to this process."""
        if self.interface not in can.interfaces.VALID_INTERFACES:
            raise ValueError(
                f"unknown python-can interface {self.interface!r}; "
                f"available: {', '.join(available_interfaces())}"
            )
        if self.channel is not None:
            return self
        if self.interface == "virtual":
            ch = f"sbw{os.getpid()}x{next(_unique)}"
        else:
            ch = DEFAULT_CHANNELS.get(self.interface)
            if ch is None:
                raise ValueError(f"interface {self.interface!r} needs an explicit channel")
        return BusConfig(self.interface, ch, dict(self.kwargs))


def available_interfaces() -> list[str]:
    return sorted(can.interfaces.VALID_INTERFACES)


def make_bus(config: BusConfig, raw: bool = False) -> can.BusABC:
    """Open one node's bus; a clear error names the interface and channel that failed.

    ``raw=True`` skips the own-echo filter (a pure listener such as the recorder).
    """
    if not config.interface or config.interface not in can.interfaces.VALID_INTERFACES:
        raise ValueError(
            f"unknown python-can interface {config.interface!r}; "
            f"available: {', '.join(available_interfaces())}"
        )
    if config.channel is None:
        raise ValueError("make_bus needs a resolved BusConfig (call .resolved() first)")
    kwargs = dict(config.kwargs)
    if config.interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
    try:
        bus = can.Bus(interface=config.interface, channel=config.channel, **kwargs)
    except (OSError, can.CanError, ImportError) as exc:
        raise RuntimeError(
            f"cannot open CAN interface {config.interface!r} channel {config.channel!r}: {exc}"
        ) from exc
    if config.interface in ECHOING_INTERFACES and not raw:
        return EchoFilterBus(bus)  # type: ignore[return-value]
    return bus


class EchoFilterBus:
    """Drops the echoes of this bus's own frames (for interfaces that loop them back).

    Every sent frame is remembered as (identifier, data) until its echo comes back (at most
    ``depth`` pending); the E2E counter makes frames of one message distinct over 15 sends.
    """

    def __init__(self, bus: can.BusABC, depth: int = 64) -> None:
        self.bus = bus
        self._pending: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=depth)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._pending.append((msg.arbitration_id, bytes(msg.data)))
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        end = None if timeout is None else time.perf_counter() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.perf_counter())
            msg = self.bus.recv(timeout=left)
            if msg is None:
                return None
            key = (msg.arbitration_id, bytes(msg.data))
            if key in self._pending:
                self._pending.remove(key)
                continue
            return msg

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str):  # everything else goes to the wrapped bus
        return getattr(self.bus, name)


def vcan_available(channel: str = "vcan0") -> bool:
    """True when a SocketCAN interface named ``channel`` exists and can be opened."""
    if not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except Exception:  # any failure means: not usable
        return False
    bus.shutdown()
    return True
