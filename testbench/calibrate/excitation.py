"""Excitation programs for the calibration: what the plant is driven with, open loop.

One program is a list of segments, one per speed of the controller's schedule
(:attr:`gcmpc_fmu.schedule.DesignSpec.vx_grid`). In a segment of ``duration`` s around the grid
speed v_g [m/s]:

- **speed**: the reference ``v_ref(t) = v_g + clip(a_s (t - T/2), -dv, dv)`` with ``a_s``
  uniform in ``[-ax_max, ax_max]`` [m/s^2] (the scenarios' range) and ``dv`` [m/s] under half
  the grid spacing, tracked through the traction demand ``ax_cmd = dv_ref/dt + k_v (v_ref -
  vx)`` (as the scenarios' speed tracking);
- **steering** [rad, road wheel, ISO 8855 left positive]: a sum of ``n_sines`` sines with random
  frequencies in ``[f_lo, f_hi]`` Hz and random phases, normalized to a peak of 1, times an
  amplitude ramping linearly from ``amp_lo`` to ``amp_hi`` of the **peak steering** over the
  segment (so both small and large slips, both directions), then limited to the rack's rate
  limit at v_g (:func:`gcmpc_fmu.steering_limits.rate_limit`, the controller never commands
  faster). The peak steering is the steady-state road-wheel angle at which the linear bicycle
  (nominal vehicle) reaches the nominal front or rear peak slip, whichever comes first;
- **tires**: the six tire scales varying inside the scenario's uncertainty box
  (:class:`testbench.tire_variation.TireVariation`, ``uniform`` draws every ``hold`` s).

Every draw comes from ``numpy.random.default_rng(seed)``: the training and the held-out
programs differ only by their seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcmpc_fmu import steering_limits
from gcmpc_fmu.tire import fiala_peak
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.tire_variation import TireVariation


@dataclass(frozen=True)
class ExcitationSettings:
    """Shape of an excitation program (units in the names)."""

    duration: float = 6.0  # s per speed segment
    ax_max: float = 1.5  # m/s^2, bound of the segment's acceleration
    dv: float = 1.0  # m/s, bound of the speed excursion from the grid speed
    speed_gain: float = 2.0  # 1/s, speed tracking
    ax_limit: float = 4.0  # m/s^2, bound of the traction demand
    n_sines: int = 6
    f_lo: float = 0.1  # Hz
    f_hi: float = 1.5  # Hz
    amp_lo: float = 0.05  # fraction of the peak steering at the segment's start
    amp_hi: float = 1.3  # fraction of the peak steering at its end
    tire_variation: str = "uniform"
    tire_hold: float = 0.5  # s


@dataclass
class Segment:
    """One speed segment: inputs per step (steering [rad], the speed reference [m/s] and its
    acceleration [m/s^2]) and the tire scales."""

    vx_grid: float
    steering: np.ndarray  # rad, per step
    v_ref: np.ndarray  # m/s, per step
    ax: np.ndarray  # m/s^2, per step: the reference's acceleration
    tires: TireVariation
    settings: ExcitationSettings

    def traction_demand(self, k: int, vx: float) -> float:
        s = self.settings
        demand = self.ax[k] + s.speed_gain * (self.v_ref[k] - vx)
        return min(max(demand, -s.ax_limit), s.ax_limit)


def peak_steering(p: VehicleParams, vx: float) -> float:
    """Road-wheel angle [rad] at which the linear bicycle's steady state reaches the nominal
    front or rear peak slip (whichever first) at speed ``vx`` [m/s]."""
    a_f, _ = fiala_peak(p.Cf, p.mu, p.Rmu_f, p.Fz_f)
    a_r, _ = fiala_peak(p.Cr, p.mu, p.Rmu_r, p.Fz_r)
    L = p.a + p.b
    # steady state per unit steering: lateral forces Fyf = m b/L ay, Fyr = m a/L ay with
    # ay = vx r, r = vx / (L + K vx^2) delta; slip = F / C (linear tires)
    K = p.m * (p.b / p.Cf - p.a / p.Cr) / L
    ay_per_delta = vx * vx / (L + K * vx * vx)
    s_f = p.m * p.b / L * ay_per_delta / p.Cf
    s_r = p.m * p.a / L * ay_per_delta / p.Cr
    return float(min(float(a_f) / s_f, float(a_r) / s_r))


def make_program(p: VehicleParams, speeds: tuple[float, ...], h: float, box: UncertaintyBox,
                 seed: int, settings: ExcitationSettings | None = None) -> list[Segment]:
    """The segments of one program (one per speed), reproducible from ``seed``."""
    s = settings or ExcitationSettings()
    rng = np.random.default_rng(seed)
    n = round(s.duration / h)
    t = np.arange(n) * h
    out = []
    for vg in speeds:
        f = rng.uniform(s.f_lo, s.f_hi, s.n_sines)
        ph = rng.uniform(0.0, 2 * math.pi, s.n_sines)
        sig = np.sin(2 * math.pi * f[None, :] * t[:, None] + ph[None, :]).sum(axis=1)
        sig /= max(float(np.max(np.abs(sig))), 1e-12)
        amp = peak_steering(p, vg) * np.linspace(s.amp_lo, s.amp_hi, n)
        raw = sig * amp
        dmax = steering_limits.rate_limit(vg) * h
        steer = np.empty(n)
        prev = 0.0
        for k in range(n):  # rate limit, then the rack's angle limit
            prev = min(max(raw[k], prev - dmax), prev + dmax)
            prev = min(max(prev, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
            steer[k] = prev
        a_s = float(rng.uniform(-s.ax_max, s.ax_max))
        ramp = a_s * (t - 0.5 * s.duration)
        v_ref = vg + np.clip(ramp, -s.dv, s.dv)
        ax = np.where(np.abs(ramp) < s.dv, a_s, 0.0)
        tires = TireVariation(box, s.duration + h, s.tire_variation, s.tire_hold,
                              int(rng.integers(2**31)))
        out.append(Segment(vg, steer, v_ref, ax, tires, s))
    return out
