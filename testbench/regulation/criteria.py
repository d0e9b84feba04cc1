"""The regulations' pass/fail criteria and metrics, computed from a run's recorded time series.

Pure functions of sampled arrays (``t`` [s], handwheel angle [rad], yaw rate [rad/s], speeds
[m/s], heading [rad], lateral acceleration [m/s^2]); ISO 8855 signs (left positive). The
handwheel record is a held one: the bench applies each sample's angle over its step, so the
beginning and the completion of steer (BOS, COS) are both read on that applied angle, as the
first sample at which it meets its condition (reaches 5 deg; is back at zero). The responses
are read at the instants the regulations define from those (1.0 / 1.75 s after COS, 1.07 s
after BOS) by linear interpolation between samples ("the value for time ... is interpolated").
See docs/regulation.md for the text each function implements and where it deviates (no
filtering of the noise-free plant outputs; BOS / COS on the held record).

- :func:`sine_with_dwell_metrics`: FMVSS 126 S5.2 / S7.11 (UN R140 Annex 3 para. 5.2, 5.9):
  yaw-rate ratios 1.0 s and 1.75 s after completion of steer (COS) to the first yaw-rate peak
  after the steering reversal, lateral displacement of the CG 1.07 s after beginning of steer
  (BOS), whether the run counts for the responsiveness criterion (amplitude >= 5 A), pass.
- :func:`reference_angle_from_sis`: "A" from a slowly increasing steer (linear regression of the
  handwheel angle on the lateral acceleration, evaluated at 0.3 g).
- :func:`step_response_metrics`: ISO 7401 step input: response time, peak response time and
  overshoot of a response (yaw rate, lateral acceleration).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

G = 9.80665  # m/s^2, standard gravity (the regulations' g)
ZERO_TOL_DEG = 1e-6  # deg: a handwheel angle this close to zero is zero (COS)

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# Interpolation helpers
# ---------------------------------------------------------------------------------------------
def _arr(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=float)


def interp_at(t: Array, x: Array, when: float) -> float:
    """x at time ``when`` by linear interpolation; NaN outside the record."""
    if not (t[0] <= when <= t[-1]):
        return math.nan
    return float(np.interp(when, t, x))


def first_crossing(t: Array, x: Array, level: float, after: float = -math.inf,
                   rising: bool = True) -> float:
    """The first time at or after ``after`` at which ``x`` reaches ``level`` (from below when
    ``rising``, from above otherwise), linearly interpolated between the two samples that
    bracket it; NaN when it never does."""
    y = (x - level) if rising else (level - x)
    if not math.isfinite(after) or after < t[0]:
        after = float(t[0])
    if after > t[-1]:
        return math.nan
    later = t > after
    tt = np.concatenate(([after], t[later]))
    yy = np.concatenate(([np.interp(after, t, y)], y[later]))
    hits = np.nonzero(yy >= 0.0)[0]
    if not hits.size:
        return math.nan
    k = int(hits[0])
    if k == 0:
        return float(after)
    y0, y1 = yy[k - 1], yy[k]
    return float(tt[k - 1] + (-y0 / (y1 - y0)) * (tt[k] - tt[k - 1]))


def first_sample_at(t: Array, x: Array, level: float, after: float = -math.inf,
                    rising: bool = True) -> float:
    """The first sample time ``t[k] >= after`` with ``x[k] >= level`` (``<= level`` when not
    ``rising``): the instant a held (zero-order-hold) record first meets the level; NaN when it
    never does."""
    ok = (t >= after) & ((x >= level) if rising else (x <= level))
    k = np.nonzero(ok)[0]
    return float(t[k[0]]) if k.size else math.nan


def trapezoid(t: Array, x: Array, t0: float, t1: float) -> float:
    """Integral of the piecewise-linear interpolant of x over [t0, t1] (inside the record)."""
    if not (t[0] <= t0 <= t1 <= t[-1]):
        return math.nan
    inner = (t > t0) & (t < t1)
    tt = np.concatenate(([t0], t[inner], [t1]))
    xx = np.concatenate(([np.interp(t0, t, x)], x[inner], [np.interp(t1, t, x)]))
    return float(np.sum(0.5 * (xx[1:] + xx[:-1]) * np.diff(tt)))


def cumulative_trapezoid_from(t: Array, x: Array, t0: float) -> tuple[Array, Array]:
    """(times, integral of x from t0) on the grid [t0, samples after t0]."""
    after = t > t0
    tt = np.concatenate(([t0], t[after]))
    xx = np.concatenate(([np.interp(t0, t, x)], x[after]))
    integ = np.concatenate(([0.0], np.cumsum(0.5 * (xx[1:] + xx[:-1]) * np.diff(tt))))
    return tt, integ


# ---------------------------------------------------------------------------------------------
# FMVSS 126 / UN R140: sine with dwell
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SineWithDwellLimits:
    """FMVSS 126 S5.2 limits (UN R140 para. 5.2 has the same numbers)."""

    yaw_ratio_1s: float = 0.35  # S5.2.1: yaw rate 1.0 s after COS <= 35 % of the peak
    yaw_ratio_1_75s: float = 0.20  # S5.2.2: at 1.75 s after COS <= 20 %
    displacement_m: float = 1.83  # S5.2.3: GVWR <= 3,500 kg (1.52 m above)
    displacement_heavy_m: float = 1.52  # S5.2.3: GVWR > 3,500 kg
    heavy_above_kg: float = 3500.0
    displacement_time_s: float = 1.07  # after BOS
    counts_from_factor: float = 5.0  # S5.2.3: runs with a commanded amplitude >= 5 A
    bos_threshold_deg: float = 5.0  # S7.11.6
    zeroing_rate_deg_s: float = 75.0  # S7.11.5.1
    zeroing_hold_s: float = 0.2  # S7.11.5.1
    zeroing_span_s: float = 1.0  # S7.11.5.2
    rate_average_s: float = 0.1  # S7.11.4: moving average of the steering-wheel rate

    def displacement_required(self, gvwr_kg: float) -> float:
        return self.displacement_heavy_m if gvwr_kg > self.heavy_above_kg else self.displacement_m


@dataclass(frozen=True)
class SineWithDwellResult:
    """One sine-with-dwell run judged as FMVSS 126 judges it (times in s from the run start)."""

    standard: str
    direction: str  # "left" | "right": the first half cycle
    amplitude_deg: float  # commanded handwheel amplitude
    amplitude_factor: float  # amplitude / A
    zeroing_end_s: float  # S7.11.5: the steering rate exceeds 75 deg/s (before the steer)
    zeroing_rate_held: bool  # that excursion lasted 200 ms (S7.11.5.1); False: its onset taken
    bos_s: float  # beginning of steer (held record: the first sample at >= 5 deg)
    cos_s: float  # completion of steer (held record: the first sample back at zero)
    peak_yaw_rate: float  # rad/s, first peak after the steering changes sign (signed)
    peak_yaw_rate_time_s: float
    yaw_rate_1s: float  # rad/s at COS + 1.0 s
    yaw_rate_1_75s: float  # rad/s at COS + 1.75 s
    yaw_ratio_1s: float  # yaw_rate_1s / peak (positive: same sense as the peak)
    yaw_ratio_1_75s: float
    lateral_displacement_m: float  # CG, 1.07 s after BOS, towards the first steer
    lateral_displacement_ay_m: float  # the same from the double integral of ay (S5.2.3.1)
    displacement_required_m: float
    yaw_ratio_1s_limit: float  # the limits the run was judged with (S5.2.1: 0.35)
    yaw_ratio_1_75s_limit: float  # (S5.2.2: 0.20)
    counts: bool  # the run counts for the responsiveness criterion (amplitude >= 5 A)
    stable: bool | None  # both yaw-rate criteria met (None: the run could not be judged)
    responsive: bool | None  # displacement met (None when the run does not count or is invalid)
    passed: bool | None  # None: invalid (``error`` says which instant was not found)
    error: str | None = None  # why the run could not be judged (BOS / COS / peak not found)

    @property
    def valid(self) -> bool:
        return self.error is None

    def margins(self) -> dict[str, float]:
        """Normalized margins of the criteria the run is judged by (>= 0: met; the
        ``regulation/<name>`` robustness margins of :mod:`testbench.robustness`):
        ``yaw_ratio_1s`` = 1 - ratio / limit (0.35), ``yaw_ratio_1_75s`` = 1 - ratio / limit
        (0.20), with the limits the run was judged with, and, on a counted run,
        ``lateral_displacement`` = displacement / required - 1. An invalid run has none: it was
        not judged, so it neither passes nor fails a criterion (its ``error`` says why)."""
        if not self.valid:
            return {}
        out = {"yaw_ratio_1s": 1.0 - self.yaw_ratio_1s / self.yaw_ratio_1s_limit,
               "yaw_ratio_1_75s": 1.0 - self.yaw_ratio_1_75s / self.yaw_ratio_1_75s_limit}
        if self.counts:
            out["lateral_displacement"] = (self.lateral_displacement_m
                                           / self.displacement_required_m - 1.0)
        return out

    def as_summary(self) -> dict[str, Any]:
        """The ``summary.json["regulation"]`` block (with ``margins``)."""
        d = asdict(self)
        d["pass"] = d.pop("passed")
        d["margins"] = self.margins()
        return d


def steering_rate(t: Array, hw_deg: Array, average_s: float = 0.1) -> Array:
    """S7.11.4: the derivative of the steering-wheel angle [deg/s], then a centred moving
    average over ``average_s``."""
    rate = np.gradient(hw_deg, t)
    h = float(np.median(np.diff(t)))
    n = max(1, round(average_s / h))
    if n > 1:
        rate = np.convolve(rate, np.ones(n) / n, mode="same")
    return rate


def zeroing_range(t: Array, hw_deg: Array, limits: SineWithDwellLimits = SineWithDwellLimits()
                  ) -> tuple[float, bool]:
    """S7.11.5: the end of the zeroing range and whether its 200 ms condition held.

    S7.11.5.1: the first instant the (absolute) steering-wheel rate exceeds 75 deg/s and stays
    above it for at least 200 ms; if an excursion is shorter, the next one is checked. The zeroing
    range is the 1 s before the steer (S7.11.5) and BOS follows it (S7.11.6), so only excursions
    that begin before the angle first leaves its initial value by the BOS threshold (5 deg) are
    candidates: a later one is already inside the steer (at small amplitudes the excursion around
    the reversal would be taken). When none of them lasts 200 ms (the sine's rate stays above
    75 deg/s for less than 200 ms below about 31 deg handwheel at 0.7 Hz) the onset of the first
    is taken and the flag is False. (NaN, False) when the steer never exceeds 75 deg/s before it
    has moved 5 deg."""
    rate = np.abs(steering_rate(t, hw_deg, limits.rate_average_s))
    above = rate > limits.zeroing_rate_deg_s
    moved = np.nonzero(np.abs(hw_deg - hw_deg[0]) >= limits.bos_threshold_deg)[0]
    t_moved = float(t[moved[0]]) if moved.size else float(t[-1])
    onsets = [k for k in np.nonzero(above)[0] if (k == 0 or not above[k - 1]) and t[k] <= t_moved]
    for k0 in onsets:
        t_end = t[k0] + limits.zeroing_hold_s
        span = (t >= t[k0]) & (t <= t_end)
        if t_end <= t[-1] and bool(np.all(above[span])):
            return float(t[k0]), True
    if onsets:
        return float(t[onsets[0]]), False
    return math.nan, False


def zeroing_range_end(t: Array, hw_deg: Array, limits: SineWithDwellLimits = SineWithDwellLimits()
                      ) -> float:
    """The end of the zeroing range (:func:`zeroing_range`); NaN when it is not found."""
    return zeroing_range(t, hw_deg, limits)[0]


def _zeroed(t: Array, x: Array, t_end: float, span: float) -> Array:
    """S7.11.5: remove the mean over the zeroing range [t_end - span, t_end) (what is recorded
    of it)."""
    sel = (t >= t_end - span) & (t < t_end)
    return x - (float(np.mean(x[sel])) if sel.any() else 0.0)


def sine_with_dwell_metrics(
    t: ArrayLike, handwheel: ArrayLike, r: ArrayLike, vx: ArrayLike, vy: ArrayLike,
    psi: ArrayLike, ay: ArrayLike, *, direction: str, amplitude_deg: float,
    reference_angle_deg: float, gvwr_kg: float | None = None,
    limits: SineWithDwellLimits = SineWithDwellLimits(), standard: str = "FMVSS126",
) -> SineWithDwellResult:
    """Judge one sine-with-dwell run (see the module docstring and docs/regulation.md).

    ``handwheel`` [rad], ``r`` [rad/s], ``vx``, ``vy`` [m/s] (body axes at the CG), ``psi``
    [rad], ``ay`` [m/s^2] (body lateral acceleration at the CG), all sampled at ``t`` [s];
    ``direction`` the first half cycle ("left": counterclockwise, positive in ISO 8855);
    ``gvwr_kg`` picks the displacement limit (default: the nominal vehicle's mass)."""
    if direction not in ("left", "right"):
        raise ValueError(f"direction must be 'left' or 'right', got {direction!r}")
    t, r, vx, vy, psi, ay = (_arr(v) for v in (t, r, vx, vy, psi, ay))
    s = 1.0 if direction == "left" else -1.0
    hw_raw = np.degrees(_arr(handwheel))
    t_zero, zero_held = zeroing_range(t, hw_raw, limits)
    t_ref = t_zero if math.isfinite(t_zero) else float(t[0])
    # the mean is taken over the 1 s before the zeroing end, but not over samples of the steer
    # itself: at small amplitudes the averaged rate passes 75 deg/s a sample or two after the
    # held angle has left its initial value, and those samples would offset the zeroed angle
    moved = np.nonzero(np.abs(hw_raw - hw_raw[0]) > ZERO_TOL_DEG)[0]
    t_win = min(t_ref, float(t[moved[0]])) if moved.size else t_ref
    hw = _zeroed(t, hw_raw, t_win, limits.zeroing_span_s) * s  # > 0 in the first half cycle
    r_z = _zeroed(t, r, t_win, limits.zeroing_span_s)
    ay_z = _zeroed(t, ay, t_win, limits.zeroing_span_s)
    # S7.11.6 BOS: the zeroed angle reaches 5 deg towards the first steer, after the zeroing
    # range; read on the held record, as COS (the first sample the applied angle is there)
    bos = first_sample_at(t, hw, limits.bos_threshold_deg, after=t_ref, rising=True) \
        if math.isfinite(t_zero) else math.nan
    # the steering reversal: the angle goes back through zero after the first peak
    t_rev = first_crossing(t, hw, 0.0, after=bos, rising=False) if math.isfinite(bos) \
        else math.nan
    # second peak (most negative) reached at the start of the dwell; COS (S7.11.7): the angle
    # returns to zero after it
    t_cos = math.nan
    if math.isfinite(t_rev):
        after_rev = t >= t_rev
        k_min = int(np.nonzero(after_rev)[0][0] + np.argmin(hw[after_rev]))
        # "returns to zero": the first sample of the held record within ZERO_TOL_DEG of zero
        # (so that rounding noise of a profile that ends at zero does not push COS to the next
        # sample)
        t_cos = first_sample_at(t, hw, -ZERO_TOL_DEG, after=float(t[k_min]), rising=True)
    # S7.11.8: the first local yaw-rate peak produced by the reversal (opposite to the first
    # steer)
    t_pk, r_pk = math.nan, math.nan
    if math.isfinite(t_rev):
        u = -s * r_z
        ks = np.nonzero(t >= t_rev)[0]
        k_pk = None
        for k in ks[1:-1]:
            if u[k] > 0.0 and u[k] >= u[k - 1] and u[k] > u[k + 1]:
                k_pk = int(k)
                break
        if k_pk is None and ks.size:
            k_pk = int(ks[np.argmax(u[ks])])
        if k_pk is not None:
            t_pk, r_pk = float(t[k_pk]), float(r_z[k_pk])
    r1 = interp_at(t, r_z, t_cos + 1.0) if math.isfinite(t_cos) else math.nan
    r175 = interp_at(t, r_z, t_cos + 1.75) if math.isfinite(t_cos) else math.nan
    ratio1 = r1 / r_pk if (math.isfinite(r_pk) and r_pk != 0.0) else math.nan
    ratio175 = r175 / r_pk if (math.isfinite(r_pk) and r_pk != 0.0) else math.nan
    # S5.2.3 lateral displacement of the CG from its initial straight path, 1.07 s after BOS:
    # the integral of the lateral velocity in the frame of the heading at BOS
    disp = disp_ay = math.nan
    if math.isfinite(bos):
        t1 = bos + limits.displacement_time_s
        psi0 = interp_at(t, psi, bos)
        v_lat = vx * np.sin(psi - psi0) + vy * np.cos(psi - psi0)
        disp = s * trapezoid(t, v_lat, bos, t1)
        if t1 <= t[-1]:
            tt, vlat_ay = cumulative_trapezoid_from(t, ay_z, bos)  # S7.11.9: zero at BOS
            disp_ay = s * trapezoid(tt, vlat_ay, bos, t1)
    factor = amplitude_deg / reference_angle_deg
    counts = factor >= limits.counts_from_factor - 1e-9
    if gvwr_kg is None:
        from gcmpc_fmu.vehicle import VehicleParams

        gvwr_kg = VehicleParams().m
    required = limits.displacement_required(gvwr_kg)
    # a run whose defined instants are not all found cannot be judged: invalid, not a FAIL
    missing = [name for name, v in (("zeroing range", t_zero), ("BOS", bos), ("COS", t_cos),
                                    ("yaw-rate peak", r_pk), ("yaw rate at COS + 1.75 s", r175),
                                    ("displacement at BOS + 1.07 s", disp))
               if not math.isfinite(v) or (name == "yaw-rate peak" and v == 0.0)]
    error = f"not found: {', '.join(missing)}" if missing else None
    stable: bool | None = None
    responsive: bool | None = None
    passed: bool | None = None
    if error is None:
        stable = bool(ratio1 <= limits.yaw_ratio_1s and ratio175 <= limits.yaw_ratio_1_75s)
        responsive = bool(disp >= required) if counts else None
        passed = stable and (responsive is not False)
    return SineWithDwellResult(
        standard=standard, direction=direction, amplitude_deg=float(amplitude_deg),
        amplitude_factor=float(factor), zeroing_end_s=t_zero, zeroing_rate_held=zero_held,
        bos_s=bos, cos_s=t_cos,
        peak_yaw_rate=r_pk, peak_yaw_rate_time_s=t_pk, yaw_rate_1s=r1, yaw_rate_1_75s=r175,
        yaw_ratio_1s=ratio1, yaw_ratio_1_75s=ratio175, lateral_displacement_m=disp,
        lateral_displacement_ay_m=disp_ay, displacement_required_m=required,
        yaw_ratio_1s_limit=limits.yaw_ratio_1s, yaw_ratio_1_75s_limit=limits.yaw_ratio_1_75s,
        counts=counts,
        stable=stable, responsive=responsive, passed=passed, error=error)


# ---------------------------------------------------------------------------------------------
# FMVSS 126 S7.6: A from the slowly increasing steer
# ---------------------------------------------------------------------------------------------
def reference_angle_from_sis(handwheel: ArrayLike, ay: ArrayLike, target: float = 0.3 * G,
                             band: tuple[float, float] = (0.1 * G, 0.375 * G)) -> float:
    """A [deg, handwheel]: least-squares line of the handwheel angle [deg] against the lateral
    acceleration [m/s^2] over the samples with |ay| in ``band``, evaluated at ``target``;
    rounded to 0.1 deg as S7.6.1 says. Raises ValueError when the run did not sweep the band."""
    hw = np.abs(np.degrees(_arr(handwheel)))
    a = np.abs(_arr(ay))
    sel = (a >= band[0]) & (a <= band[1])
    if sel.sum() < 3:
        raise ValueError(f"slowly increasing steer did not sweep |ay| over {band} m/s^2 "
                         f"(max |ay| = {float(np.nanmax(a)):.2f} m/s^2)")
    k, c = np.polyfit(a[sel], hw[sel], 1)
    return round(float(k * target + c), 1)


def amplitude_series(A_deg: float, first: float = 1.5, step: float = 0.5, last: float = 6.5,
                     min_final_deg: float = 270.0, cap_deg: float = 300.0) -> list[float]:
    """FMVSS 126 S7.9.2-S7.9.4 handwheel amplitudes [deg]: 1.5 A, then +0.5 A per run; the final
    run is the greater of 6.5 A and 270 deg, provided 6.5 A <= 300 deg; if any 0.5 A increment up
    to 6.5 A exceeds 300 deg, the final run is 300 deg. No run exceeds the final one."""
    if not A_deg > 0:
        raise ValueError(f"A must be > 0 deg, got {A_deg}")
    final = max(last * A_deg, min_final_deg) if last * A_deg <= cap_deg else cap_deg
    out: list[float] = []
    k = 0
    while True:
        amp = (first + k * step) * A_deg
        if amp > final + 1e-9:
            break
        out.append(round(amp, 6))
        k += 1
    if not out or abs(out[-1] - final) > 1e-6:
        out.append(round(final, 6))
    return out


# ---------------------------------------------------------------------------------------------
# ISO 7401 step input
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepResponse:
    """ISO 7401 step-input time-domain characteristics of one response variable."""

    steady_state: float  # mean over the final window
    response_time_s: float  # 50 % steering -> 90 % of the steady state, first reached
    peak_response_time_s: float  # 50 % steering -> the peak (NaN without overshoot)
    peak: float
    overshoot: float  # (peak - steady) / steady, 0 without overshoot

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def step_steer_t50(t: ArrayLike, handwheel: ArrayLike) -> float:
    """The time [s] the steering-wheel angle reaches 50 % of its final value (ISO 7401 time
    origin), interpolated."""
    t, hw = _arr(t), _arr(handwheel)
    final = float(hw[-1])
    if final == 0.0:
        return math.nan
    return first_crossing(t, hw * math.copysign(1.0, final), 0.5 * abs(final), rising=True)


def step_response_metrics(t: ArrayLike, handwheel: ArrayLike, response: ArrayLike,
                          steady_window_s: float = 1.0) -> StepResponse:
    """ISO 7401 step-input characteristics of ``response`` (yaw rate, lateral acceleration):
    steady state = mean over the last ``steady_window_s`` of the record; response time from the
    50 %-steering instant to the first time the response reaches 90 % of the steady state; peak
    response time to the maximum (in the response's sense) when it exceeds the steady state;
    overshoot (peak - steady) / steady."""
    t, hw, x = _arr(t), _arr(handwheel), _arr(response)
    t50 = step_steer_t50(t, hw)
    ss = float(np.mean(x[t >= t[-1] - steady_window_s]))
    sgn = math.copysign(1.0, ss) if ss != 0.0 else 1.0
    y = sgn * x
    t90 = first_crossing(t, y, 0.9 * abs(ss), after=t50, rising=True)
    after = t >= t50
    k = int(np.nonzero(after)[0][0] + np.argmax(y[after]))
    peak = float(y[k])
    over = (peak - abs(ss)) / abs(ss) if ss != 0.0 else math.nan
    has_peak = over > 1e-6 and k < len(t) - 1
    return StepResponse(steady_state=ss, response_time_s=t90 - t50,
                        peak_response_time_s=float(t[k] - t50) if has_peak else math.nan,
                        peak=sgn * peak, overshoot=over if has_peak else 0.0)
