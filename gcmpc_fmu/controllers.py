"""The controller registry: build a steering controller by name.

One floor above the interface (:mod:`gcmpc_fmu.controller`) and the implementations
(:mod:`gcmpc_fmu.das`): this module imports both, neither imports it, so there is no import
circle. Controllers of packages built on this library (which it must not import) are plugins:
the entry points of the group :data:`PLUGIN_GROUP` (``name = "module:factory"`` in their
``pyproject.toml``), loaded on the first use of their name; a factory with the attribute
``takes_vehicle = True`` is model-based. This project's plugin is "gcmpc-c"
(:mod:`fmu_build.controller.engine`: the GCMPC DAS as its exported, compiled C). Model-based
controllers are told the run's nominal vehicle, uncertainty box and control period
(``vehicle=``, ``box=``, ``Ts=``); the pass-through ignores them.

    from gcmpc_fmu.controllers import make_controller
    ctl = make_controller("gcmpc", vehicle=VehicleParams(), box=UncertaintyBox(), Ts=0.02,
                          deadline=0.005)
    assert ctl.period == 0.02
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from types import MappingProxyType
from typing import Any

from gcmpc_fmu import adaptive, das
from gcmpc_fmu.controller import PassThrough, SteeringController

__all__ = ["PLUGIN_GROUP", "available_controllers", "controller_takes_vehicle", "make_controller",
           "register_controller"]

_RUN_VALUES = ("vehicle", "box", "Ts")  # what a run tells a model-based controller
PLUGIN_GROUP = "gcmpc_fmu.controllers"  # entry-point group of controllers of other packages


@dataclass(frozen=True)
class _Registration:
    factory: Callable[..., SteeringController]
    takes_vehicle: bool  # model-based: the factory takes ``vehicle=``, ``box=``, ``Ts=``


_REGISTRY: dict[str, _Registration] = {
    "none": _Registration(lambda **_: PassThrough(), takes_vehicle=False),
    "gcmpc": _Registration(das.make_gcmpc, takes_vehicle=True),
    "nominal": _Registration(das.make_nominal, takes_vehicle=True),
    "gcmpc-adaptive": _Registration(adaptive.make_adaptive, takes_vehicle=True),
}


def register_controller(
    name: str, factory: Callable[..., SteeringController], *, takes_vehicle: bool = False
) -> None:
    """Make ``factory(**settings)`` available as ``make_controller(name, **settings)``.

    ``takes_vehicle``: the controller is model-based and accepts ``vehicle=`` (a
    :class:`gcmpc_fmu.vehicle.VehicleParams`: the nominal vehicle, friction included, it must
    assume), ``box=`` (the :class:`gcmpc_fmu.uncertain_tire.UncertaintyBox` it must be robust
    to) and ``Ts=`` (its control period [s])."""
    _REGISTRY[name] = _Registration(factory, takes_vehicle)


@cache
def _plugins() -> Mapping[str, metadata.EntryPoint]:
    """The installed plugins' entry points by name (not loaded), read once per process (a
    plugin installed later is seen by the next process)."""
    return MappingProxyType({ep.name: ep for ep in metadata.entry_points(group=PLUGIN_GROUP)})


def available_controllers() -> list[str]:
    return sorted(set(_REGISTRY) | set(_plugins()))


def controller_takes_vehicle(name: str) -> bool:
    """Whether controller ``name`` is told the run's vehicle, box and period."""
    return _registration(name).takes_vehicle


def _registration(name: str) -> _Registration:
    key = name.split(":", 1)[0] if ":" in name else name
    reg = _REGISTRY.get(key)
    if reg is not None:
        return reg
    ep = _plugins().get(key)
    if ep is None:
        raise ValueError(
            f"unknown controller {name!r}; available: {', '.join(available_controllers())} "
            f"(plugins are the installed entry points {PLUGIN_GROUP!r}: after adding one, "
            "reinstall the project, pip install -e .)")
    try:
        factory = ep.load()
    except Exception as exc:  # the plugin's own import failed: say which and why
        raise ValueError(f"controller {key!r} (plugin {ep.value}) cannot be loaded: "
                         f"{type(exc).__name__}: {exc}") from exc
    reg = _REGISTRY[key] = _Registration(factory, bool(getattr(factory, "takes_vehicle", False)))
    return reg


def make_controller(name: str, vehicle: Any = None, box: Any = None, Ts: float | None = None,
                    **settings: Any) -> SteeringController:
    """Build a controller by name ("gcmpc", "nominal", "none", "gcmpc-c", or a registered one).

    ``vehicle`` (VehicleParams), ``box`` (UncertaintyBox) and ``Ts`` [s] go to the controllers
    that model the vehicle (those not given keep the controller's defaults) and are ignored by
    the others (the pass-through). ``settings``: the controller's own keywords (for "gcmpc":
    :class:`gcmpc_fmu.das.DasSettings` fields, :class:`gcmpc_fmu.schedule.DesignSpec` fields,
    ``settings=`` / ``spec=`` objects)."""
    reg = _registration(name)
    if ":" in name:  # "<kind>:<target>", e.g. "fmu:build/fmus/GCMPC_DAS-fmi2.fmu"
        settings = {**settings, "target": name.split(":", 1)[1]}
    if reg.takes_vehicle:
        given = dict(zip(_RUN_VALUES, (vehicle, box, Ts), strict=True))
        settings = {**settings, **{k: v for k, v in given.items() if v is not None}}
    return reg.factory(**settings)
