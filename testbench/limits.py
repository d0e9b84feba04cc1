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

from gcmpc_fmu import uncertain_tire
from gcmpc_fmu.tire import fiala_peak
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams


@dataclass(frozen=True)
class Limits:
    r_max: float  # rad/s
    alpha_r_peak: float  # rad
    alpha_f_peak: float  # rad
    Fyf_peak: float  # N, front force magnitude limit (true: peak force; robust: see module)


def true_limits(vx: float, p: VehicleParams, scales: dict[str, float]) -> Limits:
    """Limits of the tire in force (``scales`` keyed by plant-interface role, 1 = nominal)."""
    s = {k: scales.get(k, 1.0) for k in ("Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
                                          "Rmu_f_scale", "Rmu_r_scale")}
    mu_f, mu_r = p.mu * s["mu_f_scale"], p.mu * s["mu_r_scale"]
    a_r, _ = fiala_peak(p.Cr * s["Cr_scale"], mu_r, p.Rmu_r * s["Rmu_r_scale"], p.Fz_r)
    a_f, F_f = fiala_peak(p.Cf * s["Cf_scale"], mu_f, p.Rmu_f * s["Rmu_f_scale"], p.Fz_f)
    return Limits(
        r_max=min(mu_f, mu_r) * p.g / max(vx, 1e-3),
        alpha_r_peak=float(a_r),
        alpha_f_peak=float(a_f),
        Fyf_peak=abs(float(F_f)),
    )


def robust_limits(vx: float, p: VehicleParams, box: UncertaintyBox) -> Limits:
    """Worst case over the box: the peak slip ``atan(q(R) mu Fz / C)`` is smallest at the largest
    C and the smallest mu and R_mu (q = 1/(1 - 2R/3) grows with R)."""
    mu_lo, a_r, a_f, F_f = _robust_constants(p, box)
    return Limits(r_max=mu_lo * p.g / max(vx, 1e-3), alpha_r_peak=a_r, alpha_f_peak=a_f,
                  Fyf_peak=F_f)


@lru_cache(maxsize=32)
def _robust_constants(p: VehicleParams, box: UncertaintyBox) -> tuple[float, float, float, float]:
    """(mu_min, rear and front robust peak slips [rad], front force limit [N]), once per
    (vehicle, box), from the tabulated envelopes of ``gcmpc_fmu.uncertain_tire``."""
    front, rear = uncertain_tire.axle_envelopes(p, box)
    return (p.mu * (1.0 - box.mu), rear.alpha_peak_robust, front.alpha_peak_robust,
            float(front.F_bar_max))
