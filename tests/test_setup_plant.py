"""What a run accepts about its plant (the run setup, ``testbench/run_setup.py``):

- a scenario's ``[plant]`` table cannot change the friction, the initial state or a vehicle
  parameter behind the run setup's back (the controller and the bench's limits would keep the
  interface's vehicle): refused, naming the key and what to use instead;
- the interface's ``[vehicle]`` is compared with the FMU's own parameter start values (after
  ``[plant]``); a mismatch is refused naming the field and both values, unless the interface
  declares the field deliberately different (``[vehicle_declared_only]``);
- an explicitly given calibration file must be the plant's (model name, GUID) and the scenario's
  step; a calibrated box narrower than the scenario's tire box is refused; the bundled
  interfaces and calibration stay accepted.
"""

from __future__ import annotations

import copy
import math
import re

import pytest
from fmpy.model_description import BaseUnit, DisplayUnit, Unit

from testbench import plant_cs
from testbench.calibrate.calfile import load_calibration
from testbench.plant_cs import model_description
from testbench.plant_interface import BUNDLED_INTERFACES, InterfaceError, PlantInterface
from testbench.run_setup import SetupError, build_setup
from testbench.scenario import load_scenario

TT_CAL = BUNDLED_INTERFACES / "TwoTrack.calibration.toml"


@pytest.fixture(scope="module")
def slalom():
    return load_scenario("slalom")


def _iface(tmp_path, text, name="v.toml"):
    (tmp_path / name).write_text(text)
    return PlantInterface.load(tmp_path / name)


def _single_track_text():
    return (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()


# --- F1: [plant] keys ----------------------------------------------------------------------

@pytest.mark.parametrize("key, value, hint", [
    ("mu", 0.5, r"\[tires\] friction"),  # the friction role, unbound at friction 1 before
    ("vx0", 12.0, r"\[initial\] vx"),
    ("r0", 0.1, r"\[initial\] r"),
])
def test_plant_table_cannot_set_a_parameter_role(plant_fmus, slalom, key, value, hint):
    sc = slalom.with_overrides(plant_parameters={key: value})
    with pytest.raises(SetupError, match=rf"\[plant\] {key} .*{hint}"):
        build_setup(sc, plant_fmus["fmi2"], "none")


@pytest.mark.parametrize("key, value", [("m", 1600.0), ("Cf", 80000.0), ("b", 1.2),
                                        ("Rmu_r", 0.7), ("g", 9.80665)])
def test_plant_table_cannot_change_a_vehicle_parameter(plant_fmus, slalom, key, value):
    sc = slalom.with_overrides(plant_parameters={key: value})
    with pytest.raises(SetupError) as err:
        build_setup(sc, plant_fmus["fmi2"], "none")
    msg = str(err.value)
    assert f"[plant] {key} = {value:g}" in msg and "[vehicle]" in msg, msg


def test_plant_table_may_restate_the_run_vehicle(plant_fmus, slalom, tmp_path):
    """The same value as the run's vehicle is accepted (the plant is the car the bench
    assumes); another car is the interface's [vehicle] and the same [plant] values."""
    ok = build_setup(slalom.with_overrides(plant_parameters={"m": 1231.0, "h_int": 0.0005}),
                     plant_fmus["fmi2"], "none")
    assert ok.vehicle.m == 1231.0
    iface = _iface(tmp_path, _single_track_text().replace("m = 1231.0", "m = 1600.0"))
    heavy = build_setup(slalom.with_overrides(plant_parameters={"m": 1600.0}),
                        plant_fmus["fmi2"], "none", interface=iface)
    assert heavy.vehicle.m == 1600.0
    assert heavy.as_dict()["plant"]["vehicle_check"]["checked"]["m"] == "m"


def test_friction_role_is_sent_on_every_run(plant_fmus, slalom, tmp_path):
    """The run's friction reaches the FMU on every run, friction level 1 included."""
    st = build_setup(slalom, plant_fmus["fmi2"], "none")
    assert st.plant_roles["mu"] == 1.0
    iface = _iface(tmp_path, _single_track_text().replace("mu = 1.0\n", "mu = 0.8\n"))
    wet = build_setup(slalom.with_overrides(friction=0.5), plant_fmus["fmi2"], "none",
                      interface=iface)
    assert wet.plant_roles["mu"] == pytest.approx(0.4) and wet.vehicle.mu == wet.plant_roles["mu"]


# --- F2: [vehicle] against the FMU's start values ----------------------------------------

def test_vehicle_table_of_another_car_is_refused(plant_fmus, slalom, tmp_path):
    text = _single_track_text()
    for old, new in (("m = 1231.0", "m = 1800.0"), ("a = 1.07", "a = 1.40"),
                     ("b = 1.40", "b = 1.07"), ("Cr = 130000.0", "Cr = 100000.0")):
        text = text.replace(old, new, 1)
    iface = _iface(tmp_path, text)
    with pytest.raises(SetupError) as err:
        build_setup(slalom, plant_fmus["fmi2"], "none", interface=iface)
    msg = str(err.value)
    for field, mine, fmu in (("m", "1800", "1231"), ("a", "1.4", "1.07"), ("b", "1.07", "1.4"),
                             ("Cr", "100000", "130000")):
        assert re.search(rf"\b{field}: \[vehicle\] {mine} .* FMU parameter '{field}' = {fmu}\b",
                         msg), (field, msg)
    assert "[vehicle_declared_only]" in msg  # says how to declare a deliberate difference


def test_vehicle_mismatch_can_be_declared_and_is_recorded(plant_fmus, slalom, tmp_path):
    text = _single_track_text().replace("m = 1231.0", "m = 1500.0") + (
        '\n[vehicle_declared_only]\nm = "the controller designs for a loaded car"\n')
    setup = build_setup(slalom, plant_fmus["fmi2"], "none", interface=_iface(tmp_path, text))
    check = setup.as_dict()["plant"]["vehicle_check"]
    assert setup.vehicle.m == 1500.0 and "m" not in check["checked"]
    assert check["declared_only"] == {"m": "the controller designs for a loaded car"}
    assert check["sent"] == {"mu": "mu"} and check["checked"]["Cf"] == "Cf"


def test_vehicle_name_map(plant_fmus, slalom, tmp_path):
    """``[vehicle_parameters]`` names the FMU parameter of a field: a name the FMU does not
    have is an interface error; a map to another parameter compares with that one."""
    text = _single_track_text() + '\n[vehicle_parameters]\nm = "mass"\n'
    with pytest.raises(SetupError, match=r"\[vehicle_parameters\] m: .*'mass' missing"):
        build_setup(slalom, plant_fmus["fmi2"], "none", interface=_iface(tmp_path, text))
    text = _single_track_text() + '\n[vehicle_parameters]\na = "b"\n'
    with pytest.raises(SetupError, match=r"a: \[vehicle\] 1.07 .* FMU parameter 'b' = 1.4"):
        build_setup(slalom, plant_fmus["fmi2"], "none", interface=_iface(tmp_path, text, "b"))
    with pytest.raises(InterfaceError, match=r"\[vehicle_declared_only\] mass: unknown"):
        PlantInterface.from_dict({"inputs": {"steering": "a", "accel": "b"},
                                  "outputs": {"vx": "vx", "vy": "vy", "r": "r"},
                                  "vehicle_declared_only": {"mass": "x"}})


@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_bundled_interfaces_are_accepted(plant_fmus, twotrack_fmus, me_fmus, slalom, model,
                                         fmi):
    fmu = (plant_fmus if model == "SingleTrack" else twotrack_fmus)[fmi]
    for path in (fmu, me_fmus[model]):
        check = build_setup(slalom, path, "none").as_dict()["plant"]["vehicle_check"]
        assert {"m", "Iz", "a", "b"} <= set(check["checked"]) and check["sent"] == {"mu": "mu"}
        if model == "TwoTrack":  # the single-track model of the four-wheel car, declared
            assert set(check["declared_only"]) == {"Cf", "Cr", "Rmu_f", "Rmu_r"}
        else:
            assert check["declared_only"] == {} and {"Cf", "Cr", "g"} <= set(check["checked"])


# --- F3: an explicit calibration file is the plant's and the step's -----------------------

def test_calibration_of_another_plant_is_refused(plant_fmus, twotrack_fmus, slalom, tmp_path):
    with pytest.raises(SetupError) as err:
        build_setup(slalom, plant_fmus["fmi2"], "gcmpc", uncertainty=TT_CAL)
    msg = str(err.value)
    assert "TwoTrack" in msg and "SingleTrack" in msg
    assert "{5d4fb1a6-e00d-6909-175f-846c10cd816f}" in msg \
        and "{5cc862f5-93d7-9516-4f52-9a6998c0b5c8}" in msg
    # the same through the scenario's [tires] uncertainty
    with pytest.raises(SetupError, match="TwoTrack"):
        build_setup(slalom.with_overrides(uncertainty_file=str(TT_CAL)), plant_fmus["fmi2"],
                    "gcmpc")
    # another build of the same model (the FMI 3 variant: another instantiation token)
    with pytest.raises(SetupError, match=r"GUID / instantiation token \(another build"):
        build_setup(slalom, twotrack_fmus["fmi3"], "gcmpc", uncertainty=TT_CAL)
    # the opt-in: the box only (no actuator of another plant), recorded with a warning
    borrowed = build_setup(slalom, plant_fmus["fmi2"], "gcmpc", uncertainty=TT_CAL,
                           uncertainty_any_plant=True)
    assert borrowed.box == load_calibration(TT_CAL).box
    assert "actuator_tau" not in borrowed.controller_settings
    d = borrowed.as_dict()
    assert d["uncertainty_any_plant"] is True
    assert any("TwoTrack" in w and "SingleTrack" in w for w in d["warnings"])
    # its own plant, explicitly: accepted with the actuator
    own = build_setup(slalom, twotrack_fmus["fmi2"], "gcmpc", uncertainty=TT_CAL)
    assert own.controller_settings["actuator_tau"] == pytest.approx(0.05, rel=1e-5)
    assert own.as_dict()["uncertainty_any_plant"] is False and own.as_dict()["warnings"] == []


def test_calibration_at_another_step_is_refused(twotrack_fmus, slalom, tmp_path):
    fast = slalom.with_overrides(step=0.01)
    with pytest.raises(SetupError, match=r"step_s = 0.02 s.* step 0.01 s"):
        build_setup(fast, twotrack_fmus["fmi2"], "gcmpc", uncertainty=TT_CAL)
    with pytest.raises(SetupError, match=r"step_s = 0.02 s.* step 0.01 s"):  # the opt-in is
        build_setup(fast, twotrack_fmus["fmi2"], "gcmpc", uncertainty=TT_CAL,  # for the plant
                    uncertainty_any_plant=True)
    with pytest.raises(SetupError, match=r"step_s = 0.02 s.* step 0.01 s"):  # the bundled one
        build_setup(fast, twotrack_fmus["fmi2"], "none")
    assert build_setup(fast, twotrack_fmus["fmi2"], "none", uncertainty="scenario"
                       ).uncertainty is None
    nostep = tmp_path / "nostep.toml"
    nostep.write_text(TT_CAL.read_text().replace("step_s = 0.02\n", ""))
    with pytest.raises(SetupError, match=r"\[calibration\] step_s"):
        build_setup(slalom, twotrack_fmus["fmi2"], "gcmpc", uncertainty=nostep)


# --- F5: a calibrated box narrower than the plant's tire spread ---------------------------

def test_calibrated_box_narrower_than_the_tire_box_is_refused(twotrack_fmus, slalom, tmp_path):
    narrow = tmp_path / "narrow.toml"
    narrow.write_text(TT_CAL.read_text().replace("C = 0.5\n", "C = 0.05\n"))
    with pytest.raises(SetupError, match=r"C 0.05 < .*tire box.* C 0.2"):
        build_setup(slalom, twotrack_fmus["fmi2"], "gcmpc", uncertainty=narrow)
    # the bundled file under a scenario whose tires spread wider than it was fitted for
    wide = slalom.with_overrides(box=slalom.box.__class__(C=0.2, mu=0.2, R_mu=0.1))
    with pytest.raises(SetupError, match=r"mu 0.1 < .*tire box.* mu 0.2"):
        build_setup(wide, twotrack_fmus["fmi2"], "none")
    assert build_setup(wide, twotrack_fmus["fmi2"], "none", uncertainty="scenario").box \
        == wide.box


# --- diffrev F3: [vehicle] (SI) against start values in the FMU's own units ---------------

DEG = math.pi / 180.0  # rad per degree: a stiffness in N/deg is the N/rad value times DEG


def _st_description(plant_fmus, **units):
    """A copy of the bundled SingleTrack model description with parameters re-declared:
    ``name=(unit, start)``; ``start`` None keeps the start value (the number, not the car)."""
    md = copy.deepcopy(model_description(plant_fmus["fmi2"]))
    for var in md.modelVariables:
        if var.name in units:
            unit, start = units[var.name]
            var.unit = unit
            if start is not None:
                var.start = repr(float(start))
    return md


def _unit(name, factor=1.0, display=(), **exponents):
    return Unit(name=name, baseUnit=BaseUnit(factor=factor, **exponents),
                displayUnits=[DisplayUnit(name=n, factor=f) for n, f in display])


def _st():
    return PlantInterface.load(BUNDLED_INTERFACES / "SingleTrack.toml")


def test_vehicle_check_converts_the_fmu_unit(plant_fmus):
    """The same car with Cf in N/deg (the reviewer's description, a unit the model description
    does not define: the bench's table), a in the model description's own unit "dm" (not in
    the table: its BaseUnit), b in "in" (a DisplayUnit of a model-description unit) and Cr in
    kN/deg: accepted."""
    iface = _st()
    md = _st_description(plant_fmus, Cf=("N/deg", 100000.0 * DEG), a=("dm", 10.7),
                         b=("in", 1.4 / 0.0254), Cr=("kN/deg", 130.0 * DEG))
    md.unitDefinitions.append(_unit("dm", factor=0.1, m=1))
    md.unitDefinitions.append(_unit("m.", display=[("in", 1 / 0.0254)], m=1))
    check = iface.check_vehicle(md, iface.vehicle_params())
    assert {"Cf", "Cr", "a", "b", "Iz", "m", "g"} <= set(check["checked"])


def test_vehicle_check_compares_in_si_and_names_the_conversion(plant_fmus):
    """Cf's start left at 100000 but declared in N/deg: a car 57 x stiffer than [vehicle]. The
    refusal shows the conversion and remedies in SI, never the FMU's number for [vehicle]."""
    iface = _st()
    md = _st_description(plant_fmus, Cf=("N/deg", None))
    with pytest.raises(InterfaceError) as err:
        iface.check_vehicle(md, iface.vehicle_params())
    msg = str(err.value)
    si = 100000.0 / DEG
    assert (f"Cf: [vehicle] 100000 [N/rad] but FMU parameter 'Cf' = 100000 [N/deg] "
            f"= {si:g} [N/rad]") in msg, msg
    fmu_car = re.search(r"give \[vehicle\] its values in SI: Cf = ([-+.\de]+)", msg)
    assert fmu_car and float(fmu_car[1]) == pytest.approx(si, rel=1e-12), msg
    vehicle_car = re.search(r"\[plant\], in the FMU's units: Cf = ([-+.\de]+) \[N/deg\]", msg)
    assert vehicle_car and float(vehicle_car[1]) == pytest.approx(100000.0 * DEG, rel=1e-12), msg
    assert "give the FMU's values in [vehicle]" not in msg
    # the same through the run setup's [plant]: 1745.33 N/deg is the [vehicle] car
    assert "Cf" in iface.check_vehicle(md, iface.vehicle_params(),
                                       {"Cf": 100000.0 * DEG})["checked"]


@pytest.mark.parametrize("var, unit, defined, why", [
    ("Cf", "lbf/in", None, r"the bench knows no unit 'lbf/in'"),
    ("Iz", "kg", None, r"model description defines 'kg' as kg \(x 1\), not a unit of kg m\^2"),
    ("a", "deg", None, r"'deg' is not a unit of m\b"),
    ("Cf", "N/deg", dict(factor=1 / DEG, kg=1), r"model description defines 'N/deg' as .*kg"),
])
def test_vehicle_check_refuses_a_unit_it_cannot_convert(plant_fmus, var, unit, defined, why):
    iface = _st()
    md = _st_description(plant_fmus, **{var: (unit, None)})
    if defined is not None:
        md.unitDefinitions.append(_unit(unit, **defined))
    with pytest.raises(InterfaceError) as err:
        iface.check_vehicle(md, iface.vehicle_params())
    msg = str(err.value)
    si = {"Cf": "N/rad", "Iz": "kg m^2", "a": "m"}[var]
    assert f"{var}: unit {unit!r} of FMU parameter {var!r} cannot be compared with [vehicle] " \
           f"{var} [{si}]" in msg, msg
    assert re.search(why, msg), msg
    assert "in SI:" not in msg and "give the FMU's values" not in msg, msg


def test_plant_table_value_is_in_the_fmu_unit(plant_fmus, slalom, monkeypatch):
    """A scenario's [plant] value goes to the FMU in the FMU's unit: compared in SI."""
    md = _st_description(plant_fmus, Cf=("N/deg", 100000.0 * DEG))
    monkeypatch.setattr(plant_cs, "model_description", lambda path: md)
    same = slalom.with_overrides(plant_parameters={"Cf": 100000.0 * DEG})
    assert build_setup(same, plant_fmus["fmi2"], "none").vehicle.Cf == 100000.0
    with pytest.raises(SetupError) as err:  # the SI number given in [plant]
        build_setup(slalom.with_overrides(plant_parameters={"Cf": 100000.0}),
                    plant_fmus["fmi2"], "none")
    msg = str(err.value)
    assert (f"[plant] Cf = 100000 [N/deg] = {100000.0 / DEG:g} [N/rad] sets the plant's "
            "vehicle parameter Cf") in msg, msg
    md = _st_description(plant_fmus, Cf=("lbf/in", None))
    with pytest.raises(SetupError, match=r"\[plant\] Cf = 100000: unit 'lbf/in' of FMU "
                                         r"parameter 'Cf' cannot be compared"):
        build_setup(slalom.with_overrides(plant_parameters={"Cf": 100000.0}),
                    plant_fmus["fmi2"], "none")
