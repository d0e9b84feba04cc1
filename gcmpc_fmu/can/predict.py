"""The ECU's stand-in for lost motion frames: the vehicle model, with a bound from the tire box.

When a ``SBW_VehicleMotion`` frame is lost or unusable, :class:`MotionPredictor` propagates the
last usable lateral state ``x = [vy, r]`` (m/s, rad/s, ISO 8855) one period with the single-track
model the controller is designed on (:func:`gcmpc_fmu.vehicle.tire_forces`, Fiala tires), the
road-wheel angle the ECU commanded over that period and ``vx`` held (RK4, two sub-steps):

    dvy/dt = (Fyf cos(delta) + Fyr) / m - vx r,    dr/dt = (a Fyf cos(delta) - b Fyr) / Iz.

Besides the nominal tire it propagates the same start state with every corner of the
controller's uncertainty box (``Cf``, ``Cr`` scaled by ``1 +- C``, both axles' friction by
``1 +- mu``: 8 corners); the element-wise spread ``e_k = max_corners |x_corner - x_nominal|``
is the uncertainty of the prediction at age ``k`` (zero at a fresh sample, growing with each
predicted step). :meth:`MotionPredictor.widened` hands the controller the nominal prediction
moved by ``e`` towards its envelope (|r| increased by ``e_r``, the rear slip ``vy - b r`` pushed
away from zero by ``e_vy``), so it plans against the worst state the spread allows. Not
covered: a changing speed and tires that change inside the box during the prediction, which is
why the ECU trusts a prediction for a bounded number of steps only.
"""

from __future__ import annotations

import math

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import TireScales, VehicleParams, tire_forces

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
        self.states[:] = (float(vy), float(r))
        self.vx = float(vx)
        self.age = 0

    def _f(self, x: np.ndarray, delta: float, s: TireScales) -> np.ndarray:
        p = self.p
        vx = max(abs(self.vx), p.vx_min)
        _, _, fyf, fyr = tire_forces(vx, float(x[0]), float(x[1]), delta, p, s)
        c = math.cos(delta)
        return np.array([(fyf * c + fyr) / p.m - vx * x[1], (p.a * fyf * c - p.b * fyr) / p.Iz])

    def predict(self, delta: float) -> None:
        """One period with the road-wheel angle ``delta`` [rad] applied over it."""
        if self.age is None:
            raise RuntimeError("MotionPredictor.predict before the first sample")
        if not math.isfinite(delta):
            delta = 0.0
        h = self.period / SUBSTEPS
        for i, s in enumerate(self.scales):
            x = self.states[i].copy()
            for _ in range(SUBSTEPS):
                k1 = self._f(x, delta, s)
                k2 = self._f(x + 0.5 * h * k1, delta, s)
                k3 = self._f(x + 0.5 * h * k2, delta, s)
                k4 = self._f(x + h * k3, delta, s)
                x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            self.states[i] = x
        self.age += 1

    def widened(self) -> tuple[float, float, float]:
        """(vx, vy, r) for the controller: the prediction moved by its spread to the envelope."""
        vy, r = float(self.x[0]), float(self.x[1])
        e_vy, e_r = (float(v) for v in self.err)
        r_w = r + math.copysign(e_r, r)
        slip_sign = math.copysign(1.0, vy - self.p.b * r_w)
        return self.vx, vy + slip_sign * e_vy, r_w
