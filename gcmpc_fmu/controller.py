"""The steering-controller interface shared by the bench, the CAN ECU node and the controllers.

A controller maps, every control period (20 ms), the measured vehicle motion and the driver's
road-wheel angle request to a road-wheel angle command. Signs: ISO 8855 (left positive), SI units.
Controllers are chosen by name through :func:`make_controller`, so the bench and the ECU never
import a concrete controller.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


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
    ``status`` is the solver status ("optimal", "soft", "infeasible", "fallback") or "passthrough"
    for a controller that does not optimize. ``r_max`` [rad/s], ``alpha_r_max`` [rad] and
    ``Fyf_max`` [N] are the envelope bounds the controller used at this step (NaN where it has
    none). ``solve_time`` [s] is the controller's own compute time for this step.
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


@runtime_checkable
class SteeringController(Protocol):
    """Per-step steering controller."""

    name: str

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

    def reset(self) -> None:
        return None

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        return SteeringCommand(delta=float(delta_driver))


@dataclass(frozen=True)
class _Registration:
    factory: Callable[..., SteeringController]
    takes_vehicle: bool  # the factory models the vehicle: it takes ``vehicle=VehicleParams``


_REGISTRY: dict[str, _Registration] = {
    "none": _Registration(lambda **_: PassThrough(), takes_vehicle=False),
}


def register_controller(
    name: str, factory: Callable[..., SteeringController], *, takes_vehicle: bool = False
) -> None:
    """Make ``factory(**config)`` available as ``make_controller(name, **config)``.

    ``takes_vehicle``: the controller is model-based and accepts ``vehicle=`` (a
    :class:`gcmpc_fmu.vehicle.VehicleParams`: the nominal vehicle, friction included, it must
    assume), so that the bench can tell it the plant's vehicle."""
    _REGISTRY[name] = _Registration(factory, takes_vehicle)


def available_controllers() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def controller_takes_vehicle(name: str) -> bool:
    """Whether controller ``name`` is told the vehicle's nominal parameters (friction, ...)."""
    return _registration(name).takes_vehicle


def _registration(name: str) -> _Registration:
    _load_builtin()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r}; available: {', '.join(sorted(_REGISTRY))}"
        ) from None


def make_controller(name: str, vehicle: Any = None, **config: Any) -> SteeringController:
    """Build a controller by name ("gcmpc", "nominal", "none", or a registered one).

    ``vehicle`` (VehicleParams) goes to controllers that model the vehicle and is ignored by the
    others (the pass-through)."""
    reg = _registration(name)
    if vehicle is not None and reg.takes_vehicle:
        config = {**config, "vehicle": vehicle}
    return reg.factory(**config)


def _load_builtin() -> None:
    """Import the modules that register the built-in optimizing controllers, if present."""
    try:
        import gcmpc_fmu.das  # noqa: F401  (registers "gcmpc" and "nominal")
    except ModuleNotFoundError as exc:  # only while the DAS module does not exist yet
        if exc.name != "gcmpc_fmu.das":
            raise
