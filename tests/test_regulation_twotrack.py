"""FMVSS 126 on the bundled TwoTrack plant (docs/regulation.md, "Results").

What holds on the shipped calibration (``testbench/interfaces/TwoTrack.calibration.toml``: the
tire box, its additive channel and the identified steering actuator, which a model-based
controller compensates): at the largest run of the series (270 deg handwheel) the unassisted car
spins, and the GCMPC keeps it stable and inside its own one-step prediction set. It does not
turn the car by the 1.83 m of S5.2.3; that test is a strict xfail, so the day it passes it
fails and the Results must be re-measured. The last test checks the cause the Results name:
with the same file and only the tire box narrowed to the scenario's (Table II) box, so the
additive channel and the compensation stay, the same run turns the car by >= 1.83 m.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from testbench.calibrate.calfile import dumps, load_calibration
from testbench.plant_interface import BUNDLED_INTERFACES
from testbench.regulation.criteria import SineWithDwellLimits, amplitude_series
from testbench.regulation.procedures import (
    SWD_SCENARIO,
    Controllers,
    PlantUnderTest,
    measure_reference_angle,
    sine_with_dwell_run,
)
from testbench.run_setup import RunSetup, build_setup
from testbench.scenario import Scenario, load_scenario

LIMITS = SineWithDwellLimits()
SHIPPED = BUNDLED_INTERFACES / "TwoTrack.calibration.toml"

pytestmark = pytest.mark.slow


class _OnFile(Controllers):
    """The suite's controllers on a given calibration file (``build_setup(uncertainty=)``)."""

    def __init__(self, uncertainty: Path) -> None:
        super().__init__()
        self.uncertainty = uncertainty

    def setup(self, put: PlantUnderTest, sc: Scenario, name: str) -> RunSetup:
        return build_setup(sc, put.fmu, name, interface=put.interface,
                           controller_settings=self.config.get(name, {}),
                           uncertainty=self.uncertainty)


@pytest.fixture(scope="module")
def two_track(twotrack_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
              ) -> dict[str, Any]:
    put = PlantUnderTest.load(twotrack_fmus["fmi2"])
    ctl = Controllers()
    out = tmp_path_factory.mktemp("twotrack")
    A = measure_reference_angle(put, out / "sis", ctl).A_deg
    # the series' largest run (S7.9.3: max(6.5 A, 270 deg), capped at 300 deg)
    return {"put": put, "ctl": ctl, "A": A, "amp": max(amplitude_series(A)), "out": out}


def _run(tt: dict[str, Any], controller: str, tag: str, ctl: Controllers | None = None
         ) -> tuple[dict[str, Any], dict[str, Any]]:
    out = tt["out"] / tag
    block = sine_with_dwell_run(tt["put"], ctl or tt["ctl"], controller, tt["A"], tt["amp"],
                                "left", out)
    return block, json.loads((out / "summary.json").read_text())


def test_the_bundled_twotrack_runs_on_its_shipped_calibration(two_track) -> None:  # type: ignore
    put, ctl = two_track["put"], two_track["ctl"]
    setup = ctl.setup(put, load_scenario(SWD_SCENARIO), "gcmpc")
    assert setup.uncertainty is not None and Path(setup.uncertainty.source) == SHIPPED
    assert setup.uncertainty.actuator is not None  # compensated by the model-based controllers
    assert setup.controller_settings["actuator_tau"] == setup.uncertainty.actuator.tau
    assert two_track["amp"] >= 6.5 * two_track["A"]


def test_unassisted_twotrack_spins_and_the_gcmpc_keeps_it_stable(two_track) -> None:  # type: ignore
    n, _ = _run(two_track, "none", "none-largest")
    assert n["counts"] and not n["pass"]
    assert n["yaw_ratio_1s"] > LIMITS.yaw_ratio_1s, n  # S5.2.1 broken: the car keeps yawing
    g, summary = _run(two_track, "gcmpc", "gcmpc-largest")
    assert summary["completed"] and g["counts"], g
    assert g["yaw_ratio_1s"] <= LIMITS.yaw_ratio_1s, g  # S5.2.1
    assert g["yaw_ratio_1_75s"] <= LIMITS.yaw_ratio_1_75s, g  # S5.2.2
    # the run stays inside the controller's own prediction set: the set it designs on holds
    assert summary["model_validity"]["steps_outside"] == 0, summary["model_validity"]


@pytest.mark.xfail(strict=True, reason="docs/regulation.md Results: on the shipped TwoTrack "
                   "calibration (tire box C 0.50 / R_mu 0.17 + additive channel, actuator "
                   "compensated) the GCMPC turns the car by about 1 m at 1.07 s after BOS, "
                   "against the 1.83 m of S5.2.3; re-measure the Results when this passes")
def test_gcmpc_meets_the_responsiveness_criterion_on_twotrack(two_track) -> None:  # type: ignore
    g, _ = _run(two_track, "gcmpc", "gcmpc-largest-s523")
    assert g["lateral_displacement_m"] >= g["displacement_required_m"] == 1.83, g
    assert g["pass"], g


def test_the_tire_box_decides_the_displacement(two_track, tmp_path: Path) -> None:  # type: ignore
    """The shipped file with only its [box] C / mu / R_mu set to the scenario's box: the
    additive channel and the actuator compensation are the shipped ones."""
    cal = load_calibration(SHIPPED)
    table2 = load_scenario(SWD_SCENARIO).box
    assert cal.box.C > table2.C and cal.box.add_r > 0.0 and cal.actuator is not None
    narrow = replace(cal, box=replace(cal.box, C=table2.C, mu=table2.mu, R_mu=table2.R_mu))
    path = tmp_path / "TwoTrack.table2-box.calibration.toml"
    path.write_text(dumps(narrow, "tests/test_regulation_twotrack.py: the shipped set with the "
                          "scenario's tire box"))
    ctl = _OnFile(path)
    setup = ctl.setup(two_track["put"], load_scenario(SWD_SCENARIO), "gcmpc")
    assert setup.box.C == table2.C and setup.box.add_r == cal.box.add_r
    assert setup.controller_settings["actuator_tau"] == cal.actuator.tau
    g, summary = _run(two_track, "gcmpc", "gcmpc-largest-table2-box", ctl)
    assert summary["model_validity"]["steps_outside"] == 0, summary["model_validity"]
    assert g["pass"] and g["lateral_displacement_m"] >= g["displacement_required_m"], g
