"""The calibration file: a plant's fitted uncertainty set, as TOML.

Layout (every figure with its unit)::

    [plant]                 # what was calibrated
    model_name = "TwoTrack"
    guid = "{...}"          # FMI 2 guid / FMI 3 instantiation token
    fmi_version = "2.0"
    interface = "testbench/interfaces/TwoTrack.toml"

    [box]                   # the fitted UncertaintyBox: relative half-widths, and the
    C = 0.35                # per-step additive bounds on the rows vy [m/s], r [rad/s]
    mu = 0.10
    Rmu = 0.10
    add_vy = 0.05
    add_r = 0.03

    [actuator]              # the identified steering actuator (none: identified = false)
    identified = true
    tau_s = 0.05            # first-order lag [s]
    rate_max_rad_s = 1.0    # road-wheel rate limit [rad/s]
    ...                     # the fit's end-angle errors [rad], training and held-out

    [additive]              # how the additive bounds were fitted, and the force excess [N]
    equivalent_front_N = 3000.0   # add = equivalent_front_N x direction
    direction = [1.6e-5, 1.0e-5]  # (m/s, rad/s) per N of front force per step
    rear_N = 120.0          # residual beyond the box per axle channel, as held axle forces
    front_N = 900.0

    [coverage]              # the bench's model-validity check on training and held-out data
    ...

    [calibration]           # how: step, seeds, counts, wall time, command
    ...

:func:`load_calibration` reads the file back (:class:`Calibration`); a run given the file
designs on its box, additive channel included (``gcmpc-bench run --uncertainty FILE``), and a
model-based controller compensates its identified actuator (``DasSettings.actuator_tau`` /
``actuator_rate_max``). A file without ``add_vy`` / ``add_r`` has no additive channel, one
without an identified ``[actuator]`` no actuator.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcmpc_fmu.actuator import SteeringActuator
from gcmpc_fmu.uncertain_tire import UncertaintyBox


class CalibrationError(ValueError):
    """A calibration file is missing or malformed; the message names the field."""


@dataclass(frozen=True)
class Calibration:
    box: UncertaintyBox
    plant: dict[str, str] = field(default_factory=dict)
    additive_N: tuple[float, float] = (0.0, 0.0)  # noqa: N815  force excess (rear, front) [N]
    additive_fit: dict[str, Any] = field(default_factory=dict)  # [additive] beyond the excess
    coverage: dict[str, Any] = field(default_factory=dict)
    calibration: dict[str, Any] = field(default_factory=dict)
    source: str = "<built-in>"
    actuator: SteeringActuator | None = None  # the identified steering actuator
    actuator_fit: dict[str, Any] = field(default_factory=dict)  # [actuator] beyond tau, rate


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ('"inf"' if v > 0 else '"-inf"')
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    s = str(v).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{s}"'


def dumps(cal: Calibration, header: str = "") -> str:
    """TOML text of ``cal`` (tables: plant, box, additive, coverage.*, calibration)."""
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    b = cal.box

    def table(name: str, items: dict[str, Any]) -> None:
        lines.append(f"\n[{name}]")
        nested = {k: v for k, v in items.items() if isinstance(v, dict)}
        for k, v in items.items():
            if not isinstance(v, dict):
                lines.append(f"{k} = {_value(v)}")
        for k, v in nested.items():
            table(f"{name}.{k}", v)

    table("plant", dict(cal.plant))
    table("box", {"C": b.C, "mu": b.mu, "Rmu": b.R_mu, "add_vy": b.add_vy, "add_r": b.add_r})
    act = cal.actuator
    table("actuator", {"identified": act is not None,
                       **({"tau_s": act.tau, "rate_max_rad_s": act.rate_max}
                          if act is not None else {}),
                       **{k: v for k, v in cal.actuator_fit.items()
                          if k not in ("identified", "tau_s", "rate_max_rad_s")}})
    table("additive", {**cal.additive_fit, "rear_N": cal.additive_N[0],
                       "front_N": cal.additive_N[1]})
    table("coverage", dict(cal.coverage))
    table("calibration", dict(cal.calibration))
    return "\n".join(lines).lstrip("\n") + "\n"


def write_calibration(cal: Calibration, path: Path, header: str = "") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(cal, header))


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file; raises :class:`CalibrationError` naming what is wrong."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"calibration file not found: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"calibration {p}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:  # a folder, no permission, not text
        raise CalibrationError(f"calibration {p}: cannot be read: {exc}") from None
    box_t = data.get("box")
    if not isinstance(box_t, dict):
        raise CalibrationError(f"calibration {p}: missing [box] table (C, mu, Rmu)")
    for name in ("additive", "actuator", "plant", "coverage", "calibration"):
        if not isinstance(data.get(name, {}), dict):
            raise CalibrationError(f"calibration {p}: [{name}] must be a table, got "
                                   f"{data[name]!r}")
    vals = {}
    for key in ("C", "mu", "Rmu", "add_vy", "add_r"):
        v = box_t.get(key, 0.0 if key.startswith("add_") else None)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise CalibrationError(f"calibration {p} [box].{key}: expected a number, got {v!r}")
        vals[key] = float(v)
    try:
        box = UncertaintyBox(C=vals["C"], mu=vals["mu"], R_mu=vals["Rmu"],
                             add_vy=vals["add_vy"], add_r=vals["add_r"])
    except ValueError as exc:
        raise CalibrationError(f"calibration {p} [box]: {exc}") from None
    add = data.get("additive", {})
    act_t = data.get("actuator", {})
    act = None
    if act_t.get("identified", False):
        try:
            act = SteeringActuator(float(act_t["tau_s"]), float(act_t["rate_max_rad_s"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"calibration {p} [actuator]: identified = true needs tau_s "
                                   f"and rate_max_rad_s: {exc}") from None
    excess = []
    for key in ("rear_N", "front_N"):  # a force excess: a finite magnitude
        v = add.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or v < 0:
            raise CalibrationError(f"calibration {p} [additive].{key}: expected a finite force "
                                   f">= 0 [N] (the residual beyond the box), got {v!r}")
        excess.append(float(v))
    return Calibration(box=box, plant={k: str(v) for k, v in data.get("plant", {}).items()},
                       actuator=act, actuator_fit=dict(act_t),
                       additive_N=(excess[0], excess[1]),
                       additive_fit={k: v for k, v in add.items()
                                     if k not in ("rear_N", "front_N")},
                       coverage=dict(data.get("coverage", {})),
                       calibration=dict(data.get("calibration", {})), source=str(p))
