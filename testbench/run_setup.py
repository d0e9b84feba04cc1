"""One run's shared values, decided once before it starts: :class:`RunSetup`.

:func:`build_setup` takes the scenario, the plant FMU (and its interface: given, or the bundled
one of the FMU's model) and the controller choice, and fixes

- the step ``h`` [s] (the scenario's): the master's communication step, the controller's design
  period, the ECU's cycle and the rack node's cycle;
- the nominal vehicle: the interface's ``[vehicle]`` table (Table II for what it leaves out)
  with the run's friction level applied to ``mu``; it sets the bench's limits, the driver's
  intended motion and the handwheel / road-wheel ratio, and the controller designs for it (for
  a withheld friction level, for the interface's vehicle without it). It must be the plant's
  car: every field the FMU has as a parameter is compared with the FMU's start value (after the
  scenario's ``[plant]``; :meth:`PlantInterface.check_vehicle`), and a mismatch is refused
  unless the interface declares it (``[vehicle_declared_only]``); ``mu`` is sent instead;
- the uncertainty box: the controller's design and the bench's robust limits use the
  calibrated box of the uncertainty file when there is one (``--uncertainty FILE``, the
  scenario's ``[tires] uncertainty``, or the plant's bundled
  ``testbench/interfaces/<model>.calibration.toml`` when its GUID matches the FMU's;
  ``docs/calibration.md``), else the scenario's; the tire sampling always uses the scenario's
  box (the plant's spread). A file must have been fitted to this plant (its ``[plant]``
  model name and GUID; ``uncertainty_any_plant=True`` borrows the box of another plant's file,
  without its actuator, with a warning) at this step (``[calibration] step_s``), and its box may
  not be narrower than the scenario's on any tire half-width. A calibration file's identified
  steering actuator goes to a model-based controller's settings (``actuator_tau``,
  ``actuator_rate_max``; unless the settings name ``actuator_tau``);
- the plant parameters by interface role (SI): the initial state ``vx0, vy0, r0`` and, on every
  run whose interface binds it, the friction ``mu`` (the nominal vehicle's ``mu`` times the
  friction level). A scenario's ``[plant]`` table may not set a role's FMU variable, nor a
  vehicle parameter to another value than the run's vehicle has;
- the controller's name and settings.

Every object that has a period of its own is checked against ``h`` (:func:`check_period`); a
part that cannot run at ``h`` is refused before the run with a :class:`SetupError` naming it.
:meth:`RunSetup.as_dict` is what the run's summary records.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

# the controller registry: the one import of it in testbench/
from gcmpc_fmu.controllers import available_controllers, controller_takes_vehicle, make_controller
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.calibrate.calfile import Calibration, CalibrationError, load_calibration
from testbench.plant_interface import (
    BUNDLED_INTERFACES,
    InterfaceError,
    PlantInterface,
    bundled_interface,
    vehicle_unit,
)
from testbench.scenario import Scenario

# settings a controller may not be given directly: the setup owns them
OWNED_SETTINGS = ("vehicle", "params", "box", "Ts", "spec")
__all__ = ["RunSetup", "SetupError", "available_controllers", "build_setup", "check_period",
           "controller_period", "controller_takes_vehicle", "make_controller_for"]


class SetupError(ValueError):
    """The run cannot be set up as asked; the message names the part and why."""


@dataclass(frozen=True)
class RunSetup:
    scenario: Scenario
    seed: int
    plant_path: Path
    plant_kind: str  # "auto" | "cs" | "me"
    interface: PlantInterface
    vehicle: VehicleParams  # the run's nominal vehicle (friction applied)
    controller: str
    controller_settings: Mapping[str, Any] = field(default_factory=dict)
    controller_vehicle: VehicleParams | None = None  # None: ``vehicle``
    plant_roles: Mapping[str, float] = field(default_factory=dict)  # interface role -> SI value
    uncertainty: Calibration | None = None  # the calibrated set the controller designs on
    uncertainty_any_plant: bool = False  # opted in: the file may be another plant's
    # what was compared of the vehicle with the FMU (PlantInterface.check_vehicle)
    vehicle_check: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()  # said before the run (the summary's setup.warnings)

    @property
    def step(self) -> float:
        """s, the run's step (communication step = control period)."""
        return self.scenario.step

    @property
    def box(self) -> UncertaintyBox:
        """The box the controller designs for and the robust limits use: the calibrated one
        when the setup has an uncertainty file, else the scenario's."""
        return self.uncertainty.box if self.uncertainty is not None else self.scenario.box

    @property
    def tire_box(self) -> UncertaintyBox:
        """The box the plant's tire parameters are sampled from (the scenario's)."""
        return self.scenario.box

    @property
    def friction(self) -> float:
        """-, the friction level: a multiple of the interface's nominal mu."""
        return self.scenario.friction

    @property
    def design_vehicle(self) -> VehicleParams:
        """The vehicle the controller designs for."""
        return self.controller_vehicle if self.controller_vehicle is not None else self.vehicle

    def as_dict(self) -> dict[str, Any]:
        """What the summary records of the setup (JSON-friendly)."""
        b = self.box
        return {
            "step_s": self.step,
            "vehicle": asdict(self.vehicle),
            "controller_vehicle": asdict(self.design_vehicle),
            "friction": self.friction,
            "uncertainty_box": {"C": b.C, "mu": b.mu, "Rmu": b.R_mu,
                                **({"add_vy": b.add_vy, "add_r": b.add_r}
                                   if b.has_additive else {})},
            "uncertainty_file": (self.uncertainty.source if self.uncertainty is not None
                                 else None),
            "uncertainty_additive_N": (list(self.uncertainty.additive_N)
                                       if self.uncertainty is not None else None),
            "uncertainty_any_plant": self.uncertainty_any_plant,
            "tire_box": {"C": self.tire_box.C, "mu": self.tire_box.mu,
                         "Rmu": self.tire_box.R_mu},
            "friction_known": self.controller_vehicle is None,
            "controller": {"name": self.controller,
                           "settings": {k: _jsonable(v) for k, v in
                                        self.controller_settings.items()}},
            "plant": {"kind": self.plant_kind,
                      "interface": self.interface.source,
                      "roles": dict(self.plant_roles),
                      "by_name": dict(self.scenario.plant_parameters),
                      "vehicle_check": _jsonable(dict(self.vehicle_check))},
            "warnings": list(self.warnings),
        }


def _jsonable(v: Any) -> Any:
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return repr(v)


def bundled_calibration(iface: PlantInterface, guid: str) -> Calibration | None:
    """The calibration shipped for the plant (``testbench/interfaces/<model>.calibration.toml``)
    when it was made for an FMU of this GUID / instantiation token, else None."""
    path = BUNDLED_INTERFACES / f"{iface.name}.calibration.toml"
    if not path.exists():
        return None
    try:
        cal = load_calibration(path)
    except CalibrationError as exc:
        raise SetupError(str(exc)) from None
    return cal if cal.plant.get("guid") == guid else None


def resolve_uncertainty(scenario: Scenario, iface: PlantInterface, plant_path: Path,
                        uncertainty: str | Path | None, *, any_plant: bool = False
                        ) -> tuple[Calibration | None, list[str]]:
    """The calibrated set of a run and what to warn about it: ``uncertainty`` (a file, or
    ``"scenario"`` for the scenario's box), else the scenario's ``[tires] uncertainty`` file,
    else the plant's bundled calibration (GUID matched), else None (the scenario's box).

    A given file must name this plant in its ``[plant]`` (``model_name`` and ``guid``: the FMU's
    model name and GUID / instantiation token; ``any_plant=True`` accepts another plant's file
    with a warning, and the caller takes no actuator from it); every file, the bundled one too,
    must have been fitted at the scenario's step (``[calibration] step_s``: the additive bounds
    are per step) and its box may not be narrower than the scenario's tire box on any half-width
    (C, mu, Rmu: the plant's tires vary over the scenario's box). Raises :class:`SetupError`
    naming both values."""
    from testbench.plant_cs import model_description

    md = model_description(plant_path)
    choice = uncertainty if uncertainty is not None else scenario.uncertainty_file
    if choice is not None and str(choice) == "scenario":
        return None, []
    warnings: list[str] = []
    if choice is not None:
        try:
            cal = load_calibration(choice)
        except CalibrationError as exc:
            raise SetupError(str(exc)) from None
        other = _other_plant(cal, md, plant_path)
        if other and not any_plant:
            raise SetupError(f"{other} (a calibrated set holds for the plant it was fitted to: "
                             f"calibrate this one, `gcmpc-bench calibrate --plant "
                             f"{plant_path}`; or design on the scenario's box, "
                             "`--uncertainty scenario`)")
        if other:
            warnings.append(f"{other}; used anyway (uncertainty_any_plant): the box only, not "
                            "its steering actuator")
    else:
        cal = bundled_calibration(iface, md.guid or "")
        if cal is None:
            return None, []
    _check_step(cal, scenario.step)
    _check_not_narrower(cal, scenario)
    return cal, warnings


def _other_plant(cal: Calibration, md: Any, plant_path: Path) -> str:
    """What says the file ``cal`` was not fitted to the FMU of ``md`` ("" when it was)."""
    mine = (cal.plant.get("model_name"), cal.plant.get("guid"))
    theirs = (md.modelName, md.guid)
    if mine == theirs:
        return ""
    if mine == (None, None):
        return (f"calibration {cal.source} names no plant ([plant] model_name, guid): it cannot "
                f"be checked against the run's plant {theirs[0]} {theirs[1]} ({plant_path})")
    what = ("model name and GUID / instantiation token" if mine[0] != theirs[0] else
            "GUID / instantiation token (another build or FMI variant of the model)")
    name, guid = (v if v is not None else f"(no [plant] {k})"
                  for k, v in zip(("model_name", "guid"), mine, strict=True))
    return (f"calibration {cal.source} was fitted to the plant {name} {guid}, but the "
            f"run's plant FMU {plant_path} is {theirs[0]} {theirs[1]}: the {what} differ")


def _check_step(cal: Calibration, step: float) -> None:
    """Refuse a file fitted at another step than the run's (or that does not say)."""
    fitted = cal.calibration.get("step_s")
    if isinstance(fitted, bool) or not isinstance(fitted, int | float):
        raise SetupError(f"calibration {cal.source}: no [calibration] step_s (the step the set "
                         f"was fitted at; its additive bounds are per step), so it cannot be "
                         f"checked against the scenario's step {step:g} s")
    if not math.isclose(float(fitted), step, rel_tol=1e-9, abs_tol=1e-12):
        raise SetupError(f"calibration {cal.source}: fitted at [calibration] step_s = "
                         f"{float(fitted):g} s, but the scenario's step {step:g} s: the set's "
                         "one-step residuals and additive bounds hold at its own step only "
                         "(calibrate at this step, `gcmpc-bench calibrate --scenario ...`, or "
                         "design on the scenario's box, `--uncertainty scenario`)")


def _check_not_narrower(cal: Calibration, scenario: Scenario) -> None:
    """Refuse a calibrated box narrower than the scenario's tire box on a half-width: the bench
    samples the plant's tires over the scenario's box, the design would leave them out."""
    b, t = cal.box, scenario.box
    narrow = [f"{k} {getattr(b, a):g} < the scenario's tire box {k} {getattr(t, a):g}"
              for k, a in (("C", "C"), ("mu", "mu"), ("Rmu", "R_mu"))
              if getattr(b, a) < getattr(t, a) - 1e-12]
    if narrow:
        raise SetupError(f"calibration {cal.source}: its box is narrower than the tires the "
                         f"bench drives ({'; '.join(narrow)}): the plant's tire parameters vary "
                         "over the scenario's box, so the design would exclude tires the run "
                         "uses (widen the file's [box], or design on the scenario's box, "
                         "`--uncertainty scenario`)")


def plant_interface_for(plant_path: Path, interface: PlantInterface | None) -> PlantInterface:
    """The interface of the plant FMU at ``plant_path`` (``interface``, else the bundled one of
    its model), checked against its model description."""
    from testbench.plant_cs import model_description

    if not plant_path.exists():
        raise SetupError(f"plant FMU not found: {plant_path}")
    try:
        md = model_description(plant_path)
    except Exception as exc:  # fmpy raises plain Exceptions for a file that is not an FMU
        raise SetupError(f"cannot read the plant FMU {plant_path}: {exc}") from None
    try:
        iface = interface or bundled_interface(md.modelName)
        iface.check(md)
    except InterfaceError as exc:
        raise SetupError(f"{plant_path.name} is not a plant the bench can drive: {exc}"
                         ) from None
    return iface


def build_setup(
    scenario: Scenario,
    plant_path: str | Path,
    controller: str = "gcmpc",
    *,
    seed: int = 0,
    interface: PlantInterface | None = None,
    plant_kind: str = "auto",
    controller_settings: Mapping[str, Any] | None = None,
    tell_friction: bool = True,
    uncertainty: str | Path | None = None,
    uncertainty_any_plant: bool = False,
    realtime: bool = False,
) -> RunSetup:
    """The setup of one run (see the module docstring). ``tell_friction=False``: the controller
    designs for the interface's vehicle even when the friction level differs (a campaign's
    ``friction_to_controller = "never"``; the scenario's ``[tires] friction_known = false``
    too). ``uncertainty``, ``uncertainty_any_plant``: see :func:`resolve_uncertainty` (an
    opted-in file of another plant gives its box only: no actuator settings; recorded in the
    summary's ``setup.uncertainty_any_plant`` and ``setup.warnings``). ``realtime``: the run is
    paced to
    the wall clock; otherwise (lockstep) a model-based controller gets no compute budget unless
    the settings give one (``deadline``): simulated time waits for it, and a CPU-time budget
    would only make the result depend on the host's load (its iteration limits still bound
    every step). Raises :class:`SetupError`."""
    path = Path(plant_path)
    iface = plant_interface_for(path, interface)
    settings = dict(controller_settings or {})
    if not realtime and "deadline" not in settings and _models_vehicle(controller):
        settings["deadline"] = None
    owned = sorted(set(settings) & set(OWNED_SETTINGS))
    if owned:
        raise SetupError(f"controller setting(s) {owned} belong to the run setup: the vehicle "
                         "comes from the plant interface's [vehicle], the box from the "
                         "scenario's [tires], the period from its step")
    try:
        nominal = iface.vehicle_params()
    except ValueError as exc:
        raise SetupError(f"plant interface {iface.source} [vehicle]: {exc}") from None
    vehicle = nominal
    roles: dict[str, float] = {"vx0": scenario.vx0, "vy0": scenario.vy0, "r0": scenario.r0}
    if scenario.friction != 1.0:
        if "mu" not in iface.parameters:
            raise SetupError(f"friction level {scenario.friction:g}: the plant interface "
                             f"{iface.source} binds no 'mu' parameter role, so the friction "
                             "cannot reach the plant")
        vehicle = replace(nominal, mu=nominal.mu * scenario.friction)
    if "mu" in iface.parameters:  # on every run: the plant's friction is the run's
        roles["mu"] = vehicle.mu
    for role in ("vx0", "vy0", "r0"):
        if role not in iface.parameters and roles[role] != 0.0:
            raise SetupError(f"initial {role} = {roles[role]:g}: the plant interface "
                             f"{iface.source} binds no {role!r} parameter role")
    from testbench.plant_cs import model_description

    md = model_description(path)
    _check_plant_table(scenario, iface, md, vehicle)
    try:
        vehicle_check = iface.check_vehicle(md, nominal, scenario.plant_parameters)
    except InterfaceError as exc:
        raise SetupError(str(exc)) from None
    cal, warnings = resolve_uncertainty(scenario, iface, path, uncertainty,
                                        any_plant=uncertainty_any_plant)
    borrowed = bool(warnings)  # another plant's file, opted in: its box only
    if cal is not None and cal.actuator is not None and _models_vehicle(controller) \
            and "actuator_tau" not in settings and not borrowed:  # the calibrated actuator
        settings["actuator_tau"] = cal.actuator.tau
        settings["actuator_rate_max"] = cal.actuator.rate_max
    tell = tell_friction and scenario.friction_known
    return RunSetup(scenario=scenario, seed=int(seed), plant_path=path, plant_kind=plant_kind,
                    interface=iface, vehicle=vehicle, controller=str(controller),
                    controller_settings=settings,
                    controller_vehicle=None if tell else nominal,
                    plant_roles=roles, uncertainty=cal,
                    uncertainty_any_plant=bool(uncertainty_any_plant and cal is not None),
                    vehicle_check=vehicle_check, warnings=tuple(warnings))


# what to use instead of a [plant] value for a parameter role's FMU variable
_ROLE_INSTEAD = {"mu": "[tires] friction (a multiple of the interface's [vehicle] mu)",
                 "vx0": "[initial] vx", "vy0": "[initial] vy", "r0": "[initial] r"}


def _check_plant_table(scenario: Scenario, iface: PlantInterface, md: Any,
                       vehicle: VehicleParams) -> None:
    """Refuse a scenario ``[plant]`` value that would change the plant behind the run setup:
    the FMU variable of a parameter role of the interface (whether this run sets it or not),
    or a vehicle parameter (:meth:`PlantInterface.vehicle_bindings`) at another value than the
    run's vehicle, which the controller and the bench's limits use (the value is in the FMU's
    unit: compared in SI, :func:`~testbench.plant_interface.vehicle_unit`)."""
    roles = {b.name: r for r, b in iface.parameters.items()}
    fields = {name: key for key, name in iface.vehicle_bindings(md).items()}
    problems = []
    for name, value in scenario.plant_parameters.items():
        if name in roles:
            r = roles[name]
            problems.append(f"[plant] {name} = {value:g} is the FMU variable of the plant "
                            f"interface's parameter role {r!r}, which the run setup sets: use "
                            f"{_ROLE_INSTEAD.get(r, 'the scenario')} instead")
        elif name in fields:
            key = fields[name]
            mine = float(getattr(vehicle, key))
            conv = vehicle_unit(md, key, name)  # the [plant] value is in the FMU's unit
            if conv.problem is not None:
                problems.append(f"[plant] {name} = {value:g}: {conv.problem}")
            elif not math.isclose(conv.to_si(float(value)), mine, rel_tol=1e-9, abs_tol=1e-12):
                problems.append(
                    f"[plant] {name} = {conv.show(float(value))} sets the plant's vehicle "
                    f"parameter {key}, which the controller and the bench's limits take from the "
                    f"plant interface's [vehicle] ({key} = {mine:g} [{conv.si}], {iface.source}):"
                    f" for another car give the interface's [vehicle] the same car in SI, {key} "
                    f"= {conv.to_si(float(value))!r}")
    if problems:
        raise SetupError(f"scenario {scenario.source}: "
                         + ("; ".join(problems) if len(problems) == 1 else
                            f"{len(problems)} [plant] values refused:\n  - "
                            + "\n  - ".join(problems)))


def make_controller_for(setup: RunSetup) -> Any:
    """The setup's controller, designed for its vehicle, box and step."""
    try:
        ctrl = make_controller(setup.controller, vehicle=setup.design_vehicle, box=setup.box,
                               Ts=setup.step, **setup.controller_settings)
    except (ValueError, TypeError) as exc:
        raise SetupError(f"controller {setup.controller!r}: {exc}{_box_context(setup)}"
                         ) from None
    check_period(f"controller {setup.controller!r}", controller_period(ctrl), setup.step)
    _check_additive(setup, ctrl)
    return ctrl


def _check_additive(setup: RunSetup, ctrl: Any) -> None:
    """Refuse a design whose additive channel leaves no feasible point in every cell (the
    controller would run on its slack only, overriding the driver): the error names the row
    and by how much (:mod:`testbench.calibrate.design_report`)."""
    if not setup.box.has_additive:
        return
    from testbench.calibrate.design_report import additive_message, infeasible_cells

    rep = infeasible_cells(ctrl)
    add = None if rep is None else rep.get("additive")
    if add and add["cells_empty"] == add["cells_with_additive"]:
        cal = setup.uncertainty
        src, why = "the box", ""
        if cal is not None:
            src = cal.source
            w = cal.additive_fit.get("equivalent_front_N")
            why = (f"; the calibration's residual beyond the tire box: front axle "
                   f"{cal.additive_N[1]:g} N, rear axle {cal.additive_N[0]:g} N"
                   + (f" (the additive bound: {w:g} N of front force)" if w else ""))
        raise SetupError(f"controller {setup.controller!r}: the uncertainty set of {src} is too "
                         f"large for a design with a feasible envelope: "
                         f"{additive_message(add, setup.box.additive)}{why}")


def _box_context(setup: RunSetup) -> str:
    """What the calibrated set asks of each axle, for an error of a design on it."""
    cal = setup.uncertainty
    if cal is None:
        return ""
    from gcmpc_fmu.uncertain_tire import axle_envelopes

    b, sb = cal.box, setup.scenario.box
    try:
        front, rear = axle_envelopes(setup.design_vehicle, b)
        f0, r0 = axle_envelopes(setup.design_vehicle, sb)
    except ValueError as exc:
        from gcmpc_fmu.schedule import DesignSpec
        from testbench.calibrate.fit import admissible

        why = [w for w in admissible(DesignSpec(params=setup.design_vehicle), b) if "> 1" in w]
        return f" (calibrated box of {cal.source}: {'; '.join(why) if why else exc})"
    return (f" (on the calibrated box of {cal.source}: C {b.C:g} vs the scenario's {sb.C:g}, "
            f"mu {b.mu:g} vs {sb.mu:g}, Rmu {b.R_mu:g} vs {sb.R_mu:g}; front channel e_b "
            f"{front.e_b:.3f} vs {f0.e_b:.3f} ({front.e_b / f0.e_b:.2f} x), rear robust peak "
            f"slip {math.degrees(rear.alpha_peak_robust):.2f} deg vs "
            f"{math.degrees(r0.alpha_peak_robust):.2f} deg)")


def _models_vehicle(controller: str) -> bool:
    """A registered model-based controller (its settings are the DAS's); False for an unknown
    name, which :func:`make_controller_for` refuses with the list of names."""
    try:
        return controller_takes_vehicle(controller)
    except ValueError:
        return False


def controller_period(ctrl: Any) -> float | None:
    """A controller's own control period [s] (its ``period``); None for a controller without
    one (the pass-through)."""
    v = ctrl.period
    return None if v is None else float(v)


def check_period(part: str, period: float | None, step: float) -> None:
    """Refuse ``part`` when it has a period of its own that is not the run's step."""
    if period is not None and not math.isclose(period, step, rel_tol=1e-9, abs_tol=1e-12):
        raise SetupError(f"{part} runs every {1e3 * period:g} ms but the run's step is "
                         f"{1e3 * step:g} ms")


def bus_cycle_mismatches(step: float) -> list[str]:
    """The periodic frames of the DBC (``can_dbc/sbw.dbc``) exchanged once per control period
    whose declared cycle time is not ``step``: ``["SBW_Handwheel 20 ms", ...]``."""
    from gcmpc_fmu.can.dbc import (
        MSG_CMD,
        MSG_FEEDBACK,
        MSG_HANDWHEEL,
        MSG_MOTION,
        MSG_STATUS,
        load_dbc,
    )

    db = load_dbc()
    out = []
    for name in (MSG_HANDWHEEL, MSG_MOTION, MSG_FEEDBACK, MSG_CMD, MSG_STATUS):
        ms = db.get_message_by_name(name).cycle_time
        if ms is None or not math.isclose(ms * 1e-3, step, rel_tol=1e-9):
            out.append(f"{name} {ms} ms")
    return out
