"""python-can buses chosen by configuration.

``interface`` is any python-can interface name: ``virtual`` (in-process, the default; every Bus
on the same ``channel`` string sees the others' frames, not its own), ``socketcan`` (Linux; the
default channel is ``vcan0``), ``udp_multicast``, or any other installed one. Extra keyword
arguments go to :class:`can.Bus` unchanged.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from typing import Any

import can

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


def make_bus(config: BusConfig) -> can.BusABC:
    """Open one node's bus; a clear error names the interface and channel that failed."""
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
        return can.Bus(interface=config.interface, channel=config.channel, **kwargs)
    except (OSError, can.CanError, ImportError) as exc:
        raise RuntimeError(
            f"cannot open CAN interface {config.interface!r} channel {config.channel!r}: {exc}"
        ) from exc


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
