"""Driver models: the handwheel angle the driver holds.

A driver returns, at time ``t`` and given the plant's current outputs ``y`` (SI, keyed by plant
interface role: vx, vy, r, X, Y, psi, ...; open-loop drivers ignore it), the handwheel angle [rad]
(ISO 8855: positive turns left) and its rate [rad/s]; the road-wheel request is the handwheel angle
divided by the steer-by-wire ratio. New driver kinds register in ``DRIVERS`` (``register_driver``)
and are chosen by ``[driver] kind`` in a scenario file.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol


class Driver(Protocol):
    steering_ratio: float

    def handwheel(self, t: float, y: Mapping[str, float]) -> tuple[float, float]:
        """(angle [rad], rate [rad/s]) at time ``t`` [s] with plant outputs ``y``."""
        ...


@dataclass(frozen=True)
class SineDriver:
    """theta(t) = A sin(2 pi f (t - t_start)) for t >= t_start, else 0."""

    amplitude_deg: float = 10.0
    frequency_hz: float = 0.5
    start: float = 0.0
    steering_ratio: float = 1.0

    def handwheel(self, t: float, y: Mapping[str, float] | None = None) -> tuple[float, float]:
        if t < self.start:
            return 0.0, 0.0
        w = 2.0 * math.pi * self.frequency_hz
        a = math.radians(self.amplitude_deg)
        return a * math.sin(w * (t - self.start)), a * w * math.cos(w * (t - self.start))


DRIVERS: dict[str, Callable[..., Driver]] = {"sine": SineDriver}


def register_driver(kind: str, factory: Callable[..., Driver]) -> None:
    """Make ``factory(**table)`` available as ``[driver] kind = "<kind>"``."""
    DRIVERS[kind] = factory


def make_driver(spec: dict[str, Any]) -> Driver:
    """Build a driver from a scenario's ``[driver]`` table."""
    spec = dict(spec)
    kind = spec.pop("kind", "sine")
    if kind not in DRIVERS:
        import testbench.maneuvers  # noqa: F401  (registers the standard maneuvers' drivers)
    try:
        factory = DRIVERS[kind]
    except KeyError:
        raise ValueError(f"unknown driver kind {kind!r}; known: {', '.join(DRIVERS)}") from None
    try:
        return factory(**spec)
    except TypeError as exc:
        raise ValueError(f"driver {kind!r}: {exc}") from None
