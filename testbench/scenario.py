"""Scenarios as TOML files: duration, step, initial state, longitudinal demand, driver, tires.

A scenario is named by a bundled file (``testbench/scenarios/<name>.toml``) or given as a path.
Every field has the unit in its name or comment; see ``scenarios/slalom.toml`` for the layout.
The ``[driver]`` angles are road-wheel angles (the vehicle's steering ratio turns them into
handwheel angles); ``[tires] friction`` is the friction level, a multiple of the plant's nominal
``mu``; ``[plant]`` sets FMU variables by their own names (the step, the initial state and the
friction reach the plant through its interface roles instead).
"""

from __future__ import annotations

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
    box: UncertaintyBox = field(default_factory=UncertaintyBox)
    friction: float = 1.0  # -, multiple of the plant's nominal mu
    plant_parameters: dict[str, float] = field(default_factory=dict)  # by FMU variable name
    description: str = ""
    source: str = "<built-in>"

    @property
    def n_steps(self) -> int:
        n = round(self.duration / self.step)
        return int(n)

    def driver(self, steering_ratio: float) -> Driver:
        """The driver, for a vehicle of handwheel / road-wheel ratio ``steering_ratio``."""
        return make_driver(self.driver_spec, steering_ratio)

    def tires(self, seed: int) -> TireVariation:
        return TireVariation(self.box, self.duration, self.tire_variation, self.tire_hold, seed)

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


def _num(table: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise ScenarioError(f"{where}: missing required field {key!r}")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where}.{key}: expected a number, got {value!r}")
    return float(value)


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    s = data.get("scenario", {})
    init = data.get("initial", {})
    lon = data.get("longitudinal", {})
    tires = data.get("tires", {})
    where = f"scenario {source}"
    duration = _num(s, "duration", f"{where} [scenario]")
    step = _num(s, "step", f"{where} [scenario]", 0.02)
    if not (duration > 0 and step > 0 and abs(duration / step - round(duration / step)) < 1e-9):
        raise ScenarioError(f"{where}: duration {duration} s must be a positive multiple of the "
                            f"step {step} s")
    try:
        box = UncertaintyBox(
            C=_num(tires, "C", f"{where} [tires]", NOMINAL_BOX.C),
            mu=_num(tires, "mu", f"{where} [tires]", NOMINAL_BOX.mu),
            R_mu=_num(tires, "Rmu", f"{where} [tires]", NOMINAL_BOX.R_mu),
        )
    except ValueError as exc:
        raise ScenarioError(f"{where} [tires]: {exc}") from None
    sc = Scenario(
        name=str(s.get("name", Path(source).stem)),
        description=str(s.get("description", "")),
        duration=duration,
        step=step,
        vx0=_num(init, "vx", f"{where} [initial]"),
        vy0=_num(init, "vy", f"{where} [initial]", 0.0),
        r0=_num(init, "r", f"{where} [initial]", 0.0),
        ax=_num(lon, "ax", f"{where} [longitudinal]", 0.0),
        speed_gain=_num(lon, "speed_gain", f"{where} [longitudinal]", 0.0),
        ax_limit=_num(lon, "ax_limit", f"{where} [longitudinal]", 4.0),
        driver_spec=dict(data.get("driver", {"kind": "sine"})),
        tire_variation=str(tires.get("variation", "uniform")),
        tire_hold=_num(tires, "hold", f"{where} [tires]", 0.5),
        box=box,
        friction=_num(tires, "friction", f"{where} [tires]", 1.0),
        plant_parameters={k: float(v) for k, v in data.get("plant", {}).items()},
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
