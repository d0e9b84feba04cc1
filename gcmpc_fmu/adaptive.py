"""Friction-adaptive GCMPC ("gcmpc-adaptive"): a small set of GCMPC controllers designed for
friction levels, switched by the online friction estimate.

Each level k designs the GCMPC (:func:`gcmpc_fmu.das.make_gcmpc`) for the nominal vehicle with
``mu_k = level_k mu_n`` and the same relative box, so its box covers friction in
``[mu_k (1 - s_mu), mu_k (1 + s_mu)]``. Every step the estimator
(:class:`gcmpc_fmu.friction.FrictionEstimator`) updates the road's friction bound [lo, hi] from
what the controller measures (vx, vy, r; the lateral acceleration from
``ay = (vy_k - vy_{k-1})/h + vx r``) and its own previous road-wheel command, and the active
design is the highest level whose box's lowest friction is at or below lo:
``mu_k (1 - s_mu) <= lo`` (the worst friction the bound admits is in the box or above it). At
the start the bound is the estimator's prior, so the controller starts on the lowest level and
moves up as the data raise lo. Down-switches act at once (safety); an up-switch needs the
condition to hold for ``up_hold`` s (no chattering at a boundary).

Below every design. The default levels end at 0.22: its box's lowest friction, 0.22 x 0.9 = 0.198
x nominal with the default s_mu = 0.1, is below the estimator's prior lower end (0.2 x nominal),
so some design covers every bound the estimator can give. With other levels, a narrower
friction box or a lower prior, the bound can admit a friction below every box. The controller
then runs the lowest design (the most conservative it has) and says so: the step's
``SteeringCommand.reason`` is :data:`BELOW_DESIGNS` ("friction-below-designs") unless the
design's own reason (a deadline, a fallback: :data:`gcmpc_fmu.das.REASONS`) takes the field, and
``below_designs`` counts every such step (``reasons`` counts the reasons of the commands
returned, as :class:`gcmpc_fmu.das.GCMPCController` does).

On a switch the new design takes over the reference state and the previous command of the old
one (the attributes ``_xref``, ``_u_prev``, ``_delta_prev`` and, with a compensated steering
actuator, its propagated angle ``_delta_act`` of :class:`gcmpc_fmu.das.GCMPCController`), so the
rate limit, the actuator's state and the driver-intent reference run on.
The per-design guarantee holds while the true friction is inside the active box; between
switches the estimate's bound is what says so (``level_log``). The rule deliberately runs a
design whose box lies entirely below the true friction whenever the bound's lower end is far
below the truth (the usual case: at the end of the dry slalom runs 0.6-0.8 below, see
docs/calibration.md):
conservative for the envelope rows, which take the box's lowest friction, but outside the
one-step argument, whose set is built for friction inside the box.
:meth:`AdaptiveGCMPC.one_step_model` is the active design's, so the bench measures that
(``summary.json["model_validity"]``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement
from gcmpc_fmu.das import REASONS as DAS_REASONS
from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

# x nominal mu; the lowest box (0.22 x (1 - 0.1) = 0.198) reaches the estimator's prior 0.2, and
# 0.3 keeps the step down from 0.4 at a ratio like the others' (docs/calibration.md)
DEFAULT_LEVELS = (1.0, 0.8, 0.6, 0.5, 0.4, 0.3, 0.22)
_STATE = ("_xref", "_u_prev", "_delta_prev", "_delta_act")
# SteeringCommand.reason of a step whose friction bound admits a friction below every design's box
BELOW_DESIGNS = "friction-below-designs"
# every reason the adaptive controller's commands carry (its designs' and its own)
REASONS: tuple[str, ...] = (*DAS_REASONS, BELOW_DESIGNS)


def select_level(levels: tuple[float, ...], mu_n: float, s_mu: float, lo: float) -> int | None:
    """Index of the highest level whose box's lowest friction is <= lo; None when there is none
    (the bound admits a friction below every design's box)."""
    ok = [i for i, lv in enumerate(levels) if lv * mu_n * (1.0 - s_mu) <= lo + 1e-12]
    if not ok:
        return None
    return max(ok, key=lambda i: levels[i])


class AdaptiveGCMPC:
    """See the module docstring. ``controllers[i]`` is designed for ``levels[i]``.

    Since the last :meth:`reset`: ``below_designs`` the steps whose bound's lower end was below
    every design's box (run on the lowest design), ``reasons`` the count of each
    ``SteeringCommand.reason`` returned (of :data:`REASONS`), ``level_log`` (t, level, lo, hi)
    per step."""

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
        first = select_level(self.levels, self.vehicle.mu, self.box.mu, self.estimator.bound[0])
        self.active = self._lowest if first is None else first
        self.below_designs = 0
        self.reasons: dict[str, int] = {}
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
        want = next((i for bottom, i in self._by_level if bottom <= lo + 1e-12), None)
        below = want is None
        if below:  # no design covers the worst friction the bound admits: the lowest, flagged
            want = self._lowest
            self.below_designs += 1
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
        if below and not cmd.reason:  # the design's own reason (deadline, fallback) goes first
            cmd = replace(cmd, reason=BELOW_DESIGNS)
        if cmd.reason:
            self.reasons[cmd.reason] = self.reasons.get(cmd.reason, 0) + 1
        self._prev = (vy, float(cmd.delta))
        self.level_log.append((float(meas.t), self.levels[self.active], lo, hi))
        return cmd

    def one_step_model(self) -> dict[str, Any] | None:
        """The active design's one-step model of the last step (the design that computed the
        last command; :meth:`gcmpc_fmu.das.GCMPCController.one_step_model`), None when it has
        none (a pass-through step, or a design without the method), for the bench's check
        (``testbench.model_validity``)."""
        model = getattr(self.controllers[self.active], "one_step_model", None)
        return model() if callable(model) else None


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

