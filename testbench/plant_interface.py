"""Plant interface: which FMU variable plays which role, in which unit and with which sign.

A plant interface is a small TOML file, one per plant model::

    [plant]
    name = "SingleTrack"

    [inputs]                       # role = variable, or a table with unit / sign
    steering = { name = "delta_cmd", unit = "rad" }
    accel = "ax_cmd"
    Cf_scale = "Cf_scale"          # optional tire-parameter inputs

    [outputs]
    vx = { name = "vx", unit = "m/s" }
    r = { name = "r", unit = "rad/s", sign = 1 }

    [parameters]                    # optional: roles the bench sets before initialization
    vx0 = "vx0"                     # initial state: vx0, vy0, r0
    mu = "mu"                       # friction: a run's friction level reaches the FMU here

    [vehicle]                       # optional: the nominal vehicle the controller and the limits
    m = 1231.0                      # assume for this plant (SI; defaults: VehicleParams())
    Cf = 100000.0
    steering_ratio = 15.0           # handwheel / road-wheel angle

    [vehicle_parameters]            # optional: the FMU parameter of a [vehicle] field (default:
    m = "mass"                      # the FMU's parameter of the same name, when it has one)

    [vehicle_declared_only]         # optional: fields deliberately not the FMU's own values
    Cf = "the single-track axle fitted to the plant's Magic Formula axle"   # (the reason)

Every ``[vehicle]`` field (``g`` too, the Table II value) that names an FMU parameter is compared
with that parameter's start value (after a scenario's ``[plant]`` values) before a run
(:meth:`PlantInterface.check_vehicle`), in SI: the FMU's value is converted from the unit it
declares (:func:`vehicle_unit`); a field the run sends by a parameter role (``mu``) is not
compared, the role sets it.

The bench works in SI units and ISO 8855 signs; an entry's ``unit`` and ``sign`` say how the FMU's
own value relates to that: ``value_SI = sign * factor(unit) * value_FMU`` (``sign = -1`` for an SAE
lateral axis, ``unit = "deg"`` for an FMU that speaks degrees, ...).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcmpc_fmu.vehicle import VehicleParams

# role -> (SI unit, required?, description)
INPUT_ROLES: dict[str, tuple[str, bool, str]] = {
    "steering": ("rad", True, "road-wheel angle command"),
    "accel": ("m/s2", True, "longitudinal acceleration demand"),
    "Cf_scale": ("1", False, "front cornering-stiffness multiplier"),
    "Cr_scale": ("1", False, "rear cornering-stiffness multiplier"),
    "mu_f_scale": ("1", False, "front friction multiplier"),
    "mu_r_scale": ("1", False, "rear friction multiplier"),
    "Rmu_f_scale": ("1", False, "front friction-ratio multiplier"),
    "Rmu_r_scale": ("1", False, "rear friction-ratio multiplier"),
}
OUTPUT_ROLES: dict[str, tuple[str, bool, str]] = {
    "vx": ("m/s", True, "longitudinal speed"),
    "vy": ("m/s", True, "lateral speed at the CG"),
    "r": ("rad/s", True, "yaw rate"),
    "ay": ("m/s2", False, "lateral acceleration"),
    "alpha_f": ("rad", False, "front slip angle"),
    "alpha_r": ("rad", False, "rear slip angle"),
    "Fyf": ("N", False, "front axle lateral force"),
    "Fyr": ("N", False, "rear axle lateral force"),
    "delta": ("rad", False, "actual road-wheel angle"),
    "X": ("m", False, "global X"),
    "Y": ("m", False, "global Y"),
    "psi": ("rad", False, "heading"),
    "beta": ("rad", False, "sideslip angle"),
    "Fzf": ("N", False, "front axle normal load"),
    "Fzr": ("N", False, "rear axle normal load"),
}
PARAMETER_ROLES: dict[str, tuple[str, bool, str]] = {
    "vx0": ("m/s", False, "initial longitudinal speed"),
    "vy0": ("m/s", False, "initial lateral speed"),
    "r0": ("rad/s", False, "initial yaw rate"),
    "mu": ("1", False, "tire-road friction coefficient (a run's friction level sets it)"),
}
TIRE_SCALE_ROLES = tuple(k for k in INPUT_ROLES if k.endswith("_scale"))
# [vehicle]: the nominal parameters a plant declares (name -> (SI unit, valid-range description))
VEHICLE_FIELDS: dict[str, tuple[str, str]] = {
    "m": ("kg", "> 0"), "Iz": ("kg m^2", "> 0"), "a": ("m", "> 0"), "b": ("m", "> 0"),
    "Cf": ("N/rad", "> 0"), "Cr": ("N/rad", "> 0"), "mu": ("-", "> 0"),
    "Rmu_f": ("-", "in (0, 1]"), "Rmu_r": ("-", "in (0, 1]"),
    "steering_ratio": ("-", "> 0"),
}
# the VehicleParams fields compared with the FMU's parameters: [vehicle]'s and g (the gravity of
# the bench's limits and the controller's axle loads; not settable in [vehicle])
COMPARED_FIELDS: tuple[str, ...] = (*VEHICLE_FIELDS, "g")
VEHICLE_UNIT: dict[str, str] = {**{k: u for k, (u, _) in VEHICLE_FIELDS.items()}, "g": "m/s2"}
# the parameter role that sends a vehicle field on every run (the field is then not compared)
SENT_FIELDS: dict[str, str] = {"mu": "mu"}  # role -> VehicleParams field

# unit -> factor to SI (value_SI = factor * value)
UNIT_FACTORS: dict[str, float] = {
    "1": 1.0, "": 1.0,
    "rad": 1.0, "deg": 0.017453292519943295,
    "rad/s": 1.0, "deg/s": 0.017453292519943295,
    "m/s": 1.0, "km/h": 1.0 / 3.6,
    "m/s2": 1.0, "m/s^2": 1.0, "g": 9.80665,
    "N": 1.0, "kN": 1000.0,
    "m": 1.0, "s": 1.0,
    # the [vehicle] quantities (VEHICLE_UNIT): cornering stiffness, mass, yaw inertia, length
    "N/rad": 1.0, "N/deg": 180.0 / math.pi, "kN/rad": 1000.0, "kN/deg": 180000.0 / math.pi,
    "kg": 1.0, "kg m^2": 1.0, "kg.m2": 1.0, "kg.m^2": 1.0, "kg*m^2": 1.0, "kg m2": 1.0,
    "mm": 0.001, "cm": 0.01, "-": 1.0,
}
# units that measure the same quantity as the SI unit of a role
_COMPATIBLE = {
    "rad": {"rad", "deg"}, "rad/s": {"rad/s", "deg/s"}, "m/s": {"m/s", "km/h"},
    "m/s2": {"m/s2", "m/s^2", "g"}, "N": {"N", "kN"}, "m": {"m"}, "1": {"1", ""},
}
# units of UNIT_FACTORS that measure the same quantity as the SI unit of a [vehicle] field
_VEHICLE_COMPATIBLE = {
    "N/rad": {"N/rad", "N/deg", "kN/rad", "kN/deg"}, "kg": {"kg"},
    "kg m^2": {"kg m^2", "kg.m2", "kg.m^2", "kg*m^2", "kg m2"}, "m": {"m", "mm", "cm"},
    "m/s2": _COMPATIBLE["m/s2"], "-": {"-", "1", ""},
}
# the SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of a [vehicle] field's unit, to read
# a model description's own <Unit><BaseUnit> definitions
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_VEHICLE_EXPONENTS: dict[str, tuple[int, ...]] = {
    "N/rad": (1, 1, -2, 0, 0, 0, 0, -1), "kg": (1, 0, 0, 0, 0, 0, 0, 0),
    "kg m^2": (1, 2, 0, 0, 0, 0, 0, 0), "m": (0, 1, 0, 0, 0, 0, 0, 0),
    "m/s2": (0, 1, -2, 0, 0, 0, 0, 0), "-": (0, 0, 0, 0, 0, 0, 0, 0),
}


class InterfaceError(ValueError):
    """The FMU does not fit the plant interface; the message lists every problem."""


@dataclass(frozen=True)
class Binding:
    """One role bound to an FMU variable: ``SI = sign * factor * fmu``."""

    role: str
    name: str
    unit: str
    sign: float = 1.0

    @property
    def gain(self) -> float:
        return self.sign * UNIT_FACTORS[self.unit]

    def to_si(self, value: float) -> float:
        return value * self.gain

    def from_si(self, value: float) -> float:
        return value / self.gain


@dataclass(frozen=True)
class PlantInterface:
    name: str
    inputs: dict[str, Binding]
    outputs: dict[str, Binding]
    parameters: dict[str, Binding] = field(default_factory=dict)
    source: str = "<built-in>"
    vehicle: dict[str, float] = field(default_factory=dict)  # [vehicle] overrides, SI
    # [vehicle_parameters]: field -> the FMU parameter that holds it (explicit entries only)
    vehicle_parameters: dict[str, str] = field(default_factory=dict)
    # [vehicle_declared_only]: field -> why its value deliberately is not the FMU's
    vehicle_declared_only: dict[str, str] = field(default_factory=dict)

    def vehicle_params(self) -> VehicleParams:
        """The nominal vehicle the controller and the bench's limits assume for this plant:
        ``VehicleParams()`` (Table II) with the ``[vehicle]`` values of the interface file."""
        return VehicleParams(**self.vehicle)

    @classmethod
    def load(cls, path: str | Path) -> PlantInterface:
        """The interface of a TOML file, read once per file and process (a changed file, by
        size or mtime, is read again: a campaign worker loads the same file for every run)."""
        path = Path(path)
        try:
            st = path.stat()
        except FileNotFoundError:
            raise InterfaceError(f"plant interface file not found: {path}") from None
        key = (str(path), str(path.resolve()), st.st_size, st.st_mtime_ns)
        hit = _LOADED.get(key)
        if hit is not None:
            return hit
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise InterfaceError(f"plant interface file not found: {path}") from None
        except tomllib.TOMLDecodeError as exc:
            raise InterfaceError(f"plant interface {path}: not valid TOML: {exc}") from None
        iface = cls.from_dict(data, source=str(path))
        if len(_LOADED) >= 64:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = iface
        return iface

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> PlantInterface:
        problems: list[str] = []
        sections = {
            "inputs": INPUT_ROLES, "outputs": OUTPUT_ROLES, "parameters": PARAMETER_ROLES,
        }
        bound: dict[str, dict[str, Binding]] = {}
        for section, roles in sections.items():
            bound[section] = {}
            for role, entry in dict(data.get(section, {})).items():
                if role not in roles:
                    problems.append(
                        f"[{section}] unknown role {role!r} (known: {', '.join(roles)})"
                    )
                    continue
                si_unit = roles[role][0]
                if isinstance(entry, str):
                    entry = {"name": entry}
                if not isinstance(entry, dict) or "name" not in entry:
                    problems.append(f"[{section}] {role}: expected a variable name or a table "
                                    "with 'name'")
                    continue
                unit = str(entry.get("unit", si_unit))
                sign = float(entry.get("sign", 1.0))
                if unit not in UNIT_FACTORS or unit not in _COMPATIBLE.get(si_unit, {si_unit}):
                    problems.append(f"[{section}] {role}: unit {unit!r} cannot express "
                                    f"{si_unit!r}")
                    continue
                if sign not in (1.0, -1.0):
                    problems.append(f"[{section}] {role}: sign must be 1 or -1, got {sign}")
                    continue
                bound[section][role] = Binding(role, str(entry["name"]), unit, sign)
            for role, (_, required, desc) in roles.items():
                if required and role not in bound[section]:
                    problems.append(f"[{section}] required role {role!r} ({desc}) is not bound")
        vehicle = _vehicle_table(data.get("vehicle", {}), problems)
        names = _field_table(data.get("vehicle_parameters", {}), "vehicle_parameters",
                             "the FMU parameter's name", problems)
        declared = _field_table(data.get("vehicle_declared_only", {}), "vehicle_declared_only",
                                "the reason", problems)
        if problems:
            raise InterfaceError(f"plant interface {source} is invalid:\n  - "
                                 + "\n  - ".join(problems))
        return cls(
            name=str(data.get("plant", {}).get("name", "plant")),
            inputs=bound["inputs"], outputs=bound["outputs"], parameters=bound["parameters"],
            source=source, vehicle=vehicle, vehicle_parameters=names,
            vehicle_declared_only=declared,
        )

    def check(self, model_description: Any) -> None:
        """Check every binding against an fmpy ``ModelDescription``; raise one listed error."""
        variables = {v.name: v for v in model_description.modelVariables}
        problems: list[str] = []
        expected = (
            [(b, "input", INPUT_ROLES) for b in self.inputs.values()]
            + [(b, "output", OUTPUT_ROLES) for b in self.outputs.values()]
            + [(b, "parameter", PARAMETER_ROLES) for b in self.parameters.values()]
        )
        for binding, causality, roles in expected:
            want = f"{causality} Real/Float64 in {binding.unit!r} ({roles[binding.role][2]})"
            var = variables.get(binding.name)
            if var is None:
                close = difflib.get_close_matches(binding.name, list(variables), n=3, cutoff=0.5)
                hint = f"; closest names in the FMU: {', '.join(close)}" if close else ""
                problems.append(f"{binding.role}: variable {binding.name!r} missing, expected "
                                f"{want}{hint}")
                continue
            if var.type not in ("Real", "Float64"):
                problems.append(f"{binding.role}: {binding.name!r} is {var.type}, expected {want}")
            ok_causality = {"input": {"input"}, "output": {"output"},
                            "parameter": {"parameter"}}[causality]
            if var.causality not in ok_causality:
                problems.append(f"{binding.role}: {binding.name!r} has causality "
                                f"{var.causality!r}, expected {want}")
            fmu_unit = _declared_unit(var)
            if fmu_unit is not None and fmu_unit != binding.unit and not (
                fmu_unit in ("", "1") and binding.unit in ("", "1")
            ):
                problems.append(f"{binding.role}: {binding.name!r} is declared in {fmu_unit!r} "
                                f"but the interface says {binding.unit!r}")
        for key, name in self.vehicle_parameters.items():
            var = variables.get(name)
            if var is None or var.causality != "parameter" or var.type not in ("Real", "Float64"):
                close = difflib.get_close_matches(name, list(variables), n=3, cutoff=0.5)
                hint = f"; closest names in the FMU: {', '.join(close)}" if close else ""
                what = "missing" if var is None else f"is {var.causality} {var.type}"
                problems.append(f"[vehicle_parameters] {key}: variable {name!r} {what}, expected "
                                f"a Real/Float64 parameter ({VEHICLE_UNIT.get(key, '')}){hint}")
        if problems:
            raise InterfaceError(
                f"FMU {model_description.modelName!r} does not fit plant interface "
                f"{self.name!r} ({self.source}): {len(problems)} problem(s):\n  - "
                + "\n  - ".join(problems)
            )


    def vehicle_bindings(self, model_description: Any) -> dict[str, str]:
        """[vehicle] field -> the FMU parameter that holds it: the ``[vehicle_parameters]``
        entry, else the FMU's Real parameter of the field's own name, when there is one (the
        fields of :data:`COMPARED_FIELDS`)."""
        params = {v.name for v in model_description.modelVariables
                  if v.causality == "parameter" and v.type in ("Real", "Float64")}
        out: dict[str, str] = {}
        for key in COMPARED_FIELDS:
            name = self.vehicle_parameters.get(key, key)
            if name in params:
                out[key] = name
        return out

    def check_vehicle(self, model_description: Any, vehicle: VehicleParams,
                      overrides: Mapping[str, float] | None = None) -> dict[str, Any]:
        """Compare the nominal ``vehicle`` (this interface's, :meth:`vehicle_params`) with the
        FMU's own parameter start values, ``overrides`` (a scenario's ``[plant]``, by FMU
        name) taking their place. A field sent by a bound parameter role on every run
        (``mu``) and a field of ``[vehicle_declared_only]`` are not compared. Raises one
        :class:`InterfaceError` listing every mismatch (field, both values, the FMU's unit and
        its value in SI): the FMU's values are converted from their declared unit
        (:func:`vehicle_unit`) and compared in SI, a unit that cannot be converted to the
        field's is refused by name;
        returns what was compared: ``{"checked": {field: fmu_name}, "sent": {field:
        fmu_name}, "declared_only": {field: reason}, "unchecked": [fields the FMU has no
        parameter for]}``."""
        variables = {v.name: v for v in model_description.modelVariables}
        overrides = dict(overrides or {})
        bindings = self.vehicle_bindings(model_description)
        sent = {f: self.parameters[r].name for r, f in SENT_FIELDS.items()
                if r in self.parameters}
        checked: dict[str, str] = {}
        problems: list[str] = []
        as_si: list[str] = []  # the FMU's car in [vehicle]'s SI units
        as_fmu: list[str] = []  # the [vehicle] car in the FMU's units, for [plant]
        units_refused = False
        for key in COMPARED_FIELDS:
            name = bindings.get(key)
            if name is None or key in sent or key in self.vehicle_declared_only:
                continue
            mine = float(getattr(vehicle, key))
            var = variables[name]
            conv = vehicle_unit(model_description, key, name)
            if conv.problem is not None:
                problems.append(f"{key}: {conv.problem}")
                units_refused = True
                continue
            if name in overrides:
                theirs = float(overrides[name])
                where = f"{name!r} = {conv.show(theirs)} by the scenario's [plant]"
            else:
                try:
                    theirs = float(var.start)
                except (TypeError, ValueError):
                    problems.append(f"{key}: FMU parameter {name!r} has no numeric start value "
                                    f"({var.start!r}) to compare with [vehicle] {mine:g}")
                    continue
                where = f"{name!r} = {conv.show(theirs)}"
            checked[key] = name
            if not math.isclose(mine, conv.to_si(theirs), rel_tol=1e-9, abs_tol=1e-12):
                problems.append(f"{key}: [vehicle] {mine:g} [{conv.si}] but FMU parameter "
                                f"{where}" + (" (no unit declared: read as SI)"
                                              if conv.unit is None and conv.si != "-" else ""))
                as_si.append(f"{key} = {conv.to_si(theirs)!r}")
                as_fmu.append(f"{name} = {conv.from_si(mine)!r}"
                              + (f" [{conv.unit}]" if conv.unit not in (None, "") else ""))
        if problems:
            remedy = []
            if as_si:
                remedy.append("for the FMU's car, give [vehicle] its values in SI: "
                              f"{', '.join(as_si)}; or, for the [vehicle] car, set the FMU's "
                              "parameters in the scenario's [plant], in the FMU's units: "
                              f"{', '.join(as_fmu)}")
            if units_refused:
                remedy.append("for a unit the bench cannot convert, declare the FMU parameter "
                              "in a unit of the field's SI unit (or define the unit by a "
                              "<BaseUnit> in the model description)")
            remedy.append("for a deliberate model mismatch, name the field in "
                          "[vehicle_declared_only] with the reason")
            raise InterfaceError(
                f"plant interface {self.name!r} ({self.source}): its [vehicle] is not the car "
                f"of the FMU {model_description.modelName!r}, so the controller and the bench's "
                f"limits would assume another vehicle than the plant: {len(problems)} "
                "mismatch(es):\n  - " + "\n  - ".join(problems)
                + "\n  (" + "; or, ".join(remedy) + ")")
        return {"checked": checked, "sent": sent,
                "declared_only": dict(self.vehicle_declared_only),
                "unchecked": [k for k in COMPARED_FIELDS
                              if k not in checked and k not in sent
                              and k not in self.vehicle_declared_only]}



@dataclass(frozen=True)
class VehicleUnit:
    """How the values of the FMU parameter of a ``[vehicle]`` field convert to the field's SI
    unit: ``SI = factor * value + offset``; ``problem`` says why they cannot (then the factor
    is nan)."""

    key: str
    name: str
    unit: str | None  # as the FMU declares it (None: no unit declared, read as SI)
    factor: float = 1.0
    offset: float = 0.0
    problem: str | None = None

    @property
    def si(self) -> str:
        return VEHICLE_UNIT[self.key]

    @property
    def converts(self) -> bool:
        return self.factor != 1.0 or self.offset != 0.0

    def to_si(self, value: float) -> float:
        return self.factor * value + self.offset

    def from_si(self, value: float) -> float:
        return (value - self.offset) / self.factor

    def show(self, value: float) -> str:
        """``value`` as the FMU gives it, its unit and, when it differs, its SI value."""
        text = f"{value:g}" + (f" [{self.unit}]" if self.unit not in (None, "") else "")
        return text + (f" = {self.to_si(value):g} [{self.si}]" if self.converts else "")


def vehicle_unit(model_description: Any, key: str, name: str) -> VehicleUnit:
    """The conversion of FMU parameter ``name`` (the FMU's unit of the ``[vehicle]`` field
    ``key``) to the field's SI unit (:data:`VEHICLE_UNIT`). The declared unit (the variable's,
    else its type's) is read, in this order, as: a ``<Unit>`` of the model description with a
    ``<BaseUnit>`` (its factor and offset; its exponents must be the field's, an angle's ``rad``
    may be left out), a ``<DisplayUnit>`` of such a unit, else a unit of :data:`UNIT_FACTORS`
    that measures the field's quantity. No unit declared: the value is taken as SI. A
    variable's ``displayUnit`` does not matter (FMI: start values are in ``unit``)."""
    var = {v.name: v for v in model_description.modelVariables}[name]
    unit = _declared_unit(var)
    si = VEHICLE_UNIT[key]
    if unit is None:
        return VehicleUnit(key, name, unit)

    def refuse(why: str) -> VehicleUnit:
        return VehicleUnit(key, name, unit, math.nan, math.nan,
                           f"unit {unit!r} of FMU parameter {name!r} cannot be compared with "
                           f"[vehicle] {key} [{si}]: {why}")

    want = _VEHICLE_EXPONENTS[si]
    defined = {u.name: u for u in getattr(model_description, "unitDefinitions", None) or []}
    display = None
    if unit not in defined or defined[unit].baseUnit is None:
        display = next(((u, d) for u in defined.values() if u.baseUnit is not None
                        for d in u.displayUnits if d.name == unit), None)
    base = defined[unit].baseUnit if unit in defined else None
    if display is not None:
        base = display[0].baseUnit
    if base is not None:
        exps = tuple(int(getattr(base, b, 0) or 0) for b in _BASE)
        if exps[:7] != want[:7] or exps[7] not in {want[7], 0}:
            dims = " ".join(f"{b}^{e}" if e != 1 else b
                            for b, e in zip(_BASE, exps, strict=True) if e) or "1"
            what = (f"a display unit of {display[0].name!r}, " if display else "")
            return refuse(f"the model description defines {unit!r} as {what}{dims} (x "
                          f"{float(base.factor):g}), not a unit of {si}")
        factor, offset = float(base.factor), float(base.offset)
        if display is not None:  # display = d.factor * value_unit + d.offset
            d = display[1]
            factor, offset = (factor / float(d.factor) if float(d.factor) else math.nan,
                              offset - factor * float(d.offset) / float(d.factor or 1.0))
        if not (math.isfinite(factor) and factor > 0 and math.isfinite(offset)):
            return refuse(f"the model description gives {unit!r} the factor {factor:g} and "
                          f"offset {offset:g} to SI")
        return VehicleUnit(key, name, unit, factor, offset)
    if unit in _VEHICLE_COMPATIBLE[si]:
        return VehicleUnit(key, name, unit, UNIT_FACTORS[unit])
    if unit in UNIT_FACTORS:
        return refuse(f"{unit!r} is not a unit of {si}")
    return refuse(f"the bench knows no unit {unit!r} and the model description defines it "
                  f"by no <BaseUnit> (units of {si} it knows: "
                  f"{', '.join(repr(u) for u in sorted(_VEHICLE_COMPATIBLE[si]) if u)})")


def _unknown(key: str, known: Any) -> str:
    """The tail of an unknown key's message: the close names, if any, and the known ones."""
    close = difflib.get_close_matches(key, list(known), n=2, cutoff=0.5)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return f"{hint}; known: {', '.join(known)}"


def _field_table(table: Any, section: str, what: str, problems: list[str]) -> dict[str, str]:
    """Validate a table of VehicleParams field -> text (a name, a reason)."""
    if not isinstance(table, dict):
        problems.append(f"[{section}] must be a table of vehicle field = {what}")
        return {}
    out: dict[str, str] = {}
    for key, value in table.items():
        if key not in COMPARED_FIELDS:
            problems.append(f"[{section}] {key}: unknown vehicle field"
                            f"{_unknown(key, COMPARED_FIELDS)}")
        elif not isinstance(value, str) or not value.strip():
            problems.append(f"[{section}] {key} = {value!r}: expected {what} (a string)")
        else:
            out[key] = value.strip()
    return out


def _vehicle_table(table: Any, problems: list[str]) -> dict[str, float]:
    """Validate a ``[vehicle]`` table (appending to ``problems``); return its values in SI."""
    if not isinstance(table, dict):
        problems.append("[vehicle] must be a table of nominal vehicle parameters")
        return {}
    out: dict[str, float] = {}
    for key, value in table.items():
        if key not in VEHICLE_FIELDS:
            problems.append(f"[vehicle] unknown parameter {key!r}{_unknown(key, VEHICLE_FIELDS)}")
            continue
        unit, valid = VEHICLE_FIELDS[key]
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        v = float(value) if ok else float("nan")
        in_range = ok and v == v and v not in (float("inf"), float("-inf")) and v > 0 and (
            not key.startswith("Rmu") or v <= 1.0)
        if not in_range:
            problems.append(f"[vehicle] {key} = {value!r} [{unit}]: must be a number {valid}")
            continue
        out[key] = v
    return out


def _declared_unit(var: Any) -> str | None:
    unit = getattr(var, "unit", None)
    if unit is None and getattr(var, "declaredType", None) is not None:
        unit = getattr(var.declaredType, "unit", None)
    return unit


BUNDLED_INTERFACES = Path(__file__).with_name("interfaces")
# (path as given, resolved path, size, mtime) -> the loaded interface (PlantInterface.load)
_LOADED: dict[tuple[str, str, int, int], PlantInterface] = {}


def bundled_interface(model_name: str) -> PlantInterface:
    """The interface file shipped for a bundled plant (``testbench/interfaces/<model>.toml``)."""
    path = BUNDLED_INTERFACES / f"{model_name}.toml"
    if not path.exists():
        raise InterfaceError(
            f"no bundled plant interface for model {model_name!r}; pass --interface PATH.toml "
            f"(bundled: {', '.join(p.stem for p in BUNDLED_INTERFACES.glob('*.toml'))})"
        )
    return PlantInterface.load(path)
