"""The ECU's stand-in for lost motion frames: the vehicle model, with a bound from the tire box.

When a ``SBW_VehicleMotion`` frame is lost or unusable, :class:`MotionPredictor` propagates the
last usable lateral state ``x = [vy, r]`` (m/s, rad/s, ISO 8855) one period with the single-track
model the controller is designed on (the Fiala tires of :mod:`gcmpc_fmu.tire`, evaluated here
for all corners at once; ``tests/test_can_predict.py`` checks it against
:func:`gcmpc_fmu.vehicle.tire_forces`), the road-wheel angle the ECU commanded over that
period and ``vx`` held (RK4, two sub-steps):

    dvy/dt = (Fyf cos(delta) + Fyr) / m - vx r,    dr/dt = (a Fyf cos(delta) - b Fyr) / Iz.

Besides the nominal tire it propagates the same start state with every corner of the
controller's uncertainty box (``Cf``, ``Cr`` scaled by ``1 +- C``, both axles' friction by
``1 +- mu``: 8 corners); the element-wise spread ``e_k = max_corners |x_corner - x_nominal|``
is the uncertainty set of the prediction at age ``k``, widened with every predicted step (zero
at a fresh sample). The controller gets the nominal prediction (:meth:`estimate`); the ECU
trusts it only while the set is small against the envelope: ``e_r`` at most a fraction of the
robust yaw-rate bound and the age within a window (:class:`gcmpc_fmu.can.ecu.EcuConfig`), and
enters a safe state past that. (Moving the state to the edge of the set instead made the
controller react to yaw it did not have, and left the envelope more often on the bench.) Not
covered: a changing speed and tires that change inside the box during the prediction.
"""

from __future__ import annotations

import math

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import TireScales, VehicleParams

SUBSTEPS = 2


class MotionPredictor:
    """Propagates the last usable motion sample; see the module docstring."""

    def __init__(self, vehicle: VehicleParams, box: UncertaintyBox, period: float) -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        self.p, self.box, self.period = vehicle, box, float(period)
        self.scales = [TireScales()] + [
            TireScales(Cf=cf, Cr=cr, mu_f=mu, mu_r=mu)
            for cf in (1 - box.C, 1 + box.C) for cr in (1 - box.C, 1 + box.C)
            for mu in (1 - box.mu, 1 + box.mu)
        ]
        p = vehicle
        self._cf = np.array([p.Cf * s.Cf for s in self.scales])
        self._cr = np.array([p.Cr * s.Cr for s in self.scales])
        self._muf = np.array([p.mu * s.mu_f * p.Fz_f for s in self.scales])  # mu Fz [N]
        self._mur = np.array([p.mu * s.mu_r * p.Fz_r for s in self.scales])
        self._rf = np.array([p.Rmu_f * s.Rmu_f for s in self.scales])
        self._rr = np.array([p.Rmu_r * s.Rmu_r for s in self.scales])
        self.states = np.zeros((len(self.scales), 2))  # row 0: nominal
        self.vx = math.nan
        self.age: int | None = None  # steps predicted since the last sample; None: no sample

    @property
    def x(self) -> np.ndarray:
        return self.states[0]

    @property
    def err(self) -> np.ndarray:
        return np.abs(self.states[1:] - self.states[0]).max(axis=0)

    def measured(self, vx: float, vy: float, r: float) -> None:
        """A usable sample arrived: restart the prediction from it."""
        st = self.states
        vy, r = float(vy), float(r)
        st[:, 0] = vy  # (two scalar fills: a tuple on the right costs an array conversion)
        st[:, 1] = r
        self.vx = float(vx)
        self.age = 0
        self._sample = (self.vx, vy, r)

    @staticmethod
    def _fiala(alpha: np.ndarray, c: np.ndarray, mufz: np.ndarray, rmu: np.ndarray) -> np.ndarray:
        """Fiala lateral force [N] (as :func:`gcmpc_fmu.tire.fiala_force`), element-wise."""
        f = c * np.tan(np.clip(alpha, -math.pi / 2 + 1e-9, math.pi / 2 - 1e-9))
        unsat = (-f + (2.0 - rmu) / (3.0 * mufz) * np.abs(f) * f
                 - (1.0 - 2.0 * rmu / 3.0) / (3.0 * mufz) ** 2 * f ** 3)
        sat = -np.sign(alpha) * mufz * rmu
        return np.where(np.abs(alpha) <= np.arctan(3.0 * mufz / c), unsat, sat)

    def derivative(self, states: np.ndarray, delta: float) -> np.ndarray:
        """d[vy, r]/dt [m/s^2, rad/s^2] of every row of ``states`` (one row per tire corner)."""
        p = self.p
        vx = max(abs(self.vx), p.vx_min)
        vy, r = states[:, 0], states[:, 1]
        alpha_f = np.arctan((vy + p.a * r) / vx) - delta
        alpha_r = np.arctan((vy - p.b * r) / vx)
        fyf = self._fiala(alpha_f, self._cf, self._muf, self._rf)
        fyr = self._fiala(alpha_r, self._cr, self._mur, self._rr)
        c = math.cos(delta)
        return np.stack([(fyf * c + fyr) / p.m - vx * r, (p.a * fyf * c - p.b * fyr) / p.Iz],
                        axis=1)

    def predict(self, delta: float) -> None:
        """One period with the road-wheel angle ``delta`` [rad] applied over it."""
        if self.age is None:
            raise RuntimeError("MotionPredictor.predict before the first sample")
        if not math.isfinite(delta):
            delta = 0.0
        h = self.period / SUBSTEPS
        x = self.states
        for _ in range(SUBSTEPS):
            k1 = self.derivative(x, delta)
            k2 = self.derivative(x + 0.5 * h * k1, delta)
            k3 = self.derivative(x + 0.5 * h * k2, delta)
            k4 = self.derivative(x + h * k3, delta)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.states = x
        self.age += 1

    def estimate(self) -> tuple[float, float, float]:
        """(vx, vy, r) of the nominal prediction (the sample itself at age 0)."""
        if self.age == 0:
            return self._sample
        return self.vx, float(self.x[0]), float(self.x[1])
