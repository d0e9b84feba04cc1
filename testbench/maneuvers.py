"""Standard handling maneuvers as driver kinds: sine-with-dwell, step, ramp, ISO 3888-2 lane change.

Every driver returns the handwheel angle [rad] and its rate [rad/s] (ISO 8855: positive turns
left). The profiles are written in road-wheel angles (the paper feeds its reference as a road-wheel
angle, and the regulation's reference angle "A" below is computed for the road wheel); the driver
turns the handwheel ``steering_ratio`` times as far, the vehicle's handwheel / road-wheel ratio,
so the road-wheel request ``handwheel / steering_ratio`` is the profile. The kinds are chosen by
name through :mod:`testbench.drivers`:

- ``sine_with_dwell``: FMVSS 126 / UN ECE R140 (ESC) profile: a 0.7 Hz sine of amplitude
  ``amplitude_factor * reference_angle_deg``; at the third quarter (the second peak, at
  ``3 / (4 f)`` after the start of steer) the angle is held for the dwell (500 ms), then the last
  quarter brings it back to zero. ``reference_angle_deg`` is the regulation's "A" as a road-wheel
  angle: the angle that gives 0.3 g of steady-state lateral acceleration in the slowly increasing
  steer test at 80 km/h (:func:`sis_reference_angle` computes it for a vehicle; the bundled
  scenario holds the value for the paper's Table II vehicle, 1.40 deg). ``max_deg`` caps the
  *handwheel* amplitude (default 300 deg, the regulation's cap; 270 deg is not a cap but the
  floor of the series' final run, which is the greater of 6.5 A and 270 deg, S7.9).
- ``step``: zero, then a constant-rate rise to ``angle_deg`` held (ISO 7401 step input).
- ``ramp``: zero, then a constant rate (ISO 4138 / the R140 slowly increasing steer),
  optionally saturated at ``max_deg``.
- ``double_lane_change``: ISO 3888-2 obstacle-avoidance course (section lengths and lane widths
  from the vehicle width, :class:`LaneChangeCourse`) followed by a pure-pursuit driver on the
  cone-lane centre line (closed loop on X, Y, psi, vx).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

G = 9.80665  # m/s^2, the regulation's g


# ---------------------------------------------------------------------------------------------
# Open-loop profiles
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SineWithDwellDriver:
    """FMVSS 126 S7.9 / UN ECE R140 Annex 3 sine with dwell.

    With ``tau = t - start``, ``w = 2 pi f`` and ``A = sign * amplitude_factor * reference``::

        theta = A sin(w tau)              0 <= tau < 3/(4f)             (first peak +A, then -A)
        theta = -A                        3/(4f) <= tau < 3/(4f) + dwell
        theta = A sin(w (tau - dwell))    3/(4f) + dwell <= tau < 1/f + dwell
        theta = 0                         otherwise

    ``direction = "left"`` steers left (+) first, ``"right"`` right (-) first. ``A`` and
    ``theta`` are road-wheel angles; the handwheel turns ``steering_ratio`` times as far, and its
    amplitude is capped at ``max_deg`` (default 300 deg handwheel, the regulation's cap: the
    S7.9 series ends with the greater of 6.5 A and 270 deg, and no run above 300 deg).
    """

    reference_angle_deg: float = 1.40
    amplitude_factor: float = 6.5
    frequency_hz: float = 0.7
    dwell_s: float = 0.5
    start: float = 1.0
    direction: str = "left"
    max_deg: float = 300.0  # handwheel, the S7.9 cap
    steering_ratio: float = field(kw_only=True)

    def __post_init__(self) -> None:
        if self.direction not in ("left", "right"):
            raise ValueError(f"sine_with_dwell direction must be 'left' or 'right', "
                             f"got {self.direction!r}")
        if not (self.frequency_hz > 0 and self.dwell_s >= 0 and self.reference_angle_deg > 0
                and self.amplitude_factor > 0):
            raise ValueError("sine_with_dwell: frequency, reference angle and amplitude factor "
                             "must be > 0 and the dwell >= 0")

    @property
    def amplitude_deg(self) -> float:
        """Signed road-wheel amplitude [deg] (after the handwheel cap)."""
        a = min(self.amplitude_factor * self.reference_angle_deg,
                self.max_deg / self.steering_ratio)
        return a if self.direction == "left" else -a

    @property
    def end_of_steer(self) -> float:
        """Completion of steer (COS) [s]: start + 1/f + dwell."""
        return self.start + 1.0 / self.frequency_hz + self.dwell_s

    def handwheel(self, t: float, y: Mapping[str, float] | None = None) -> tuple[float, float]:
        tau = t - self.start
        f, A = self.frequency_hz, self.steering_ratio * math.radians(self.amplitude_deg)
        w = 2.0 * math.pi * f
        t_dwell = 0.75 / f
        if tau < 0.0 or tau >= 1.0 / f + self.dwell_s:
            return 0.0, 0.0
        if tau < t_dwell:
            return A * math.sin(w * tau), A * w * math.cos(w * tau)
        if tau < t_dwell + self.dwell_s:
            return -A, 0.0
        s = tau - self.dwell_s
        return A * math.sin(w * s), A * w * math.cos(w * s)


@dataclass(frozen=True)
class StepSteerDriver:
    """Zero until ``start``, then ``rate_deg_s`` until ``angle_deg`` is reached, then held
    (road-wheel angle [deg] and rate [deg/s]; the handwheel turns ``steering_ratio`` times)."""

    angle_deg: float = 2.0
    rate_deg_s: float = 40.0
    start: float = 0.5
    steering_ratio: float = field(kw_only=True)

    def __post_init__(self) -> None:
        if not self.rate_deg_s > 0:
            raise ValueError(f"step steer rate_deg_s must be > 0, got {self.rate_deg_s}")

    def handwheel(self, t: float, y: Mapping[str, float] | None = None) -> tuple[float, float]:
        if t < self.start:
            return 0.0, 0.0
        k = self.steering_ratio
        rise = abs(self.angle_deg) / self.rate_deg_s
        if t - self.start >= rise:
            return k * math.radians(self.angle_deg), 0.0
        sgn = math.copysign(1.0, self.angle_deg)
        return (k * math.radians(sgn * self.rate_deg_s * (t - self.start)),
                k * math.radians(sgn * self.rate_deg_s))


@dataclass(frozen=True)
class RampSteerDriver:
    """Zero until ``start``, then ``rate_deg_s * (t - start)``, saturated at ``max_deg``
    (road-wheel rate [deg/s] and angle [deg]; the handwheel turns ``steering_ratio`` times)."""

    rate_deg_s: float = 1.0
    start: float = 0.5
    max_deg: float = 90.0
    steering_ratio: float = field(kw_only=True)

    def __post_init__(self) -> None:
        if self.rate_deg_s == 0 or not self.max_deg > 0:
            raise ValueError("ramp steer: rate_deg_s must be nonzero and max_deg > 0")

    def handwheel(self, t: float, y: Mapping[str, float] | None = None) -> tuple[float, float]:
        if t < self.start:
            return 0.0, 0.0
        k = self.steering_ratio
        a = self.rate_deg_s * (t - self.start)
        if abs(a) >= self.max_deg:
            return k * math.radians(math.copysign(self.max_deg, a)), 0.0
        return k * math.radians(a), k * math.radians(self.rate_deg_s)


def sis_reference_angle(vx: float = 80.0 / 3.6, ay: float = 0.3 * G,
                        params: object | None = None) -> float:
    """The R140 / FMVSS 126 reference angle "A" [deg] (road wheel): the steering angle at which
    the nonlinear single-track model (``gcmpc_fmu.vehicle``, Fiala tires, nominal scales) is in a
    steady turn with lateral acceleration ``ay`` [m/s^2] at constant speed ``vx`` [m/s].

    Steady state: dvy/dt = dr/dt = 0 at fixed vx, so ay = vx r. Solved with scipy (fsolve for
    (vy, r) given delta, brentq on delta). The linear (understeer-gradient) value
    ``ay (L + K vx^2) / vx^2`` with ``K = m (b/Cf - a/Cr) / L`` is a lower bound (1.33 deg for
    Table II at 80 km/h; the Fiala tires give 1.40 deg).
    """
    from scipy.optimize import brentq, fsolve

    from gcmpc_fmu.vehicle import VehicleParams, derivatives

    p = params if isinstance(params, VehicleParams) else VehicleParams()

    def ay_of(delta: float) -> float:
        def res(z: np.ndarray) -> np.ndarray:
            x = np.array([0.0, 0.0, 0.0, vx, z[0], z[1], 0.0])
            return derivatives(x, delta, 0.0, p)[4:6]

        _, r = fsolve(res, [0.0, delta * vx / p.L], xtol=1e-12)
        return vx * float(r)

    K = p.m * (p.b / p.Cf - p.a / p.Cr) / p.L  # rad/(m/s^2), understeer gradient
    linear = ay * (p.L + K * vx**2) / vx**2  # rad, lower bound of the nonlinear angle
    return math.degrees(brentq(lambda d: ay_of(d) - ay, 0.5 * linear, 2.0 * linear, xtol=1e-14))


def measure_reference_angle(handwheel: np.ndarray, ay: np.ndarray, target: float = 0.3 * G,
                            band: tuple[float, float] = (0.25 * G, 0.35 * G)) -> float:
    """A [same unit as ``handwheel``] measured from a slowly increasing steer, as the regulation
    does: a linear fit of the steering angle against lateral acceleration over ``band`` [m/s^2],
    evaluated at ``target`` (pass the road-wheel request for a road-wheel A)."""
    sel = (np.abs(ay) >= band[0]) & (np.abs(ay) <= band[1])
    if sel.sum() < 3:
        raise ValueError("ramp steer did not sweep the lateral-acceleration band "
                         f"{band} m/s^2 (max |ay| = {np.nanmax(np.abs(ay)):.2f})")
    k, c = np.polyfit(np.abs(ay[sel]), np.abs(handwheel[sel]), 1)
    return float(k * target + c)


# ---------------------------------------------------------------------------------------------
# ISO 3888-2 obstacle avoidance (double lane change)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LaneChangeCourse:
    """ISO 3888-2:2011 track for a vehicle of width ``vehicle_width`` [m], in the global frame.

    Sections along X from ``x0``: 1 entry lane 12 m long, width 1.1 W + 0.25; 2 lane change
    13.5 m; 3 side lane 11 m, width W + 1; 4 lane change 12.5 m; 5 exit lane 12 m, width
    1.3 W + 0.25 (at least 3 m); 61 m in all. Lateral placement (our reading of the standard's
    Figure 1): lanes 1 and 5 share their right-hand cone line; the side lane is to the left with
    its right-hand line 1 m left of lane 1's left-hand line (the 1 m lateral offset). Y = 0 is
    lane 1's centre line, so a vehicle starting at the origin heading along X enters it centred.
    """

    vehicle_width: float = 1.70
    x0: float = 15.0

    LENGTHS = (12.0, 13.5, 11.0, 12.5, 12.0)

    @property
    def widths(self) -> tuple[float, float, float]:
        W = self.vehicle_width
        return 1.1 * W + 0.25, W + 1.0, max(1.3 * W + 0.25, 3.0)

    def section_bounds(self) -> list[tuple[float, float]]:
        """(x_start, x_end) [m] of the five sections."""
        out, x = [], self.x0
        for length in self.LENGTHS:
            out.append((x, x + length))
            x += length
        return out

    def lanes(self) -> list[tuple[float, float, float, float]]:
        """The three cone lanes as (x_start, x_end, y_right, y_left) [m]."""
        w1, w3, w5 = self.widths
        s = self.section_bounds()
        yr = -w1 / 2
        y3r = yr + w1 + 1.0
        return [(*s[0], yr, yr + w1), (*s[2], y3r, y3r + w3), (*s[4], yr, yr + w5)]

    def centre_line(self, x: float | np.ndarray) -> np.ndarray:
        """Target lateral position Y(X) [m]: the lane centres, joined over sections 2 and 4 by
        a cosine blend (continuous slope)."""
        x = np.asarray(x, dtype=float)
        (l1, l3, l5), s = self.lanes(), self.section_bounds()
        c1, c3, c5 = ((ln[2] + ln[3]) / 2 for ln in (l1, l3, l5))

        def blend(xa: float, xb: float, ya: float, yb: float) -> np.ndarray:
            u = np.clip((x - xa) / (xb - xa), 0.0, 1.0)
            return ya + (yb - ya) * 0.5 * (1.0 - np.cos(np.pi * u))

        return np.where(x < s[2][0], blend(*s[1], c1, c3), blend(*s[3], c3, c5))

    def clearance(self, X: np.ndarray, Y: np.ndarray, psi: np.ndarray, length: float = 4.2
                  ) -> np.ndarray:
        """Per sample, the smallest distance [m] of the vehicle footprint (a ``length`` x W
        rectangle centred on the CG) to the cone lines of the lane its corners are in; negative
        means a corner is outside the lane (a cone hit). +inf where no corner is in a lane."""
        X, Y, psi = (np.asarray(v, dtype=float) for v in (X, Y, psi))
        c, s = np.cos(psi), np.sin(psi)
        out = np.full(X.shape, np.inf)
        for dx in (length / 2, -length / 2):
            for dy in (self.vehicle_width / 2, -self.vehicle_width / 2):
                xc, yc = X + c * dx - s * dy, Y + s * dx + c * dy
                for xa, xb, yr, yl in self.lanes():
                    inside = (xc >= xa) & (xc <= xb)
                    m = np.minimum(yc - yr, yl - yc)
                    out = np.where(inside, np.minimum(out, m), out)
        return out


class DoubleLaneChangeDriver:
    """Pure-pursuit driver on the ISO 3888-2 centre line.

    The look-ahead point is on the centre line at ``X_r + L_d`` ahead of the rear axle
    ``(X_r, Y_r) = (X - b cos psi, Y - b sin psi)`` with ``L_d = max(preview_min, preview_time
    vx)``; with ``eta`` the angle of the look-ahead point from the heading, the road-wheel angle
    is the pure-pursuit law ``atan(2 L sin(eta) / l_d)`` (``l_d`` the distance to the point),
    limited to ``max_deg`` (road wheel); the handwheel is ``steering_ratio`` times it. The rate
    is the backward difference of successive calls (zero on the first).
    """

    def __init__(self, vehicle_width: float = 1.70, course_start: float = 15.0,
                 preview_time: float = 0.6, preview_min: float = 4.0, wheelbase: float = 2.47,
                 rear_axle: float = 1.40, max_deg: float = 30.0, *, steering_ratio: float
                 ) -> None:
        if not (vehicle_width > 0 and preview_time >= 0 and preview_min > 0 and wheelbase > 0):
            raise ValueError("double_lane_change: vehicle_width, preview_min, wheelbase must be "
                             "> 0 and preview_time >= 0")
        self.course = LaneChangeCourse(vehicle_width=vehicle_width, x0=course_start)
        self.preview_time, self.preview_min = preview_time, preview_min
        self.wheelbase, self.rear_axle = wheelbase, rear_axle
        self.max_rad = math.radians(max_deg)
        self.steering_ratio = steering_ratio
        self._last: tuple[float, float] | None = None

    def handwheel(self, t: float, y: Mapping[str, float]) -> tuple[float, float]:
        try:
            X, Y, psi, vx = y["X"], y["Y"], y["psi"], y["vx"]
        except KeyError as exc:
            raise ValueError(f"double_lane_change needs the plant output {exc} "
                             "(X, Y, psi, vx)") from None
        xr, yr = X - self.rear_axle * math.cos(psi), Y - self.rear_axle * math.sin(psi)
        ld_x = max(self.preview_min, self.preview_time * vx)
        xp = xr + ld_x
        yp = float(self.course.centre_line(xp))
        eta = math.atan2(yp - yr, xp - xr) - psi
        ld = math.hypot(xp - xr, yp - yr)
        delta = math.atan(2.0 * self.wheelbase * math.sin(eta) / ld)
        delta = max(-self.max_rad, min(self.max_rad, delta))
        hw = self.steering_ratio * delta
        rate = 0.0
        if self._last is not None and t > self._last[0]:
            rate = (hw - self._last[1]) / (t - self._last[0])
        self._last = (t, hw)
        return hw, rate
