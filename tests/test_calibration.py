"""Calibration of the controller's uncertainty against a plant FMU (testbench.calibrate) and
runs that design on a calibrated set. Short excitations (seconds); the full calibration is the
command ``gcmpc-bench calibrate`` (docs/calibration.md)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.calibrate import fit as calfit
from testbench.calibrate.calfile import (
    Calibration,
    CalibrationError,
    load_calibration,
    write_calibration,
)
from testbench.calibrate.excitation import ExcitationSettings, make_program
from testbench.calibrate.model import decompose, one_step_models, ratios
from testbench.calibrate.record import Transitions, record
from testbench.calibrate.run import calibrate
from testbench.plant_interface import BUNDLED_INTERFACES, bundled_interface
from testbench.run_setup import SetupError, build_setup
from testbench.scenario import ScenarioError, load_scenario, scenario_from_dict

SHORT = ExcitationSettings(duration=1.5)
SPEEDS = (10.0, 20.0)


@pytest.fixture(scope="module")
def single_track_data(plant_fmus) -> tuple[DesignSpec, Transitions]:
    iface = bundled_interface("SingleTrack")
    p = iface.vehicle_params()
    spec = DesignSpec(params=p)
    with single_blas_thread():
        tr, info = record(plant_fmus["fmi2"], iface,
                          make_program(p, SPEEDS, 0.02, UncertaintyBox(), 0, SHORT), 0.02)
    assert info["model_name"] == "SingleTrack" and info["guid"]
    return spec, tr.select(calfit.operating_range(spec, tr))


def test_closed_form_ratio_is_the_bench_check(single_track_data) -> None:
    """The search's closed-form ratio equals testbench.model_validity's LP on every transition
    (and is inf exactly where the LP says no scaling explains the residual)."""
    spec, tr = single_track_data
    with single_blas_thread():
        models = one_step_models(spec, UncertaintyBox(), tr)
        fast = decompose(models, tr).ratio
        lp = ratios(models, tr)
    assert len(tr) > 100
    fin = np.isfinite(lp)
    assert np.array_equal(fin, np.isfinite(fast))
    np.testing.assert_allclose(fast[fin], lp[fin], rtol=1e-7, atol=1e-9)
    assert np.any(lp[fin] > 1.0) and np.any(lp[fin] < 1.0)  # both sides occur


def test_fitted_set_contains_every_training_transition_and_is_minimal(single_track_data):
    spec, tr = single_track_data
    floor = UncertaintyBox()
    with single_blas_thread():
        best, q_max = calfit.fit(spec, tr, floor)
        fitted, w, direction = calfit.fit_additive(spec, best.box, tr)
        cov = calfit.coverage(spec, fitted, tr)
        # the additive bound is the smallest on its direction: 1 % less leaves a transition out
        less = replace(fitted, add_vy=0.99 * fitted.add_vy, add_r=0.99 * fitted.add_r)
        cov_less = calfit.coverage(spec, less, tr)
        for k in calfit.ORDER:  # one resolution step smaller in any coordinate loses coverage
            v = getattr(best.box, k)
            if v - calfit.RESOLUTION >= getattr(floor, k) - 1e-9:
                smaller = replace(best.box, **{k: round(v - calfit.RESOLUTION, 6)})
                assert calfit.evaluate(spec, smaller, tr).coverage < q_max - 0.005, k
    assert all(getattr(best.box, k) >= getattr(floor, k) - 1e-12 for k in calfit.ORDER)
    assert best.coverage >= q_max - 0.005
    # the box with its additive channel contains all of them, by the bench's check
    assert w > 0 and fitted.add_vy == pytest.approx(w * direction[0])
    assert cov["box_and_additive_inside"] == cov["transitions"] == len(tr)
    assert cov["box_and_additive_max_ratio"] <= 1.0 + 1e-6
    assert cov["box_inside"] < len(tr) and cov_less["box_and_additive_inside"] < len(tr)


def test_calibrate_writes_a_file_that_a_run_designs_on(plant_fmus, tmp_path) -> None:
    iface = bundled_interface("SingleTrack")
    cal = calibrate(plant_fmus["fmi2"], iface, UncertaintyBox(), 0.02, settings=SHORT,
                    speeds=(15.0,))
    assert cal.plant["model_name"] == "SingleTrack" and cal.plant["guid"].startswith("{")
    held = cal.coverage["held_out"]
    assert held["transitions"] > 0 and 0.0 <= held["box_and_additive_fraction"] <= 1.0
    path = tmp_path / "st.calibration.toml"
    write_calibration(cal, path, "test")
    back = load_calibration(path)
    assert back.box == cal.box and back.additive_N == cal.additive_N
    assert back.plant["guid"] == cal.plant["guid"]
    sc = load_scenario("step_steer")
    setup = build_setup(sc, plant_fmus["fmi2"], "none", uncertainty=path)
    assert setup.box == cal.box and setup.tire_box == sc.box
    assert setup.as_dict()["uncertainty_file"] == str(path)
    assert build_setup(sc, plant_fmus["fmi2"], "none", uncertainty="scenario").box == sc.box


def test_bundled_calibration_is_used_with_its_plant_only(plant_fmus, twotrack_fmus) -> None:
    sc = load_scenario("slalom")
    tt = build_setup(sc, twotrack_fmus["fmi2"], "none")
    shipped = load_calibration(BUNDLED_INTERFACES / "TwoTrack.calibration.toml")
    assert tt.uncertainty is not None and tt.box == shipped.box
    assert build_setup(sc, twotrack_fmus["fmi2"], "none", uncertainty="scenario").uncertainty \
        is None
    assert build_setup(sc, plant_fmus["fmi2"], "none").uncertainty is None  # no file for it


def test_bad_calibration_files_are_refused(tmp_path, plant_fmus) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[box]\nC = 0.2\nmu = 1.5\nRmu = 0.1\n")
    with pytest.raises(CalibrationError, match="mu"):
        load_calibration(bad)
    with pytest.raises(SetupError, match="not found"):
        build_setup(load_scenario("slalom"), plant_fmus["fmi2"], "none",
                    uncertainty=tmp_path / "missing.toml")
    assert "by 0.04" in " ".join(calfit.admissible(DesignSpec(), UncertaintyBox(R_mu=0.3)))
    # the force excess is a finite magnitude [N]: NaN, inf and negative values are refused
    for key, value in (("rear_N", "nan"), ("front_N", "-1.0"), ("rear_N", "inf"),
                       ("front_N", '"670"')):
        bad.write_text(f"[box]\nC = 0.2\nmu = 0.1\nRmu = 0.1\n[additive]\n{key} = {value}\n")
        with pytest.raises(CalibrationError, match=rf"\[additive\]\.{key}: expected a finite"):
            load_calibration(bad)
    # a section that is not a table, a file that cannot be read: errors, not tracebacks
    for name in ("additive", "actuator", "plant"):
        bad.write_text(f"{name} = 3\n[box]\nC = 0.2\nmu = 0.1\nRmu = 0.1\n")
        with pytest.raises(CalibrationError, match=rf"\[{name}\] must be a table, got 3"):
            load_calibration(bad)
    with pytest.raises(CalibrationError, match="cannot be read"):
        load_calibration(tmp_path)  # a folder
    bad.write_bytes(b"\xff\xfe[box]\n")
    with pytest.raises(CalibrationError, match=r"cannot be read|not valid TOML"):
        load_calibration(bad)
    # a run on a set whose envelopes do not exist is refused, saying by how much (the file is
    # this plant's, at the scenario's step: a hand-written box)
    from testbench.plant_cs import model_description

    md = model_description(plant_fmus["fmi2"])
    too_wide = tmp_path / "wide.toml"
    too_wide.write_text(f'[plant]\nmodel_name = "{md.modelName}"\nguid = "{md.guid}"\n'
                        "[box]\nC = 0.2\nmu = 0.1\nRmu = 0.3\n[calibration]\nstep_s = 0.02\n")
    setup = build_setup(load_scenario("slalom"), plant_fmus["fmi2"], "gcmpc",
                        uncertainty=too_wide)
    from testbench.run_setup import make_controller_for

    with pytest.raises(SetupError, match=r"rear R_mu 0.8 x \(1 \+ 0.3\) = 1.04 > 1 \(by 0.04\)"):
        make_controller_for(setup)


def test_twotrack_calibration_too_large_is_refused_saying_where(twotrack_fmus) -> None:
    """The shipped TwoTrack set (the actuator compensated, its additive channel in the box) has
    feasible envelopes; the additive channel the actuator's lag needed without the compensation
    (0.0904 m/s, 0.0669 rad/s per step: 9 x the shipped one) leaves none: the run is refused,
    naming the rows and by how much (two schedule cells here, for speed)."""
    from testbench.calibrate.design_report import infeasible_cells
    from testbench.run_setup import make_controller_for

    shipped = load_calibration(BUNDLED_INTERFACES / "TwoTrack.calibration.toml")
    assert shipped.box.has_additive and shipped.additive_fit["in_box"]
    assert shipped.actuator is not None
    setup = build_setup(load_scenario("slalom"), twotrack_fmus["fmi2"], "gcmpc",
                        controller_settings={"vx_grid": (10.0, 20.0),
                                             "alpha_grid_deg": (0.0,)})
    assert setup.uncertainty is not None and setup.uncertainty.source == shipped.source
    assert setup.controller_settings["actuator_tau"] == shipped.actuator.tau
    b = setup.box
    rep = infeasible_cells(make_controller_for(setup))["additive"]
    assert rep["cells_empty"] < rep["cells_with_additive"]
    big = replace(setup, uncertainty=replace(shipped, box=replace(
        b, add_vy=9.0 * b.add_vy, add_r=9.0 * b.add_r)))
    with pytest.raises(SetupError, match=r"too large .* takes \d+\.\d+ x the (alpha_r|r)[+-] "
                                         r"bound.*front axle"):
        make_controller_for(big)


def test_gcmpc_on_twotrack_compensating_its_actuator_stays_in_the_prediction_set(
        twotrack_fmus, tmp_path) -> None:
    """The four-wheel plant at a held 20 m/s under the slalom's driver (6 s), the GCMPC designed
    on the shipped calibration (box and additive channel; speeds 19.5-20.5 m/s so that the
    model's speed is within 2.5 % of the measured one, as the refined schedule): with the
    calibrated actuator compensated, no step outside the one-step prediction set and the robust
    yaw-rate bound held; the same set without the compensation has steps outside (the lag).
    The run's own transitions (the step-average angle from the plant's angle output) are inside
    the set with the bench's LP."""
    from testbench.calibrate.check import run_actuator, transitions_from_run
    from tests._bench_helpers import run_bench

    sc = load_scenario("slalom").with_overrides(duration=6.0, vx0=20.0, ax=0.0)
    grid = {"vx_grid": (19.5, 20.0, 20.5), "alpha_grid_deg": (-2.0, -1.0, 0.0, 1.0, 2.0)}
    res = run_bench(sc, tmp_path / "comp", twotrack_fmus["fmi2"], controller_settings=grid)
    off = run_bench(sc, tmp_path / "off", twotrack_fmus["fmi2"],
                    controller_settings={**grid, "actuator_tau": None})
    assert res.ok and off.ok, (res.summary.get("error"), off.summary.get("error"))
    assert res.summary["uncertainty_file"].endswith("TwoTrack.calibration.toml")
    mv, mv_off = res.summary["model_validity"], off.summary["model_validity"]
    print(f"steps outside: compensated {mv['steps_outside']} of {mv['steps']} (max ratio "
          f"{mv['max_ratio']:.3f}), not compensated {mv_off['steps_outside']} (max ratio "
          f"{mv_off['max_ratio']:.3f})")
    assert mv["steps"] == 299 and mv["steps_outside"] == 0
    assert mv_off["steps_outside"] > 10
    assert res.summary["max_abs_r_over_r_max"]["robust"] <= 1.0
    shipped = load_calibration(res.summary["uncertainty_file"])
    tr, summary = transitions_from_run(res.out_dir)
    act = run_actuator(summary)
    assert act == shipped.actuator
    spec = replace(DesignSpec(params=bundled_interface("TwoTrack").vehicle_params()),
                   box=shipped.box)
    with single_blas_thread():
        tr = tr.with_actuator(act, spec.Ts)
        tr = tr.select(calfit.operating_range(replace(spec, box=UncertaintyBox()), tr))
        cov = calfit.coverage(spec, shipped.box, tr)
    assert cov["transitions"] > 250
    assert cov["box_and_additive_inside"] == cov["transitions"], cov


def test_scenario_friction_options() -> None:
    base = {"scenario": {"duration": 2.0}, "initial": {"vx": 10.0}}
    sc = scenario_from_dict({**base, "tires": {
        "friction_known": False,
        "friction_patch": [{"start_s": 0.5, "end_s": 1.0, "scale": 0.6}]}})
    assert not sc.friction_known
    tv = sc.tires(0)
    inside, outside = tv.scales(0.7), tv.scales(1.2)
    base_tv = scenario_from_dict({**base, "tires": {}}).tires(0)
    assert math.isclose(inside["mu_f_scale"], 0.6 * base_tv.scales(0.7)["mu_f_scale"])
    assert outside == base_tv.scales(1.2)
    with pytest.raises(ScenarioError, match="friction_patch"):
        scenario_from_dict({**base, "tires": {"friction_patch": [
            {"start_s": 1.0, "end_s": 0.5, "scale": 0.6}]}})
    with pytest.raises(ScenarioError, match="friction_known"):
        scenario_from_dict({**base, "tires": {"friction_known": "no"}})
    wet = load_scenario("slalom_wet_patch")
    assert wet.friction_patches == ((8.5, 11.5, 0.6),) and not wet.friction_known


def test_friction_unknown_designs_for_the_nominal_vehicle(plant_fmus) -> None:
    sc = load_scenario("slalom").with_overrides(friction=0.6)
    told = build_setup(sc, plant_fmus["fmi2"], "none")
    untold = build_setup(sc.with_overrides(friction_known=False), plant_fmus["fmi2"], "none")
    assert math.isclose(told.design_vehicle.mu, 0.6 * untold.design_vehicle.mu)
    assert untold.vehicle.mu == told.vehicle.mu  # the plant gets the friction either way
    assert not untold.as_dict()["friction_known"]


def test_calibration_round_trip_keeps_nested_tables(tmp_path) -> None:
    cal = Calibration(box=UncertaintyBox(C=0.3), plant={"model_name": "X", "guid": "{g}"},
                      additive_N=(1.5, 2.5), coverage={"train": {"transitions": 3}},
                      calibration={"seeds": [0, 1], "ratio": math.inf})
    p = tmp_path / "c.toml"
    write_calibration(cal, p)
    back = load_calibration(p)
    assert back.coverage["train"]["transitions"] == 3 and back.calibration["seeds"] == [0, 1]
    assert back.box.C == 0.3 and back.additive_N == (1.5, 2.5)
