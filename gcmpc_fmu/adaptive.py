"""Friction-adaptive GCMPC ("gcmpc-adaptive"): a small set of GCMPC controllers designed for
friction levels, switched by the online friction estimate.

Each level k designs the GCMPC (:func:`gcmpc_fmu.das.make_gcmpc`) for the nominal vehicle with
``mu_k = level_k mu_n`` and the same relative box, so its box covers friction in
``[mu_k (1 - s_mu), mu_k (1 + s_mu)]``. Every step the estimator
(:class:`gcmpc_fmu.friction.FrictionEstimator`) updates the road's friction bound [lo, hi] from
what the controller measures (vx, vy, r; the lateral acceleration from
``ay = (vy_k - vy_{k-1})/h + vx r``) and its own previous road-wheel command, and the active
design is the highest level whose box's lowest friction is at or below lo:
``mu_k (1 - s_mu) <= lo`` (the worst friction the bound admits is inside the design's box; the
lowest level when none). At the start the bound is the estimator's prior, so the controller
starts on the lowest level and moves up as the data raise lo. Down-switches act at once (safety);
an up-switch needs the condition to hold for ``up_hold`` s (no chattering at a boundary).

On a switch the new design takes over the reference state and the previous command of the old
one (the attributes ``_xref``, ``_u_prev``, ``_delta_prev`` and, with a compensated steering
actuator, its propagated angle ``_delta_act`` of :class:`gcmpc_fmu.das.GCMPCController`), so the
rate limit, the actuator's state and the driver-intent reference run on.
The per-design guarantee holds while the true friction is inside the active box; between
switches the estimate's bound is what says so (``level_log``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement
from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

DEFAULT_LEVELS = (1.0, 0.8, 0.6, 0.5, 0.4)
_STATE = ("_xref", "_u_prev", "_delta_prev", "_delta_act")


def select_level(levels: tuple[float, ...], mu_n: float, s_mu: float, lo: float) -> int:
    """Index of the highest level whose box's lowest friction is <= lo (else the lowest)."""
    ok = [i for i, lv in enumerate(levels) if lv * mu_n * (1.0 - s_mu) <= lo + 1e-12]
    if not ok:
        return min(range(len(levels)), key=lambda i: levels[i])
    return max(ok, key=lambda i: levels[i])


class AdaptiveGCMPC:
    """See the module docstring. ``controllers[i]`` is designed for ``levels[i]``."""

    def __init__(self, controllers: list[Any], levels: tuple[float, ...],
                 vehicle: VehicleParams, box: UncertaintyBox, Ts: float,
                 up_hold: float = 0.5, estimator: FrictionEstimator | None = None) -> None:
        if len(controllers) != len(levels) or not levels:
            raise ValueError("one controller per friction level")
        self.controllers, self.levels = controllers, tuple(float(v) for v in levels)
        self.vehicle, self.box, self.Ts = vehicle, box, float(Ts)
        self.up_hold = float(up_hold)
        self.estimator = estimator or FrictionEstimator(vehicle, box, Ts)
        # the levels from the highest down, with their boxes' lowest friction (select_level)
        mu_n, s_mu = vehicle.mu, box.mu
        self._by_level = sorted(((lv * mu_n * (1.0 - s_mu), i) for i, lv in
                                 enumerate(self.levels)), reverse=True)
        self._lowest = min(range(len(self.levels)), key=lambda i: self.levels[i])
        self.name = "gcmpc-adaptive"
        self.spec = controllers[0].spec  # all designs share the control period
        self.period = controllers[0].period  # s
        self.reset()

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()
        self.estimator.reset()
        self.active = select_level(self.levels, self.vehicle.mu, self.box.mu,
                                   self.estimator.bound[0])
        self._up_since: float | None = None
        self._prev: tuple[float, float] | None = None  # (vy, delta) of the last step
        self.level_log: list[tuple[float, float, float, float]] = []  # t, level, lo, hi

    def prepare(self) -> None:
        for c in self.controllers:
            prep = getattr(c, "prepare", None)
            if callable(prep):
                prep()

    def _switch(self, i: int) -> None:
        old, new = self.controllers[self.active], self.controllers[i]
        for attr in _STATE:
            if hasattr(old, attr):
                setattr(new, attr, getattr(old, attr))
        self.active = i

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        vx, vy, r = float(meas.vx), float(meas.vy), float(meas.r)
        if self._prev is not None and all(math.isfinite(v) for v in (vx, vy, r)):
            ay = (vy - self._prev[0]) / self.Ts + vx * r
            self.estimator.update(vx, vy, r, ay, self._prev[1])
        lo, hi = self.estimator.bound
        want = next((i for bottom, i in self._by_level if bottom <= lo + 1e-12), self._lowest)
        if self.levels[want] < self.levels[self.active]:
            self._switch(want)
            self._up_since = None
        elif self.levels[want] > self.levels[self.active]:
            self._up_since = meas.t if self._up_since is None else self._up_since
            if meas.t - self._up_since >= self.up_hold - 1e-9:
                self._switch(want)
                self._up_since = None
        else:
            self._up_since = None
        cmd = self.controllers[self.active].step(meas, delta_driver)
        self._prev = (vy, float(cmd.delta))
        self.level_log.append((float(meas.t), self.levels[self.active], lo, hi))
        return cmd


def make_adaptive(vehicle: VehicleParams | None = None, box: UncertaintyBox | None = None,
                  Ts: float | None = None, levels: tuple[float, ...] = DEFAULT_LEVELS,
                  up_hold: float = 0.5, **config: Any) -> AdaptiveGCMPC:
    """Factory of "gcmpc-adaptive": one "gcmpc" per friction level (``config`` goes to each,
    see :func:`gcmpc_fmu.das.make_gcmpc`)."""
    from gcmpc_fmu.das import make_gcmpc

    p = vehicle if vehicle is not None else VehicleParams()
    b = box if box is not None else UncertaintyBox()
    kw = dict(config)
    if Ts is not None:
        kw["Ts"] = Ts
    ctrls = [make_gcmpc(vehicle=replace(p, mu=p.mu * lv), box=b, **kw) for lv in levels]
    ts = float(ctrls[0].spec.Ts)
    return AdaptiveGCMPC(ctrls, tuple(levels), p, b, ts, up_hold)

