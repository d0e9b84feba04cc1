"""The handling limits the bench judges a run against, computed by the bench itself.

Two kinds, per instant:

- **true** limits: those of the tire parameters actually in force in the plant at that instant
  (the scales the bench feeds to the FMU): rear and front Fiala peak slips, the front peak force
  magnitude, and the sustainable yaw rate ``mu g / vx`` with the lower of the two axles' friction;
- **robust** limits: the worst case over the whole uncertainty box W (what a controller that does
  not know the realization must respect): the minimum peak slips over W, the sustainable yaw rate
  with the smallest friction in W, and the front no-saturation force ``|F_bar_f|`` at the robust
  front peak slip (the intermediary force of Section II-C: a desired force below it maps, through
  ``F_bar_f^-1``, to a slip at which no tire in W is past its peak).

The bench does not take either from the controller, so a controller cannot grade itself.
Units: rad, rad/s, N. The front-force limits are magnitudes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gcmpc_fmu import uncertain_tire
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

_arctan = np.arctan


@dataclass(frozen=True)
class Limits:
    r_max: float  # rad/s
    alpha_r_peak: float  # rad
    alpha_f_peak: float  # rad
    Fyf_peak: float  # N, front force magnitude limit (true: peak force; robust: see module)


def true_limits(vx: float, p: VehicleParams, scales: dict[str, float]) -> Limits:
    """Limits of the tire in force (``scales`` keyed by plant-interface role, 1 = nominal)."""
    get = scales.get
    mu_f, mu_r = p.mu * get("mu_f_scale", 1.0), p.mu * get("mu_r_scale", 1.0)
    a_r, _ = _peak(p.Cr * get("Cr_scale", 1.0), mu_r, p.Rmu_r * get("Rmu_r_scale", 1.0), p.Fz_r)
    a_f, F_f = _peak(p.Cf * get("Cf_scale", 1.0), mu_f, p.Rmu_f * get("Rmu_f_scale", 1.0), p.Fz_f)
    return Limits(
        r_max=min(mu_f, mu_r) * p.g / max(vx, 1e-3),
        alpha_r_peak=a_r,
        alpha_f_peak=a_f,
        Fyf_peak=abs(F_f),
    )


def _peak(C: float, mu: float, R_mu: float, Fz: float) -> tuple[float, float]:
    """:func:`gcmpc_fmu.tire.fiala_peak` on floats (peak slip [rad], force there [N]): the same
    operations in the same order, numpy's arctan, so the same bits at a tenth of the cost (the
    bench evaluates it every step; ``tests/test_limits.py`` checks the equality)."""
    q = 1.0 / (1.0 - 2.0 * R_mu / 3.0)
    F_peak = mu * Fz * (-q + (2.0 - R_mu) / 3.0 * q**2 - (1.0 - 2.0 * R_mu / 3.0) / 9.0 * q**3)
    return float(_arctan(q * mu * Fz / C)), F_peak


def robust_limits(vx: float, p: VehicleParams, box: UncertaintyBox) -> Limits:
    """Worst case over the box: the peak slip ``atan(q(R) mu Fz / C)`` is smallest at the largest
    C and the smallest mu and R_mu (q = 1/(1 - 2R/3) grows with R)."""
    mu_lo, a_r, a_f, F_f = robust_constants(p, box)
    return Limits(r_max=mu_lo * p.g / max(vx, 1e-3), alpha_r_peak=a_r, alpha_f_peak=a_f,
                  Fyf_peak=F_f)


@lru_cache(maxsize=32)
def robust_constants(p: VehicleParams, box: UncertaintyBox) -> tuple[float, float, float, float]:
    """(mu_min, rear and front robust peak slips [rad], front force limit [N]), once per
    (vehicle, box), from the tabulated envelopes of ``gcmpc_fmu.uncertain_tire``."""
    front, rear = uncertain_tire.axle_envelopes(p, box)
    return (p.mu * (1.0 - box.mu), rear.alpha_peak_robust, front.alpha_peak_robust,
            float(front.F_bar_max))
