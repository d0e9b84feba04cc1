"""One run's shared values, decided once before it starts: :class:`RunSetup`.

:func:`build_setup` takes the scenario, the plant FMU (and its interface: given, or the bundled
one of the FMU's model) and the controller choice, and fixes

- the step ``h`` [s] (the scenario's): the master's communication step, the controller's design
  period, the ECU's cycle and the rack node's cycle;
- the nominal vehicle: the interface's ``[vehicle]`` table (Table II for what it leaves out)
  with the run's friction level applied to ``mu``; it sets the bench's limits, the driver's
  intended motion and the handwheel / road-wheel ratio, and the controller designs for it (for
  a withheld friction level, for the interface's vehicle without it);
- the uncertainty box: the controller's design and the bench's robust limits use the
  calibrated box of the uncertainty file when there is one (``--uncertainty FILE``, the
  scenario's ``[tires] uncertainty``, or the plant's bundled
  ``testbench/interfaces/<model>.calibration.toml`` when its GUID matches the FMU's;
  ``docs/calibration.md``), else the scenario's; the tire sampling always uses the scenario's
  box (the plant's spread); a calibration file's identified steering actuator goes to a
  model-based controller's settings (``actuator_tau``, ``actuator_rate_max``; unless the
  settings name ``actuator_tau``);
- the plant parameters by interface role (SI): the initial state ``vx0, vy0, r0`` and, for a
  friction level other than 1, ``mu``;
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
            "tire_box": {"C": self.tire_box.C, "mu": self.tire_box.mu,
                         "Rmu": self.tire_box.R_mu},
            "friction_known": self.controller_vehicle is None,
            "controller": {"name": self.controller,
                           "settings": {k: _jsonable(v) for k, v in
                                        self.controller_settings.items()}},
            "plant": {"kind": self.plant_kind,
                      "interface": self.interface.source,
                      "roles": dict(self.plant_roles),
                      "by_name": dict(self.scenario.plant_parameters)},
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
                        uncertainty: str | Path | None) -> Calibration | None:
    """The calibrated set of a run: ``uncertainty`` (a file, or ``"scenario"`` for the
    scenario's box), else the scenario's ``[tires] uncertainty`` file, else the plant's bundled
    calibration (GUID matched), else None (the scenario's box)."""
    choice = uncertainty if uncertainty is not None else scenario.uncertainty_file
    if choice is not None and str(choice) == "scenario":
        return None
    if choice is not None:
        try:
            return load_calibration(choice)
        except CalibrationError as exc:
            raise SetupError(str(exc)) from None
    from testbench.plant_cs import model_description

    md = model_description(plant_path)
    return bundled_calibration(iface, md.guid or "")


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
    realtime: bool = False,
) -> RunSetup:
    """The setup of one run (see the module docstring). ``tell_friction=False``: the controller
    designs for the interface's vehicle even when the friction level differs (a campaign's
    ``friction_to_controller = "never"``; the scenario's ``[tires] friction_known = false``
    too). ``uncertainty``: see :func:`resolve_uncertainty`. ``realtime``: the run is paced to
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
        roles["mu"] = vehicle.mu
    for role in ("vx0", "vy0", "r0"):
        if role not in iface.parameters and roles[role] != 0.0:
            raise SetupError(f"initial {role} = {roles[role]:g}: the plant interface "
                             f"{iface.source} binds no {role!r} parameter role")
    by_name = {iface.parameters[r].name for r in roles if r in iface.parameters}
    clash = sorted(by_name & set(scenario.plant_parameters))
    if clash:
        raise SetupError(f"scenario [plant] sets {clash}, which the run setup sets by role "
                         "(initial state, friction): remove them from [plant]")
    cal = resolve_uncertainty(scenario, iface, path, uncertainty)
    if cal is not None and cal.actuator is not None and _models_vehicle(controller) \
            and "actuator_tau" not in settings:  # the calibrated steering actuator
        settings["actuator_tau"] = cal.actuator.tau
        settings["actuator_rate_max"] = cal.actuator.rate_max
    tell = tell_friction and scenario.friction_known
    return RunSetup(scenario=scenario, seed=int(seed), plant_path=path, plant_kind=plant_kind,
                    interface=iface, vehicle=vehicle, controller=str(controller),
                    controller_settings=settings,
                    controller_vehicle=None if tell else nominal,
                    plant_roles=roles, uncertainty=cal)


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
