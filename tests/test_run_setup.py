"""The run setup: one owner of the step, the vehicle, the box and the plant parameters.

- a 10 ms scenario runs with every part at 10 ms (the controller designed for it), or is refused
  before the run naming the part that cannot (the DBC's cycle times for a CAN path, a controller
  built for another period);
- the scenario's box reaches the controller's design; the summary records the setup;
- a campaign on a plant whose interface ``[vehicle]`` differs from Table II (declared, as the
  FMU keeps its own mass and stiffness) designs the controller for that vehicle, and its
  friction reaches the FMU through the interface's ``mu`` role on every run (here bound to a
  renamed FMU variable, so a raw name could not reach it).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcmpc_fmu.controller import PassThrough
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.campaign import runner
from testbench.campaign.spec import campaign_from_dict
from testbench.cli import CanPathFactory
from testbench.cli import main as bench_main
from testbench.master import run_scenario
from testbench.plant_interface import BUNDLED_INTERFACES
from testbench.results import read_timeseries
from testbench.run_setup import SetupError, build_setup, make_controller_for
from testbench.scenario import load_scenario

# a one-point gain schedule: a real GCMPC design that takes a fraction of a second
SMALL = {"vx_grid": [10.0], "alpha_grid_deg": [0.0]}


@pytest.fixture(scope="module")
def short_10ms():
    return load_scenario("slalom").with_overrides(duration=1.0, step=0.01)


def test_a_10ms_scenario_runs_every_part_at_10ms(plant_fmus, short_10ms, tmp_path):
    box = UncertaintyBox(C=0.15, mu=0.05, R_mu=0.05)
    sc = short_10ms.with_overrides(box=box)
    setup = build_setup(sc, plant_fmus["fmi2"], "gcmpc", controller_settings=SMALL)
    ctrl = make_controller_for(setup)
    # the controller is designed for the run's step, box and vehicle
    assert ctrl.spec.Ts == 0.01 and ctrl.spec.box == box and ctrl.spec.params == setup.vehicle
    res = run_scenario(setup, tmp_path / "run", controller=ctrl)
    assert res.ok, res.summary.get("error")
    ts = read_timeseries(tmp_path / "run" / "timeseries.csv")
    assert len(ts["t"]) == 100 and np.allclose(np.diff(ts["t"]), 0.01)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["setup"]["step_s"] == 0.01
    assert s["setup"]["uncertainty_box"] == {"C": 0.15, "mu": 0.05, "Rmu": 0.05}
    # lockstep: no compute budget unless asked for (the run setup records it)
    assert s["setup"]["controller"] == {"name": "gcmpc", "settings": {**SMALL, "deadline": None}}
    assert s["setup"]["vehicle"]["steering_ratio"] == 15.0
    # the CAN path at the run's step: the ECU and the rack node take it from the setup
    path = CanPathFactory("virtual")(PassThrough(), tmp_path / "can", 0.02)
    try:
        assert path.config.ecu_config.period == 0.02 and path.rack.period == 0.02
    finally:
        path.close()


def test_a_10ms_scenario_is_refused_where_a_part_cannot(plant_fmus, short_10ms, tmp_path,
                                                         capsys):
    # the CAN path: the DBC fixes 20 ms cycles; refused before anything is written
    scen = tmp_path / "fast.toml"
    from testbench.campaign.spec import scenario_toml

    scen.write_text(scenario_toml(short_10ms))
    rc = bench_main(["run", str(scen), "--controller", "none", "--bus", "virtual", "--quiet",
                     "--plant", str(plant_fmus["fmi2"]), "--out", str(tmp_path / "can")])
    err = capsys.readouterr().err
    assert rc == 2 and "the CAN path cannot run at the 10 ms step" in err
    assert "can_dbc/sbw.dbc" in err and "SBW_Handwheel 20 ms" in err
    assert not (tmp_path / "can").exists()
    # the same run without the bus runs at 10 ms
    assert bench_main(["run", str(scen), "--controller", "none", "--bus", "none", "--quiet",
                       "--plant", str(plant_fmus["fmi2"]), "--out", str(tmp_path / "direct")]
                      ) == 0
    # a controller designed for 20 ms is refused on a 10 ms run, naming it
    setup20 = build_setup(short_10ms.with_overrides(step=0.02), plant_fmus["fmi2"], "gcmpc",
                          controller_settings=SMALL)
    ctrl20 = make_controller_for(setup20)
    setup10 = build_setup(short_10ms, plant_fmus["fmi2"], "gcmpc", controller_settings=SMALL)
    with pytest.raises(SetupError, match="controller 'gcmpc' runs every 20 ms but the run's "
                                         "step is 10 ms"):
        run_scenario(setup10, tmp_path / "mixed", controller=ctrl20)
    assert not (tmp_path / "mixed").exists()
    # the setup owns the vehicle, the box and the period: a setting cannot bypass it
    with pytest.raises(SetupError, match=r"\['Ts', 'box'\] belong to the run setup"):
        build_setup(short_10ms, plant_fmus["fmi2"], "gcmpc", controller_settings={
            "Ts": 0.02, "box": UncertaintyBox()})


def _rename_mu(src: Path, dst: Path) -> Path:
    """A copy of the FMU whose friction parameter is called ``mu_road``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.decode().replace('name="mu"', 'name="mu_road"').encode()
            zout.writestr(item, data)
    return dst


def test_campaign_uses_the_interface_vehicle_and_the_friction_role(plant_fmus, tmp_path):
    fmu = _rename_mu(plant_fmus["fmi2"], tmp_path / "Road.fmu")
    iface = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    iface = iface.replace('mu = { name = "mu", unit = "1" }', 'mu = { name = "mu_road" }')
    iface = iface.replace("m = 1231.0", "m = 1500.0").replace("Cf = 100000.0", "Cf = 80000.0")
    iface = iface.replace("mu = 1.0\n", "mu = 0.9\n")
    # the FMU keeps its own m and Cf: a deliberate mismatch, declared (else refused)
    iface += ('\n[vehicle_declared_only]\nm = "the controller designs for a heavier car"\n'
              'Cf = "and a softer front axle"\n')
    (tmp_path / "road.toml").write_text(iface)
    data = {"campaign": {"name": "vehicle", "controllers": ["gcmpc", "none"],
                         "friction": [1.0, 0.5], "plant": str(fmu),
                         "interface": str(tmp_path / "road.toml"),
                         "friction_to_controller": "auto"},  # told (the default is not)
            "maneuvers": [{"scenario": "slalom", "duration": 3.0}],
            "controller_config": {"gcmpc": SMALL}}
    spec = campaign_from_dict(data, base_dir=tmp_path)
    want = replace(VehicleParams(), m=1500.0, Cf=80000.0, mu=0.9)
    runs = {(r.controller, r.friction): r for r in spec.runs()}
    # the controller designs for the interface's vehicle, friction level applied
    for k in (1.0, 0.5):
        setup = runner.setup_of(runs[("gcmpc", k)], str(fmu))
        assert setup.vehicle == replace(want, mu=0.9 * k)
        assert make_controller_for(setup).spec.params == replace(want, mu=0.9 * k)
    # the friction level reaches the FMU through the interface's mu role (FMU name mu_road):
    # the front force stays under the reduced friction limit (box: mu_scale <= 1.1)
    fz_f = 1231.0 * 9.81 * 1.40 / 2.47  # the FMU's own axle load (its mass, not the interface's)
    peak = {}
    for k in (1.0, 0.5):
        s = runner.execute_run(runs[("none", k)], str(fmu), str(tmp_path / f"none-{k}"))
        assert s["completed"], s.get("error")
        assert s["setup"]["plant"]["roles"]["mu"] == 0.9 * k  # sent on every run
        assert s["setup"]["vehicle"]["m"] == 1500.0
        ts = read_timeseries(tmp_path / f"none-{k}" / "timeseries.csv")
        peak[k] = float(np.max(np.abs(ts["Fyf"]))) / fz_f
    assert peak[0.5] <= 0.45 * 1.1 + 1e-9 < peak[1.0]
