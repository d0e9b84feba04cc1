"""Driver models: the handwheel angle the driver holds.

A driver returns, at time ``t`` and given the plant's current outputs ``y`` (SI, keyed by plant
interface role: vx, vy, r, X, Y, psi, ...; open-loop drivers ignore it), the handwheel angle [rad]
(ISO 8855: positive turns left) and its rate [rad/s]. A driver's profile is written in road-wheel
angles (what a scenario file states); the driver turns the handwheel ``steering_ratio`` times as
far (the vehicle's handwheel / road-wheel ratio, :class:`gcmpc_fmu.vehicle.VehicleParams`), so
that the road-wheel request ``handwheel / steering_ratio`` is the profile itself. The kinds are
chosen by ``[driver] kind`` in a scenario file (:mod:`testbench.drivers`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol


class Driver(Protocol):
    steering_ratio: float  # -, handwheel / road-wheel angle

    def handwheel(self, t: float, y: Mapping[str, float]) -> tuple[float, float]:
        """(handwheel angle [rad], its rate [rad/s]) at time ``t`` [s] with plant outputs ``y``."""
        ...


@dataclass(frozen=True)
class SineDriver:
    """Road-wheel request A sin(2 pi f (t - t_start)) for t >= t_start, else 0; the handwheel
    turns ``steering_ratio`` times that. ``amplitude_deg``: A [deg, road wheel]."""

    amplitude_deg: float = 10.0
    frequency_hz: float = 0.5
    start: float = 0.0
    steering_ratio: float = field(kw_only=True)

    def handwheel(self, t: float, y: Mapping[str, float] | None = None) -> tuple[float, float]:
        if t < self.start:
            return 0.0, 0.0
        w = 2.0 * math.pi * self.frequency_hz
        a = self.steering_ratio * math.radians(self.amplitude_deg)
        return a * math.sin(w * (t - self.start)), a * w * math.cos(w * (t - self.start))
