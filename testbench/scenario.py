"""Scenarios as TOML files: duration, step, initial state, longitudinal demand, driver, tires.

A scenario is named by a bundled file (``testbench/scenarios/<name>.toml``) or given as a path.
Every field has the unit in its name or comment; see ``scenarios/slalom.toml`` for the layout.
The ``[driver]`` angles are road-wheel angles (the vehicle's steering ratio turns them into
handwheel angles); ``[tires] friction`` is the friction level, a multiple of the plant's nominal
``mu``; ``[plant]`` sets FMU variables by their own names (the step, the initial state and the
friction reach the plant through its interface roles instead). ``[tires] friction_known =
false`` withholds the friction level from the controller (it designs for the interface's
nominal vehicle); ``[tires] uncertainty = "FILE.toml"`` names a calibrated uncertainty set the
controller designs on (``docs/calibration.md``); ``[[tires.friction_patch]]`` tables
(``start_s``, ``end_s``, ``scale``) multiply the plant's friction scales over a time window
(a wet patch), told to no controller.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.driver import Driver
from testbench.drivers import make_driver
from testbench.tire_variation import TireVariation

SCENARIO_DIR = Path(__file__).with_name("scenarios")
NOMINAL_BOX = UncertaintyBox()  # Table II: the default of a [tires] table
# the longest run a scenario may ask for, in steps (and in tire-variation knots): 10^7 steps
# are 55 h at 20 ms; a longer one would exhaust the memory of the time series and the tire
# draws before its first step
MAX_STEPS = 10**7
TABLES = ("scenario", "initial", "longitudinal", "driver", "tires", "plant", "can")


class ScenarioError(ValueError):
    """A scenario file is missing or malformed; the message names the field."""


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float  # s
    step: float  # s, communication step and control period
    vx0: float  # m/s
    vy0: float = 0.0  # m/s
    r0: float = 0.0  # rad/s
    ax: float = 0.0  # m/s^2, acceleration of the speed profile vx0 + ax t
    speed_gain: float = 0.0  # 1/s, speed-tracking gain (0: open-loop traction demand ax)
    ax_limit: float = 4.0  # m/s^2, bound on the traction demand when tracking
    driver_spec: dict[str, Any] = field(default_factory=lambda: {"kind": "sine"})
    tire_variation: str = "uniform"
    tire_hold: float = 0.5  # s
    tire_schedule: dict[str, Any] = field(default_factory=dict)  # "schedule": times, scales
    box: UncertaintyBox = field(default_factory=UncertaintyBox)
    friction: float = 1.0  # -, multiple of the plant's nominal mu
    friction_known: bool = True  # the friction level is told to model-based controllers
    uncertainty_file: str | None = None  # calibrated uncertainty set (path), or None
    friction_patches: tuple[tuple[float, float, float], ...] = ()  # (start s, end s, scale)
    plant_parameters: dict[str, float] = field(default_factory=dict)  # by FMU variable name
    can: dict[str, Any] = field(default_factory=dict)  # [can] table: CanPathConfig.from_mapping
    description: str = ""
    source: str = "<built-in>"

    @property
    def n_steps(self) -> int:
        n = round(self.duration / self.step)
        return int(n)

    def driver(self, steering_ratio: float) -> Driver:
        """The driver, for a vehicle of handwheel / road-wheel ratio ``steering_ratio``; a
        ValueError naming the key for a parameter that is a NaN or infinite number (a NaN
        amplitude would make every handwheel angle NaN)."""
        check_finite(self.driver_spec, "[driver]")
        return make_driver(self.driver_spec, steering_ratio)

    def tires(self, seed: int) -> TireVariation:
        tv = TireVariation(self.box, self.duration, self.tire_variation, self.tire_hold, seed,
                           schedule=self.tire_schedule or None)
        return FrictionPatched(tv, self.friction_patches) if self.friction_patches else tv

    def traction_demand(self, t: float, vx: float) -> float:
        """Traction demand per unit mass [m/s^2] at time ``t`` and speed ``vx``.

        With ``speed_gain`` k > 0 the scenario's driver holds the speed profile
        ``v_ref(t) = vx0 + ax t`` (what "10 m/s accelerating at 1 m/s^2" means on a test track):
        ``ax_cmd = ax + k (v_ref - vx)``, clipped to +-ax_limit. With k = 0 it is the constant
        demand ``ax``, and the speed then also drops with the front tire's scrub drag.
        """
        if self.speed_gain <= 0.0:
            return self.ax
        demand = self.ax + self.speed_gain * (self.vx0 + self.ax * t - vx)
        return min(max(demand, -self.ax_limit), self.ax_limit)

    def with_overrides(self, **changes: Any) -> Scenario:
        return replace(self, **changes)


class FrictionPatched(TireVariation):
    """Tire scales with the friction scales multiplied by ``scale`` for t in [start, end)."""

    def __init__(self, base: TireVariation,
                 patches: tuple[tuple[float, float, float], ...]) -> None:
        self.__dict__.update(base.__dict__)
        self._base, self.patches = base, patches

    def scales(self, t: float) -> dict[str, float]:
        out = dict(self._base.scales(t))
        for start, end, scale in self.patches:
            if start <= t < end:
                for role in ("mu_f_scale", "mu_r_scale"):
                    out[role] = out.get(role, 1.0) * scale
        return out

    def friction_scale(self, t: float) -> float:
        """The patches' friction multiple at ``t`` (1 outside them)."""
        k = 1.0
        for start, end, scale in self.patches:
            if start <= t < end:
                k *= scale
        return k


def _patches(tires: dict[str, Any], where: str) -> tuple[tuple[float, float, float], ...]:
    out = []
    for i, pt in enumerate(tires.get("friction_patch", [])):
        w = f"{where} [[tires.friction_patch]] #{i + 1}"
        if not isinstance(pt, dict):
            raise ScenarioError(f"{w}: expected a table with start_s, end_s, scale")
        a, b, k = _num(pt, "start_s", w), _num(pt, "end_s", w), _num(pt, "scale", w)
        if not (0.0 <= a < b and k > 0.0):
            raise ScenarioError(f"{w}: need 0 <= start_s < end_s and scale > 0, got "
                                f"{a}, {b}, {k}")
        out.append((a, b, k))
    return tuple(out)


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a bundled scenario by name or a scenario file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.exists():
        bundled = ", ".join(available_scenarios())
        raise ScenarioError(f"scenario {str(name_or_path)!r} not found (bundled: {bundled})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {path}: not valid TOML: {exc}") from None
    return scenario_from_dict(data, source=str(path))


def check_finite(value: Any, where: str) -> None:
    """A ValueError naming the key of the first NaN or infinite number in ``value`` (nested
    tables and lists are walked)."""
    if isinstance(value, dict):
        for k, v in value.items():
            check_finite(v, f"{where}.{k}")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            check_finite(v, f"{where}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")


def _num(table: dict[str, Any], key: str, where: str, default: float | None = None, *,
         lo: float | None = None, positive: bool = False) -> float:
    """``table[key]`` as a finite number (``default`` when absent; None: required), at least
    ``lo`` and (``positive``) > 0; a ScenarioError naming the key otherwise."""
    if key not in table:
        if default is None:
            raise ScenarioError(f"{where}: missing required field {key!r}")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where}.{key}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ScenarioError(f"{where}.{key}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise ScenarioError(f"{where}.{key}: must be > 0, got {value!r}")
    if lo is not None and not value >= lo:
        raise ScenarioError(f"{where}.{key}: must be >= {lo:g}, got {value!r}")
    return float(value)


def _bool(table: dict[str, Any], key: str, where: str, default: bool) -> bool:
    v = table.get(key, default)
    if not isinstance(v, bool):
        raise ScenarioError(f"{where}.{key}: expected true or false, got {v!r}")
    return v


def _uncertainty_path(tires: dict[str, Any], source: str) -> str | None:
    """``[tires] uncertainty``: a path relative to the scenario file (or "scenario")."""
    v = tires.get("uncertainty")
    if v is None:
        return None
    if not isinstance(v, str):
        raise ScenarioError(f"scenario {source} [tires].uncertainty: expected a file path")
    if v == "scenario" or Path(v).is_absolute() or not Path(source).exists():
        return v
    return str(Path(source).parent / v)


def check_length(duration: float, step: float, hold: float | None, where: str) -> None:
    """Refuse a run longer than :data:`MAX_STEPS` steps, or with more tire-variation knots
    (``duration / hold``), before anything is allocated for it."""
    if duration / step > MAX_STEPS:
        raise ScenarioError(f"{where}: duration {duration:g} s is {duration / step:.3g} steps of "
                            f"{step:g} s; at most {MAX_STEPS:.0e} steps")
    if hold is not None and duration / hold > MAX_STEPS:
        raise ScenarioError(f"{where}: duration {duration:g} s is {duration / hold:.3g} tire "
                            f"draws of hold {hold:g} s; at most {MAX_STEPS:.0e}")


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    where = f"scenario {source}"
    for name in TABLES:
        if name in data and not isinstance(data[name], dict):
            raise ScenarioError(f"{where} [{name}]: expected a table, got {data[name]!r}")
    s = data.get("scenario", {})
    init = data.get("initial", {})
    lon = data.get("longitudinal", {})
    tires = data.get("tires", {})
    duration = _num(s, "duration", f"{where} [scenario]", positive=True)
    step = _num(s, "step", f"{where} [scenario]", 0.02, positive=True)
    if not abs(duration / step - round(duration / step)) < 1e-9:
        raise ScenarioError(f"{where}: duration {duration} s must be a positive multiple of the "
                            f"step {step} s")
    variation = str(tires.get("variation", "uniform"))
    hold = _num(tires, "hold", f"{where} [tires]", 0.5, positive=True)
    check_length(duration, step, hold if variation in ("uniform", "switching") else None, where)
    try:
        check_finite(data.get("driver", {}), f"{where} [driver]")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    plant = {k: _num(data.get("plant", {}), k, f"{where} [plant]")
             for k in data.get("plant", {})}
    half = {k: _num(tires, key, f"{where} [tires]", getattr(NOMINAL_BOX, k))
            for k, key in (("C", "C"), ("mu", "mu"), ("R_mu", "Rmu"), ("add_vy", "add_vy"),
                           ("add_r", "add_r"))}
    try:
        box = UncertaintyBox(**half)
    except ValueError as exc:
        raise ScenarioError(f"{where} [tires]: {exc}") from None
    sc = Scenario(
        name=str(s.get("name", Path(source).stem)),
        description=str(s.get("description", "")),
        duration=duration,
        step=step,
        vx0=_num(init, "vx", f"{where} [initial]", positive=True),
        vy0=_num(init, "vy", f"{where} [initial]", 0.0),
        r0=_num(init, "r", f"{where} [initial]", 0.0),
        ax=_num(lon, "ax", f"{where} [longitudinal]", 0.0),
        speed_gain=_num(lon, "speed_gain", f"{where} [longitudinal]", 0.0, lo=0.0),
        ax_limit=_num(lon, "ax_limit", f"{where} [longitudinal]", 4.0, lo=0.0),
        driver_spec=dict(data.get("driver", {"kind": "sine"})),
        tire_variation=variation,
        tire_hold=hold,
        tire_schedule={k: tires[k] for k in ("times", "scales") if k in tires},
        box=box,
        friction=_num(tires, "friction", f"{where} [tires]", 1.0, positive=True),
        friction_known=_bool(tires, "friction_known", f"{where} [tires]", True),
        uncertainty_file=_uncertainty_path(tires, source),
        friction_patches=_patches(tires, where),
        plant_parameters=plant,
        can=dict(data.get("can", {})),
        source=source,
    )
    if not sc.friction > 0:
        raise ScenarioError(f"{where} [tires] friction: must be > 0, got {sc.friction}")
    try:  # fail at load time, not mid-run
        sc.driver(VehicleParams().steering_ratio)
        sc.tires(0)
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return sc
