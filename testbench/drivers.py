"""The driver kinds a scenario's ``[driver] kind`` names, and :func:`make_driver`.

This registry imports its implementations (:mod:`testbench.driver`, :mod:`testbench.maneuvers`,
:mod:`testbench.regulation.iso3888`); they do not import it. A kind defined elsewhere is added
with :func:`register_driver` before the scenario that names it is loaded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from testbench.driver import Driver, SineDriver
from testbench.maneuvers import (
    DoubleLaneChangeDriver,
    RampSteerDriver,
    SineWithDwellDriver,
    StepSteerDriver,
)
from testbench.regulation.iso3888 import Iso3888Driver

DRIVERS: dict[str, Callable[..., Driver]] = {
    "sine": SineDriver,
    "sine_with_dwell": SineWithDwellDriver,
    "step": StepSteerDriver,
    "ramp": RampSteerDriver,
    "double_lane_change": DoubleLaneChangeDriver,
    "iso3888_2": Iso3888Driver,
}


def register_driver(kind: str, factory: Callable[..., Driver]) -> None:
    """Make ``factory(**table, steering_ratio=...)`` available as ``[driver] kind = "<kind>"``."""
    DRIVERS[kind] = factory


def make_driver(spec: dict[str, Any], steering_ratio: float) -> Driver:
    """Build a driver from a scenario's ``[driver]`` table for a vehicle whose handwheel turns
    ``steering_ratio`` times the road wheel (the run's vehicle owns the ratio: a ``[driver]``
    table cannot set it)."""
    spec = dict(spec)
    kind = spec.pop("kind", "sine")
    if "steering_ratio" in spec:
        raise ValueError("[driver] steering_ratio: the handwheel / road-wheel ratio is the "
                         "vehicle's ([vehicle] steering_ratio of the plant interface)")
    try:
        factory = DRIVERS[kind]
    except KeyError:
        raise ValueError(f"unknown driver kind {kind!r}; known: {', '.join(DRIVERS)}") from None
    try:
        return factory(**spec, steering_ratio=steering_ratio)
    except TypeError as exc:
        raise ValueError(f"driver {kind!r}: {exc}") from None
