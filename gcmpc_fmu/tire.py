"""Fiala brush tire: lateral force, local cornering stiffness, peak and normal loads.

Units: SI. Slip angle ``alpha`` in rad, forces in N, cornering stiffness ``C`` in N/rad.
Sign convention (ISO 8855, as in the paper's Section II): the lateral force opposes the slip,
``F_y = -C alpha`` for small slip, so a positive slip angle gives a negative force.

Equations (paper eq. 2-3, with ``f = C tan(alpha)``):

    unsaturated, |alpha| <= alpha_sl = atan(3 mu Fz / C):
        F_y = -f + (2 - R_mu)/(3 mu Fz) |f| f - (1 - 2 R_mu / 3)/(3 mu Fz)^2 f^3
    saturated:
        F_y = -sign(alpha) mu R_mu Fz

The force is continuous at ``alpha_sl`` (both branches give ``-mu R_mu Fz``).

Peak: with ``s = f/(mu Fz)``, dF/df = 0 is ``(1 - 2R/3) s^2 - 2 (2 - R) s + 3 = 0``; the smaller
root is ``q = 1/(1 - 2R/3)``, so ``alpha_peak = atan(q mu Fz / C)`` and

    F_peak = mu Fz (-q + (2 - R)/3 q^2 - (1 - 2R/3)/9 q^3)

(the paper prints ``+`` on the cubic term; that is a typo: evaluate eq. 2 at ``f = q mu Fz``).
This module is the Python reference of the C plant in ``fmu_build`` and is reused by the
controller's uncertain tire model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

G_STANDARD = 9.81  # m/s^2, the value used for the paper's oracles


@dataclass(frozen=True)
class FialaTire:
    """Parameters of one axle's Fiala tire.

    C: cornering stiffness [N/rad] (> 0); mu: static friction coefficient [-] (> 0);
    R_mu: dynamic/static friction ratio [-] (0 < R_mu <= 1); Fz: normal load [N] (> 0).
    """

    C: float
    mu: float
    R_mu: float
    Fz: float

    def force(self, alpha: ArrayLike) -> NDArray[np.float64]:
        return fiala_force(alpha, self.C, self.mu, self.R_mu, self.Fz)

    def stiffness(self, alpha: ArrayLike) -> NDArray[np.float64]:
        return fiala_stiffness(alpha, self.C, self.mu, self.R_mu, self.Fz)

    def peak(self) -> tuple[float, float]:
        a, f = fiala_peak(self.C, self.mu, self.R_mu, self.Fz)
        return float(a), float(f)


def saturation_slip(C: ArrayLike, mu: ArrayLike, Fz: ArrayLike) -> NDArray[np.float64]:
    """Slip angle [rad] where the Fiala force switches to the saturated branch."""
    return np.arctan(3.0 * np.asarray(mu) * np.asarray(Fz) / np.asarray(C))


def fiala_force(
    alpha: ArrayLike, C: ArrayLike, mu: ArrayLike, R_mu: ArrayLike, Fz: ArrayLike
) -> NDArray[np.float64]:
    """Lateral tire force F_y [N] at slip angle ``alpha`` [rad]; broadcasts over all arguments."""
    alpha = np.asarray(alpha, dtype=float)
    C, mu, R_mu, Fz = (np.asarray(v, dtype=float) for v in (C, mu, R_mu, Fz))
    muFz = mu * Fz
    f = C * np.tan(np.clip(alpha, -np.pi / 2 + 1e-9, np.pi / 2 - 1e-9))
    unsat = (
        -f
        + (2.0 - R_mu) / (3.0 * muFz) * np.abs(f) * f
        - (1.0 - 2.0 * R_mu / 3.0) / (3.0 * muFz) ** 2 * f**3
    )
    sat = -np.sign(alpha) * muFz * R_mu
    return np.where(np.abs(alpha) <= saturation_slip(C, mu, Fz), unsat, sat)


def fiala_stiffness(
    alpha: ArrayLike, C: ArrayLike, mu: ArrayLike, R_mu: ArrayLike, Fz: ArrayLike
) -> NDArray[np.float64]:
    """Local cornering stiffness ``C_hat = -dF_y/dalpha`` [N/rad]; zero on the saturated branch."""
    alpha = np.asarray(alpha, dtype=float)
    C, mu, R_mu, Fz = (np.asarray(v, dtype=float) for v in (C, mu, R_mu, Fz))
    muFz = mu * Fz
    f = C * np.tan(alpha)
    dF_df = (
        -1.0
        + 2.0 * (2.0 - R_mu) / (3.0 * muFz) * np.abs(f)
        - 3.0 * (1.0 - 2.0 * R_mu / 3.0) / (3.0 * muFz) ** 2 * f**2
    )
    df_dalpha = C / np.cos(alpha) ** 2
    unsat = -dF_df * df_dalpha
    return np.where(np.abs(alpha) <= saturation_slip(C, mu, Fz), unsat, 0.0)


def fiala_peak(
    C: ArrayLike, mu: ArrayLike, R_mu: ArrayLike, Fz: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Peak slip angle [rad] (> 0) and the force [N] there (< 0, the force at +alpha_peak)."""
    C, mu, R_mu, Fz = (np.asarray(v, dtype=float) for v in (C, mu, R_mu, Fz))
    q = 1.0 / (1.0 - 2.0 * R_mu / 3.0)
    F_peak = mu * Fz * (-q + (2.0 - R_mu) / 3.0 * q**2 - (1.0 - 2.0 * R_mu / 3.0) / 9.0 * q**3)
    alpha_peak = np.arctan(q * mu * Fz / C)
    return alpha_peak, F_peak


def static_normal_loads(m: float, a: float, b: float, g: float = G_STANDARD) -> tuple[float, float]:
    """Static axle normal loads (Fz_f, Fz_r) [N] of a single-track vehicle: m g b/L, m g a/L."""
    L = a + b
    return m * g * b / L, m * g * a / L
