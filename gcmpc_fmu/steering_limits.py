"""The road-wheel angle and angle-rate limits of the steer-by-wire rack, in one place.

Used by the ECU's safety monitor (:class:`gcmpc_fmu.can.monitor.MonitorConfig` takes its
defaults from here), the rack's own monitor (``testbench.can_nodes``) and the DAS controller
(:mod:`gcmpc_fmu.das`), which keeps its own command under a fraction of the same rate limit so
that the monitors are only a safety net.

Rate limit: linear in the table below over ``|vx|`` [m/s], held constant beyond its ends (high
speed gets the small rate: a fast road-wheel motion at speed is what makes a faulty command
dangerous). Angle limit of the rack's monitor: linear in ``ANGLE_VX`` / ``ANGLE_LIMIT`` over
``|vx|``, held beyond the ends, at least twice what the GCMPC commands on the paper's slalom at
each speed (11.6 deg at 10 m/s, 6.3 deg at 20 m/s, 4.3 deg at 28 m/s). Units: rad, rad/s, m/s;
signs ISO 8855 (left positive; the limits are symmetric).
"""

from __future__ import annotations

import math

__all__ = ["ANGLE_LIMIT", "ANGLE_MAX", "ANGLE_VX", "RATE_MAX", "RATE_VX", "angle_limit",
           "interp", "rate_limit"]

ANGLE_MAX: float = math.radians(35.0)  # rad, |road-wheel angle command|
RATE_VX: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0, 40.0)  # m/s, ascending
RATE_MAX: tuple[float, ...] = tuple(math.radians(d) for d in (90.0, 70.0, 50.0, 40.0, 35.0))
ANGLE_VX: tuple[float, ...] = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0)  # m/s, ascending
ANGLE_LIMIT: tuple[float, ...] = tuple(math.radians(d) for d in (35.0, 35.0, 25.0, 14.0, 10.0, 8.0))


def rate_limit(vx: float, rate_vx: tuple[float, ...] = RATE_VX,
               rate_max: tuple[float, ...] = RATE_MAX) -> float:
    """Allowed |d delta / dt| [rad/s] at longitudinal speed ``vx`` [m/s] (the table interpolated
    linearly in |vx|, held beyond its ends); a non-finite speed gets the smallest rate."""
    if len(rate_vx) != len(rate_max) or not rate_vx:
        raise ValueError("rate_vx and rate_max must have the same non-zero length")
    if not math.isfinite(vx):
        return float(min(rate_max))
    return interp(abs(vx), rate_vx, rate_max)


def angle_limit(vx: float) -> float:
    """Allowed |road-wheel angle| [rad] at longitudinal speed ``vx`` [m/s] (the angle table
    interpolated linearly in |vx|, held beyond its ends); a non-finite speed gets the smallest."""
    if not math.isfinite(vx):
        return float(min(ANGLE_LIMIT))
    return interp(abs(vx), ANGLE_VX, ANGLE_LIMIT)


def interp(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    """``numpy.interp(x, xp, fp)`` for one finite ``x`` and a short ascending table, on Python
    floats with numpy's own formula (``slope * (x - xp[j]) + fp[j]``, the knot's value at a
    knot, the end values beyond the ends): the same result (``tests/test_can_monitor.py``
    checks it against numpy) at a tenth of the cost of the array call, which the ECU, the rack
    and the controller pay every cycle."""
    if x <= xp[0]:
        return float(fp[0])
    n = len(xp)
    if x >= xp[n - 1]:
        return float(fp[n - 1])
    j = 0
    while xp[j + 1] <= x:
        j += 1
    if x == xp[j]:
        return float(fp[j])
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return float(slope * (x - xp[j]) + fp[j])
