"""python-can buses chosen by configuration.

``interface`` is ``local`` (:class:`LocalBus`, in-process, the default: every bus on the same
``channel`` string receives the others' frames, not its own, as the very message object that
was sent, since frames are never changed after sending on our path) or any python-can interface
name: ``virtual`` (python-can's in-process bus, which deep-copies each frame per receiver),
``socketcan`` (Linux; the default channel is ``vcan0``), ``udp_multicast``, or any other
installed one. Extra keyword arguments go to :class:`can.Bus` unchanged.
"""

from __future__ import annotations

import collections
import itertools
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import can

LOCAL = "local"

# Interfaces that deliver a bus's own frames back to it; make_bus filters those echoes so that a
# node never mistakes its own frame for a second sender.
ECHOING_INTERFACES = frozenset({"udp_multicast"})
DEFAULT_CHANNELS = {"virtual": "sbw", "socketcan": "vcan0", "udp_multicast": "239.74.163.2"}
IN_PROCESS = frozenset({LOCAL, "virtual"})
_unique = itertools.count()


@dataclass(frozen=True)
class BusConfig:
    """Where the steer-by-wire network lives."""

    interface: str = LOCAL
    channel: str | None = None  # None: the interface's default (a fresh one in-process)
    kwargs: dict[str, Any] = field(default_factory=dict)

    def resolved(self) -> BusConfig:
        """Fill in the default channel; a virtual bus gets a name unique to this process."""
        if self.interface != LOCAL and self.interface not in can.interfaces.VALID_INTERFACES:
            raise ValueError(
                f"unknown python-can interface {self.interface!r}; "
                f"available: {', '.join(available_interfaces())}"
            )
        if self.channel is not None:
            return self
        if self.interface in IN_PROCESS:
            ch = f"sbw{os.getpid()}x{next(_unique)}"
        else:
            ch = DEFAULT_CHANNELS.get(self.interface)
            if ch is None:
                raise ValueError(f"interface {self.interface!r} needs an explicit channel")
        return BusConfig(self.interface, ch, dict(self.kwargs))


def available_interfaces() -> list[str]:
    return sorted(set(can.interfaces.VALID_INTERFACES) | {LOCAL})


def make_bus(config: BusConfig, raw: bool = False, listen: bool = True) -> can.BusABC:
    """Open one node's bus; a clear error names the interface and channel that failed.

    ``raw=True`` skips the own-echo filter (a pure listener such as the recorder).
    ``listen=False``: the node only transmits; the local bus then queues nothing for it (other
    interfaces queue as they do; such a node never reads them).
    """
    if config.interface == LOCAL:
        if config.channel is None:
            raise ValueError("make_bus needs a resolved BusConfig (call .resolved() first)")
        return LocalBus(config.channel, listen=listen)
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


class LocalBus(can.BusABC):
    """In-process bus: each bus on a channel hands the sent message object to the others.

    No copy, no thread unless a receiver waits: ``send`` appends the message to every other
    listening bus's queue and wakes a waiting ``recv``. Frames are immutable on our path (nodes
    build a new message per send), which is what makes sharing the object safe. A bus opened
    with ``listen=False`` (a node that only transmits, e.g. the sensor unit) receives nothing,
    so no frame piles up in a queue nobody reads.
    """

    _channels: ClassVar[dict[str, list[LocalBus]]] = {}  # every open bus, per channel
    _listeners: ClassVar[dict[str, list[LocalBus]]] = {}  # the receiving ones
    _lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, channel: str, listen: bool = True, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"local bus {channel!r}"
        self._channel_name = channel
        self._queue: collections.deque[can.Message] = collections.deque()
        self._ready = threading.Condition()
        self._waiting = False
        self.listen = listen
        with LocalBus._lock:
            LocalBus._channels.setdefault(channel, []).append(self)
            self._peers = LocalBus._listeners.setdefault(channel, [])
            if listen:
                self._peers.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        msg.timestamp = time.time()
        for bus in self._peers:
            if bus is not self:
                bus._queue.append(msg)
                if bus._waiting:
                    with bus._ready:
                        bus._ready.notify()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        q = self._queue
        if q:
            return q.popleft()
        if timeout is not None and timeout <= 0:
            return None
        end = None if timeout is None else time.monotonic() + timeout
        with self._ready:
            self._waiting = True
            try:
                while not q:
                    left = None if end is None else end - time.monotonic()
                    if left is not None and left <= 0:
                        return None
                    self._ready.wait(left)
                return q.popleft()
            finally:
                self._waiting = False

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    def shutdown(self) -> None:
        with LocalBus._lock:
            name = self._channel_name
            buses = LocalBus._channels.get(name, [])
            if self in buses:
                buses.remove(self)
            if self in self._peers:
                self._peers.remove(self)
            if not buses:
                LocalBus._channels.pop(name, None)
                LocalBus._listeners.pop(name, None)
        super().shutdown()
