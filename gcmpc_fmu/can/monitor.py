"""Angle / rate safety monitor of the road-wheel angle command, as production angle interfaces do.

Two limits, applied to every command before it is encoded (rad, rad/s, left positive):

* absolute angle: ``|delta| <= angle_max``;
* speed-dependent angle rate: ``|delta_k - delta_{k-1}| <= rate_max(|vx|) * dt``, ``rate_max``
  linearly interpolated in a table over ``|vx|`` (held constant beyond its ends). High speed
  gets the small rate: a fast road-wheel motion at speed is what makes a faulty command
  dangerous, while the driver's own slaloms stay well inside the table.

A non-finite target is never passed on: the monitor keeps the previous command and reports it.
The default limits come from :mod:`gcmpc_fmu.steering_limits` (shared with the controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcmpc_fmu import steering_limits


@dataclass(frozen=True)
class MonitorConfig:
    """Limits of the safety monitor (SI)."""

    angle_max: float = steering_limits.ANGLE_MAX  # rad
    rate_vx: tuple[float, ...] = steering_limits.RATE_VX  # m/s, ascending
    rate_max: tuple[float, ...] = steering_limits.RATE_MAX  # rad/s
    intervention_threshold: float = math.radians(0.1)  # rad, |cmd - driver| flagged above

    def __post_init__(self) -> None:
        if not (self.angle_max > 0 and math.isfinite(self.angle_max)):
            raise ValueError(f"angle_max must be positive and finite, got {self.angle_max}")
        if len(self.rate_vx) != len(self.rate_max) or len(self.rate_vx) < 1:
            raise ValueError("rate_vx and rate_max must have the same non-zero length")
        if any(b <= a for a, b in zip(self.rate_vx, self.rate_vx[1:], strict=False)):
            raise ValueError(f"rate_vx must be strictly ascending, got {self.rate_vx}")
        if any(not (r > 0 and math.isfinite(r)) for r in self.rate_max):
            raise ValueError(f"rate_max entries must be positive and finite, got {self.rate_max}")


@dataclass(frozen=True)
class MonitorResult:
    delta: float  # rad, the command after the monitor
    angle_limited: bool
    rate_limited: bool
    target_invalid: bool  # the target was NaN / Inf and was replaced by the previous command


class AngleRateMonitor:
    """Applies :class:`MonitorConfig` to a target given the previous command."""

    def __init__(self, config: MonitorConfig | None = None) -> None:
        self.config = config or MonitorConfig()

    def rate_limit(self, vx: float) -> float:
        """rad/s allowed at longitudinal speed ``vx`` [m/s]; NaN speed gets the smallest rate."""
        c = self.config
        if not math.isfinite(vx):
            return min(c.rate_max)
        return steering_limits.interp(abs(vx), c.rate_vx, c.rate_max)

    def apply(self, target: float, previous: float | None, vx: float, dt: float) -> MonitorResult:
        """Limit ``target`` [rad]; ``previous`` is the last command sent (None: no rate limit)."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        c = self.config
        invalid = not math.isfinite(target)
        if invalid:
            target = previous if previous is not None and math.isfinite(previous) else 0.0
        delta = target
        rate_limited = False
        if previous is not None and math.isfinite(previous):
            step = self.rate_limit(vx) * dt
            if delta > previous + step:
                delta, rate_limited = previous + step, True
            elif delta < previous - step:
                delta, rate_limited = previous - step, True
        angle_limited = abs(delta) > c.angle_max
        if angle_limited:
            delta = math.copysign(c.angle_max, delta)
        return MonitorResult(float(delta), angle_limited, rate_limited, invalid)
