"""The steering-controller interface shared by the bench, the CAN ECU node and the controllers.

A controller maps, every control period (20 ms), the measured vehicle motion and the driver's
road-wheel angle request to a road-wheel angle command. Signs: ISO 8855 (left positive), SI units.
Controllers are chosen by name through :func:`gcmpc_fmu.controllers.make_controller` (the
registry, one floor up: it imports this interface and the implementations), so the bench and the
ECU never import a concrete controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable


@dataclass(frozen=True)
class VehicleMeasurement:
    """What the controller measures at one control instant."""

    t: float  # s
    vx: float  # m/s, longitudinal speed (vehicle x axis)
    vy: float  # m/s, lateral speed at the CG (vehicle y axis, left positive)
    r: float  # rad/s, yaw rate (left positive)


@dataclass(frozen=True)
class SteeringCommand:
    """A controller's output for one control period.

    ``delta`` is the road-wheel angle command [rad]. ``Fyf_des`` the desired front axle lateral
    force [N] (for controllers without a force model: the force the intermediary tire predicts).
    ``status`` is a name of the solver-status vocabulary (:mod:`gcmpc_fmu.status`, the DBC's
    ``St_SolverStatus`` table: "optimal", "soft", "infeasible", "fallback",
    "passthrough-low-speed", or "passthrough" for a controller that does not optimize).
    ``r_max`` [rad/s], ``alpha_r_max`` [rad] and ``Fyf_max`` [N] are the envelope bounds the
    controller used at this step (NaN where it has none). ``solve_time`` [s] is the
    controller's own compute time for this step. ``reason`` says why a step did not use an
    in-time solver solution ("" when it did, or when the controller does not optimize): one of
    :data:`gcmpc_fmu.das.REASONS` (e.g. "deadline", "invalid-measurement"; the friction-adaptive
    controller adds :data:`gcmpc_fmu.adaptive.BELOW_DESIGNS`), so that a bench can count them.
    """

    delta: float
    Fyf_des: float = math.nan
    status: str = "passthrough"
    slack: float = 0.0
    r_max: float = math.nan
    alpha_r_max: float = math.nan
    Fyf_max: float = math.nan
    cost_bound: float = math.nan
    solve_time: float = 0.0
    reason: str = ""


@runtime_checkable
class SteeringController(Protocol):
    """Per-step steering controller."""

    name: str
    period: float | None  # s, the control period the controller is designed for (None: any)

    def reset(self) -> None:
        """Forget all internal state (warm starts, previous command).

        A controller may also offer ``prepare()``: set up everything it would otherwise set up
        lazily (online problems of a gain schedule), so that no step pays for it; the bench and
        the ECU call it before the loop starts."""

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        """One control period: ``delta_driver`` is the driver's road-wheel angle request [rad]."""
        ...


class PassThrough:
    """No assistance: the command is the driver's request."""

    name = "none"
    period: ClassVar[float | None] = None  # no model, no period of its own

    def reset(self) -> None:
        return None

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        return SteeringCommand(delta=float(delta_driver))
