"""Nonlinear single-track (bicycle) vehicle: the Python reference of the plant FMU.

Frames and signs: ISO 8855 vehicle axes (x forward, y left, z up); yaw rate ``r`` and road-wheel
angle ``delta`` positive to the left; global frame (X, Y) with heading ``psi`` from X. SI units.

State ``x = [X, Y, psi, vx, vy, r, delta]`` (m, m, rad, m/s, m/s, rad/s, rad). ``delta`` is the
actual road-wheel angle; it is a dynamic state only when the steering actuator is enabled,
otherwise it equals the command ``delta_cmd`` and its derivative is zero.

Equations (no small-angle shortcuts):

    alpha_f = atan((vy + a r) / vx_s) - delta,   alpha_r = atan((vy - b r) / vx_s)
    vx_s    = max(vx, vx_min)                    (low-speed regularization, see below)
    Fyf, Fyr: Fiala (gcmpc_fmu.tire) with Fz_f = m g b/L, Fz_r = m g a/L
    m (dvx/dt - vy r) = m ax_cmd - Fyf sin(delta)
    m (dvy/dt + vx r) = Fyf cos(delta) + Fyr
    Iz dr/dt         = a Fyf cos(delta) - b Fyr
    dX/dt = vx cos(psi) - vy sin(psi),  dY/dt = vx sin(psi) + vy cos(psi),  dpsi/dt = r

``ax_cmd`` is the traction force demand per unit mass [m/s^2] (an ideal drive that delivers
``m ax_cmd``): vx then follows ``ax_cmd`` up to the small cornering terms.

Low speed: the slip angles are singular at vx = 0. Below ``vx_min`` the slip angles use vx_min in
place of vx (so they stay finite and the lateral dynamics stay damped), and the longitudinal speed
is not allowed to become negative (dvx/dt is clipped at 0 when vx <= 0). Nothing here can produce a
NaN or Inf for finite inputs.

Actuator (optional): first-order lag with time constant ``tau`` and rate limit ``rate_max``:
``ddelta/dt = clip((delta_cmd - delta)/tau, -rate_max, rate_max)``.

Tire-parameter scales (multiplicative, default 1) apply per axle: C_i * C_scale_i,
mu * mu_scale_i, R_mu_i * Rmu_scale_i.

Steering: ``steering_ratio`` is the handwheel-to-road-wheel ratio of the steer-by-wire gear; the
driver's road-wheel request is the handwheel angle divided by it. The model itself only sees the
road-wheel angle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcmpc_fmu.tire import G_STANDARD, fiala_force

STATE_NAMES = ("X", "Y", "psi", "vx", "vy", "r", "delta")


@dataclass(frozen=True)
class VehicleParams:
    """Single-track parameters; defaults are the paper's Table II (SI units)."""

    m: float = 1231.0  # kg
    Iz: float = 2034.5  # kg m^2 (the paper prints kg/m^2)
    a: float = 1.07  # m, CG to front axle
    b: float = 1.40  # m, CG to rear axle
    Cf: float = 100000.0  # N/rad, front axle cornering stiffness
    Cr: float = 130000.0  # N/rad, rear axle cornering stiffness
    mu: float = 1.0  # -, tire-road friction coefficient
    Rmu_f: float = 0.8  # -, front dynamic/static friction ratio
    Rmu_r: float = 0.8  # -, rear dynamic/static friction ratio
    g: float = G_STANDARD  # m/s^2
    vx_min: float = 1.0  # m/s, low-speed regularization of the slip angles
    actuator_enabled: bool = False
    actuator_tau: float = 0.05  # s
    actuator_rate_max: float = 1.0  # rad/s (road wheel)
    steering_ratio: float = 15.0  # -, handwheel angle / road-wheel angle (steer-by-wire gear)

    def __post_init__(self) -> None:
        r = self.steering_ratio
        if isinstance(r, bool) or not isinstance(r, int | float) or not (0.0 < r < float("inf")):
            raise ValueError(f"steering_ratio must be a finite number > 0, got {r!r}")

    @property
    def L(self) -> float:
        return self.a + self.b

    @property
    def Fz_f(self) -> float:
        return self.m * self.g * self.b / self.L

    @property
    def Fz_r(self) -> float:
        return self.m * self.g * self.a / self.L


@dataclass(frozen=True)
class TireScales:
    """Multiplicative tire-parameter scales per axle (1 = nominal)."""

    Cf: float = 1.0
    Cr: float = 1.0
    mu_f: float = 1.0
    mu_r: float = 1.0
    Rmu_f: float = 1.0
    Rmu_r: float = 1.0


NOMINAL_SCALES = TireScales()


def slip_angles(
    vx: float, vy: float, r: float, delta: float, p: VehicleParams
) -> tuple[float, float]:
    """Front and rear slip angles [rad] with the low-speed regularization vx_s = max(vx, vx_min)."""
    vxs = max(vx, p.vx_min)
    return float(np.arctan((vy + p.a * r) / vxs) - delta), float(np.arctan((vy - p.b * r) / vxs))


def tire_forces(
    vx: float, vy: float, r: float, delta: float, p: VehicleParams, s: TireScales = NOMINAL_SCALES
) -> tuple[float, float, float, float]:
    """(alpha_f, alpha_r, Fyf, Fyr): slip angles [rad] and axle lateral forces [N] in tire axes."""
    alpha_f, alpha_r = slip_angles(vx, vy, r, delta, p)
    Fyf = float(fiala_force(alpha_f, p.Cf * s.Cf, p.mu * s.mu_f, p.Rmu_f * s.Rmu_f, p.Fz_f))
    Fyr = float(fiala_force(alpha_r, p.Cr * s.Cr, p.mu * s.mu_r, p.Rmu_r * s.Rmu_r, p.Fz_r))
    return alpha_f, alpha_r, Fyf, Fyr


def derivatives(
    x: NDArray[np.float64],
    delta_cmd: float,
    ax_cmd: float,
    p: VehicleParams,
    s: TireScales = NOMINAL_SCALES,
) -> NDArray[np.float64]:
    """Time derivative of ``x = [X, Y, psi, vx, vy, r, delta]``."""
    _, _, psi, vx, vy, r, delta_state = (float(v) for v in x)
    delta = delta_state if p.actuator_enabled else delta_cmd
    _, _, Fyf, Fyr = tire_forces(vx, vy, r, delta, p, s)
    cd, sd = np.cos(delta), np.sin(delta)
    dvx = ax_cmd + vy * r - Fyf * sd / p.m
    if vx <= 0.0 and dvx < 0.0:
        dvx = 0.0
    dvy = (Fyf * cd + Fyr) / p.m - vx * r
    dr = (p.a * Fyf * cd - p.b * Fyr) / p.Iz
    if p.actuator_enabled:
        ddelta = float(np.clip((delta_cmd - delta) / p.actuator_tau, -p.actuator_rate_max,
                               p.actuator_rate_max))
    else:
        ddelta = 0.0
    return np.array([
        vx * np.cos(psi) - vy * np.sin(psi),
        vx * np.sin(psi) + vy * np.cos(psi),
        r,
        dvx,
        dvy,
        dr,
        ddelta,
    ])


def outputs(
    x: NDArray[np.float64],
    delta_cmd: float,
    ax_cmd: float,
    p: VehicleParams,
    s: TireScales = NOMINAL_SCALES,
) -> dict[str, float]:
    """The plant FMU's outputs for state ``x`` (same names as its modelDescription)."""
    X, Y, psi, vx, vy, r, delta_state = (float(v) for v in x)
    delta = delta_state if p.actuator_enabled else delta_cmd
    alpha_f, alpha_r, Fyf, Fyr = tire_forces(vx, vy, r, delta, p, s)
    return {
        "X": X, "Y": Y, "psi": psi, "vx": vx, "vy": vy, "r": r,
        "ay": (Fyf * np.cos(delta) + Fyr) / p.m,
        "beta": float(np.arctan2(vy, max(vx, p.vx_min))),
        "alpha_f": alpha_f, "alpha_r": alpha_r, "Fyf": Fyf, "Fyr": Fyr,
        "delta": delta, "Fzf": p.Fz_f, "Fzr": p.Fz_r,
    }
