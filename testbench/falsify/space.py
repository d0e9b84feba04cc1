"""The falsifier's search space: named dimensions, each mapped from the unit interval.

A point is ``u`` in ``[0, 1]^d`` (the optimizer's coordinates); :meth:`SearchSpace.decode` maps it
to physical values. Dimensions come from two places:

- ``[search]`` ranges ``name = [lo, hi]`` (linear map ``lo + u (hi - lo)``), by name:

  ========================  ==========================================================
  ``friction``              multiple of the nominal mu in the plant (as a campaign's)
  ``speed``                 m/s, initial speed ``vx0``
  ``vy0``                   m/s, initial lateral speed
  ``r0``                    rad/s, initial yaw rate
  ``driver.<field>``        any numeric field of the scenario's ``[driver]`` table
                            (``amplitude_deg``, ``frequency_hz``, ``amplitude_factor``...)
  ``can.loss``              probability a CAN frame is lost (per frame, both directions)
  ``can.delay``             probability a CAN frame is delayed by one cycle
  ``can.burst``             frames lost in a row once every ``burst_period`` (rounded to an
                            integer)
  ``can.burst_period``      s between bursts
  ========================  ==========================================================

  The ``can.*`` values go into the run's scenario ``[can]`` table (fault injection on the
  lockstep CAN path, :mod:`gcmpc_fmu.can.faults`); a search with them runs on a CAN path.
  New names register with :func:`register_dimension` (a prefix and a function that applies the
  value to the run being built); a name the run setup cannot apply raises
  :class:`FalsifyError` naming what is missing (see ``UNSUPPORTED``).

- the tire trajectory (``[tires]``), inside the uncertainty box W, ``K = segments`` pieces:
  ``tires.switch<k>`` (``k = 1..K-1``): switching times, ``sorted(u) * duration`` [s];
  ``tires.<k>.<role>`` (``k = 0..K-1``, six roles of ``SCALE_ROLES``): the level of piece ``k``,
  ``1 + w (2u - 1)`` for ``mode = "piecewise"`` (anywhere in W) or ``1 + w sign(2u - 1)`` for
  ``mode = "vertex"`` (vertices of W only: vertex switching). ``mode = "nominal"`` has no tire
  dimensions (all scales 1). The result is a ``schedule`` tire variation
  (:mod:`testbench.tire_variation`), written into the run's scenario file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.tire_variation import SCALE_ROLES, half_widths


class FalsifyError(ValueError):
    """A falsification file is malformed or asks for what the run setup cannot do."""


@dataclass
class RunDraft:
    """What the dimensions change in a run, before it is built (see ``spec.FalsifySpec.run``)."""

    speed: float | None = None  # m/s
    friction: float = 1.0
    driver: dict[str, Any] = field(default_factory=dict)
    scenario: dict[str, Any] = field(default_factory=dict)  # Scenario.with_overrides keywords
    can: dict[str, Any] = field(default_factory=dict)  # the run's [can] table entries


Applier = Callable[[RunDraft, str, float], None]


def _speed(d: RunDraft, _: str, v: float) -> None:
    d.speed = v


def _friction(d: RunDraft, _: str, v: float) -> None:
    d.friction = v


def _initial(d: RunDraft, name: str, v: float) -> None:
    d.scenario[name] = v


def _driver(d: RunDraft, name: str, v: float) -> None:
    d.driver[name.split(".", 1)[1]] = v


def _can_probability(d: RunDraft, name: str, v: float) -> None:
    d.can[name.split(".", 1)[1]] = min(max(v, 0.0), 1.0)


def _can_burst(d: RunDraft, name: str, v: float) -> None:
    d.can["burst"] = max(round(v), 0)


def _can_burst_period(d: RunDraft, name: str, v: float) -> None:
    d.can["burst_period"] = v


# the CAN fault dimensions (gcmpc_fmu.can.faults.FaultConfig fields), lower bounds by name
CAN_DIMENSIONS: dict[str, tuple[Applier, float, float]] = {
    "can.loss": (_can_probability, 0.0, 1.0), "can.delay": (_can_probability, 0.0, 1.0),
    "can.burst": (_can_burst, 0.0, math.inf), "can.burst_period": (_can_burst_period, 0.02,
                                                                   math.inf)}
# name (exact) or prefix ending in "." -> how the value enters the run
DIMENSIONS: dict[str, Applier] = {"speed": _speed, "friction": _friction, "vy0": _initial,
                                  "r0": _initial, "driver.": _driver,
                                  **{k: v[0] for k, v in CAN_DIMENSIONS.items()}}
# prefixes the run setup cannot apply, with the reason
UNSUPPORTED: dict[str, str] = {
    "can.": "the CAN fault dimensions are " + ", ".join(CAN_DIMENSIONS) + " (the seed of the "
            "fault draws is the run's, or [can] seed; it is not a search dimension)",
}


def register_dimension(name: str, apply: Applier) -> None:
    """Make ``name`` (or every ``name<rest>`` when ``name`` ends in ".") a search dimension."""
    DIMENSIONS[name] = apply
    UNSUPPORTED.pop(name, None)


def applier(name: str) -> Applier:
    if name in DIMENSIONS:
        return DIMENSIONS[name]
    for prefix, why in UNSUPPORTED.items():
        if name.startswith(prefix):
            raise FalsifyError(f"search dimension {name!r} is not supported: {why}")
    for prefix, fn in DIMENSIONS.items():
        if prefix.endswith(".") and name.startswith(prefix) and len(name) > len(prefix):
            return fn
    known = ", ".join(k + "<field>" if k.endswith(".") else k for k in DIMENSIONS)
    raise FalsifyError(f"unknown search dimension {name!r}; known: {known}")


@dataclass(frozen=True)
class Range:
    name: str
    lo: float
    hi: float
    step: float | None = None  # values on the grid lo + k step (None: continuous)

    def value(self, u: float) -> float:
        if self.step is None:
            return self.lo + u * (self.hi - self.lo)
        k = round(u * (self.hi - self.lo) / self.step)
        return min(self.lo + k * self.step, self.hi)


TIRE_MODES = ("piecewise", "vertex", "nominal")


@dataclass(frozen=True)
class TireSpace:
    mode: str = "piecewise"
    segments: int = 4

    @property
    def names(self) -> list[str]:
        if self.mode == "nominal":
            return []
        return ([f"tires.switch{k}" for k in range(1, self.segments)]
                + [f"tires.{k}.{role}" for k in range(self.segments) for role in SCALE_ROLES])

    def schedule(self, u: np.ndarray, duration: float, box: UncertaintyBox) -> dict[str, Any]:
        """The ``schedule`` variation's table (times [s], scale rows) for the tire coordinates."""
        k = self.segments
        times = [0.0, *(float(x) * duration for x in np.sort(u[: k - 1]))]
        w = half_widths(box)
        levels = np.asarray(u[k - 1:], dtype=float).reshape(k, len(SCALE_ROLES))
        s = 2.0 * levels - 1.0
        if self.mode == "vertex":
            s = np.where(s >= 0.0, 1.0, -1.0)
        scales = np.clip(1.0 + w * s, 1.0 - w, 1.0 + w)
        return {"times": times, "scales": [[float(v) for v in row] for row in scales]}


@dataclass(frozen=True)
class SearchSpace:
    ranges: tuple[Range, ...]
    tires: TireSpace

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.ranges] + self.tires.names

    @property
    def dim(self) -> int:
        return len(self.names)

    def decode(self, u: np.ndarray) -> dict[str, float]:
        """Physical values of the ``[search]`` ranges at ``u`` (tire coordinates left as ``u``)."""
        u = self.check(u)
        out = {r.name: r.value(float(x)) for r, x in zip(self.ranges, u, strict=False)}
        out.update({n: float(x) for n, x in zip(self.tires.names, u[len(self.ranges):],
                                                strict=True)})
        return out

    def check(self, u: Any) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if u.shape != (self.dim,) or not np.all(np.isfinite(u)):
            raise FalsifyError(f"a point of the search space needs {self.dim} finite "
                               f"coordinates, got shape {u.shape}")
        return np.clip(u, 0.0, 1.0)

    def apply(self, u: np.ndarray, draft: RunDraft) -> None:
        for r, x in zip(self.ranges, self.check(u), strict=False):
            applier(r.name)(draft, r.name, r.value(float(x)))

    def tire_coordinates(self, u: np.ndarray) -> np.ndarray:
        return self.check(u)[len(self.ranges):]


def parse_ranges(table: dict[str, Any], where: str, steps: dict[str, float] | None = None
                 ) -> tuple[Range, ...]:
    """``[search]`` (nested tables flattened to dotted names) -> ranges, sorted by name;
    ``steps``: grid steps by name."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, t: dict[str, Any]) -> None:
        for k, v in t.items():
            if isinstance(v, dict):
                walk(f"{prefix}{k}.", v)
            else:
                flat[f"{prefix}{k}"] = v

    walk("", table)
    out = []
    for name in sorted(flat):
        v = flat[name]
        applier(name)  # unknown / unsupported names fail here, at load time
        ok = (isinstance(v, list) and len(v) == 2
              and all(isinstance(x, int | float) and not isinstance(x, bool)
                      and math.isfinite(x) for x in v) and v[0] < v[1])
        if not ok:
            raise FalsifyError(f"{where} [search] {name}: expected [lo, hi] with lo < hi, "
                               f"got {v!r}")
        if name in CAN_DIMENSIONS:
            _, lo, hi = CAN_DIMENSIONS[name]
            if v[0] < lo or v[1] > hi:
                raise FalsifyError(f"{where} [search] {name}: the range must lie in "
                                   f"[{lo:g}, {hi:g}], got {v!r}")
        out.append(Range(name, float(v[0]), float(v[1]), (steps or {}).get(name)))
    return tuple(out)
