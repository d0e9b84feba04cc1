"""Swapping the plant: both bundled plants (FMI 2.0 / 3.0), a renamed-variable copy with and
without its interface file, a degree / km/h / SAE-sign variant built by fmu_build, a non-vehicle
FMU rejected with the listed message, the [vehicle] table, and gcmpc on the four-wheel plant
(constraint margins reported, not asserted to hold)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from _bench_helpers import build_cs_variant, patched_model, run_bench

from fmu_build.build import build_target
from fmu_build.table import FLAVORS, Target
from testbench.cli import main as bench_main
from testbench.plant_interface import BUNDLED_INTERFACES, InterfaceError, PlantInterface
from testbench.results import read_timeseries
from testbench.run_setup import SetupError
from testbench.scenario import load_scenario

RENAMES = {"delta_cmd": "SteerCmd", "ax_cmd": "AccelCmd", "vx": "LongVel", "vy": "LatVel",
           "r": "YawRate", "alpha_r": "SlipRear", "Fyf": "ForceFront"}


@pytest.fixture(scope="module")
def slalom():
    return load_scenario("slalom")


def _rename_copy(src, dst):
    """Copy an FMU, renaming variables in its modelDescription (the binary works by VR)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in RENAMES.items():
                    text = text.replace(f'name="{old}"', f'name="{new}"')
                data = text.encode()
            zout.writestr(item, data)
    return dst


def _renamed_interface(path):
    text = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    for old, new in RENAMES.items():
        text = text.replace(f'name = "{old}"', f'name = "{new}"')
    path.write_text(text)
    return path


@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_slalom_runs_unchanged_on_both_bundled_plants(plant_fmus, twotrack_fmus, slalom,
                                                     tmp_path, model, fmi):
    fmu = (plant_fmus if model == "SingleTrack" else twotrack_fmus)[fmi]
    res = run_bench(slalom, tmp_path, fmu, controller="none", seed=1)
    assert res.ok, res.summary.get("error")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"]["model_name"] == model and s["plant"]["fmi_version"][0] == fmi[-1]
    assert s["plant"]["guid"].startswith("{") and s["plant"]["interface"].endswith(
        f"{model}.toml")
    assert s["steps"] == 1000 and s["max_abs_r_over_r_max"]["robust"] > 1.0
    ts = read_timeseries(tmp_path / "timeseries.csv")
    if model == "TwoTrack":  # the actuator is on: the wheel angle lags the command
        assert np.max(np.abs(np.asarray(ts["delta"])[1:] - np.asarray(ts["delta_applied"])[:-1])
                      ) > 1e-3
        assert np.allclose(np.asarray(ts["Fzf"]) + np.asarray(ts["Fzr"]), 1231 * 9.81)


def test_renamed_copy_runs_with_its_interface_and_fails_listed_without(plant_fmus, slalom,
                                                                       tmp_path):
    renamed = _rename_copy(plant_fmus["fmi2"], tmp_path / "Renamed.fmu")
    short = slalom.with_overrides(duration=3.0)
    with pytest.raises(SetupError) as refused:
        run_bench(short, tmp_path / "bad", renamed, controller="none")
    err = str(refused.value)
    assert not (tmp_path / "bad").exists() and f"{len(RENAMES)} problem(s)" in err
    for old in RENAMES:  # every missing variable is listed
        assert f"'{old}' missing" in err
    # with the FMU's closest names (by spelling: the renamed ones are not close to the old ones)
    assert "'delta_cmd' missing, expected input Real/Float64 in 'rad' (road-wheel angle command)" \
        "; closest names in the FMU: delta" in err
    assert "expected input Real/Float64 in 'rad'" in err
    good = run_bench(short, tmp_path / "good", renamed, controller="none",
                     interface=PlantInterface.load(_renamed_interface(tmp_path / "r.toml")))
    ref = run_bench(short, tmp_path / "ref", plant_fmus["fmi2"], controller="none")
    assert good.ok and ref.ok
    tg, tr = (read_timeseries(r.out_dir / "timeseries.csv") for r in (good, ref))
    for k in ("vx", "vy", "r", "alpha_r", "Fyf"):
        assert np.array_equal(tg[k], tr[k]), k


DEG = 0.017453292519943295  # rad per degree
# (text, replacement) in the copy's files: the FMU speaks deg, km/h and SAE signs
UNIT_PATCHES = {
    "config.h": [("Fyf, Fyr, delta, Fzf, Fzr;",
                  "Fyf, Fyr, delta, Fzf, Fzr, vx_kmh, vy_sae, r_sae;")],
    # the derivatives and the outputs see delta_cmd in rad; the FMU's field holds degrees
    "model.c": [
        ("    const ModelData *d = &comp->data;\n    const double delta = actualDelta(d, x);",
         f"    ModelData rad = comp->data;\n    const ModelData *d = &rad;\n    double delta;\n"
         f"    rad.delta_cmd *= {DEG!r};\n    delta = actualDelta(d, x);"),
        ("    ModelData *d = &comp->data;\n    const double *x = d->x;\n",
         f"    ModelData *d = &comp->data;\n    const double *x = d->x;\n"
         f"    const double delta_cmd_deg = d->delta_cmd;\n    d->delta_cmd *= {DEG!r};\n"),
        ("    comp->isDirtyValues = false;\n}",
         f"    d->delta_cmd = delta_cmd_deg;\n    d->vx_kmh = 3.6 * x[ix_vx];\n"
         f"    d->vy_sae = -x[ix_vy];\n    d->r_sae = -x[ix_r] / {DEG!r};\n"
         "    comp->isDirtyValues = false;\n}"),
    ],
    "variables.toml": [
        ('unit = "rad"\nstart = 0.0\nrange = "(-pi/2, pi/2)"',
         'unit = "deg"\nstart = 0.0\nrange = "(-90, 90)"'),
        ('unit = "m/s"\nfield = "x[ix_vx]"', 'unit = "km/h"\nfield = "vx_kmh"'),
        ('field = "x[ix_vy]"', 'field = "vy_sae"'),
        ('unit = "rad/s"\nfield = "x[ix_r]"', 'unit = "deg/s"\nfield = "r_sae"'),
    ],
}


def test_unit_and_sign_converted_interface_gives_the_same_trajectory(plant_fmus, slalom,
                                                                     tmp_path):

    root = tmp_path / "models"
    folder = patched_model(root, UNIT_PATCHES)
    # (its Model Exchange states are SI)
    fmu = build_cs_variant(folder, (folder / "variables.toml").read_text(), tmp_path / "out")
    iface = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    iface = iface.replace('steering = { name = "delta_cmd", unit = "rad" }',
                          'steering = { name = "delta_cmd", unit = "deg" }')
    iface = iface.replace('vx = { name = "vx", unit = "m/s" }',
                          'vx = { name = "vx", unit = "km/h" }')
    iface = iface.replace('vy = { name = "vy", unit = "m/s" }',
                          'vy = { name = "vy", unit = "m/s", sign = -1 }')
    iface = iface.replace('r = { name = "r", unit = "rad/s" }',
                          'r = { name = "r", unit = "deg/s", sign = -1 }')
    (tmp_path / "units.toml").write_text(iface)
    short = slalom.with_overrides(duration=4.0)
    # without the converting interface the FMU is refused: its units do not match
    with pytest.raises(SetupError, match="declared in 'deg' but the interface says 'rad'"):
        run_bench(short, tmp_path / "plain", fmu, controller="none")
    conv = run_bench(short, tmp_path / "conv", fmu, controller="none",
                     interface=PlantInterface.load(tmp_path / "units.toml"))
    ref = run_bench(short, tmp_path / "ref", plant_fmus["fmi2"], controller="none")
    assert conv.ok, conv.summary.get("error")
    tc, tr = (read_timeseries(r.out_dir / "timeseries.csv") for r in (conv, ref))
    for k in ("vx", "vy", "r", "alpha_r", "X", "Y"):
        assert np.allclose(tc[k], tr[k], rtol=1e-9, atol=1e-12), k
    assert np.max(np.abs(tr["r"])) > 0.3


def _ball(tmp_path):
    from test_model_exchange import write_ball  # tests/ is on sys.path

    write_ball(tmp_path / "m" / "BouncingBall")
    return build_target(Target("BouncingBall", FLAVORS["fmi2"], root=tmp_path / "m"),
                        tmp_path / "out").path


def test_non_vehicle_fmu_is_refused_cleanly(tmp_path, capsys):
    """A non-vehicle FMU is refused before the run: exit status 2, one ``error:`` message on
    stderr (the first line says what is wrong; a given interface lists its problems after it),
    no metrics table, no results folder."""
    ball = _ball(tmp_path)
    # no interface given: the model has no bundled one
    rc = bench_main(["run", "slalom", "--controller", "none", "--bus", "none", "--quiet",
                     "--plant", str(ball), "--out", str(tmp_path / "a")])
    out = capsys.readouterr()
    assert rc == 2 and out.out == "" and "Traceback" not in out.err
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "no bundled plant interface for model 'BouncingBall'" in lines[0]
    assert not (tmp_path / "a").exists()
    # a vehicle interface: one error naming the misfit, every missing role listed after it
    rc = bench_main(["run", "slalom", "--controller", "none", "--bus", "none", "--quiet",
                     "--plant", str(ball), "--interface",
                     str(BUNDLED_INTERFACES / "SingleTrack.toml"), "--out", str(tmp_path / "b")])
    out = capsys.readouterr()
    assert rc == 2 and out.out == "" and "Traceback" not in out.err
    assert out.err.count("error:") == 1 and "None" not in out.err
    assert "FMU 'BouncingBall' does not fit plant interface 'SingleTrack'" in out.err
    assert "steering: variable 'delta_cmd' missing, expected input Real/Float64 in 'rad'" \
        in out.err
    assert "vx: variable 'vx' missing" in out.err and "closest names in the FMU: v" in out.err
    assert not (tmp_path / "b").exists()


def test_vehicle_table_sets_the_nominal_vehicle_of_the_run(plant_fmus, slalom, tmp_path):
    """``[vehicle]`` is the car the controller and the bench's limits assume, and the plant
    drives as that car: its ``mu`` reaches the FMU through the friction role on every run (the
    unassisted slalom's front axle, nominal tires, saturates at 0.8 of the Table II car's Fiala
    peak, not above), and a field the FMU has as a parameter at another value is refused,
    naming it with both values."""
    from gcmpc_fmu.tire import fiala_peak
    from gcmpc_fmu.vehicle import VehicleParams

    text = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    (tmp_path / "mu.toml").write_text(text.replace("mu = 1.0\n", "mu = 0.8\n"))
    iface = PlantInterface.load(tmp_path / "mu.toml")
    assert iface.vehicle_params().mu == 0.8
    sc = slalom.with_overrides(duration=4.0, tire_variation="nominal")
    res = run_bench(sc, tmp_path / "run", plant_fmus["fmi2"], controller="none",
                    interface=iface)
    assert res.ok, res.summary.get("error")
    assert res.summary["setup"]["plant"]["roles"]["mu"] == 0.8
    ts = read_timeseries(tmp_path / "run" / "timeseries.csv")
    p = VehicleParams()
    peak = abs(fiala_peak(p.Cf, 1.0, p.Rmu_f, p.m * p.g * p.b / p.L)[1])  # N, at mu 1
    top = float(np.max(np.abs(ts["Fyf"])))
    assert 0.99 * 0.8 * peak <= top <= 0.8 * peak * (1 + 1e-9), top / peak  # at 0.8
    # the bench's limits use the same vehicle: r_max_true = mu min(mu_scale) g / vx
    mu_in_force = 0.8 * np.minimum(ts["mu_f_scale"], ts["mu_r_scale"])
    assert np.allclose(ts["r_max_true"], mu_in_force * 9.81 / np.asarray(ts["vx"]), rtol=1e-12)
    # a vehicle the FMU is not: refused before the run, naming the field and both values
    (tmp_path / "cf.toml").write_text(text.replace("Cf = 100000.0", "Cf = 120000.0"))
    with pytest.raises(SetupError, match=r"Cf: \[vehicle\] 120000 \[N/rad\] but FMU parameter "
                                         r"'Cf' = 100000 \[N/rad\]"):
        run_bench(sc, tmp_path / "cf", plant_fmus["fmi2"], controller="none",
                  interface=PlantInterface.load(tmp_path / "cf.toml"))
    assert not (tmp_path / "cf").exists()
    with pytest.raises(InterfaceError, match=r"\[vehicle\] unknown parameter 'mass'"):
        PlantInterface.from_dict({"inputs": {"steering": "a", "accel": "b"},
                                  "outputs": {"vx": "vx", "vy": "vy", "r": "r"},
                                  "vehicle": {"mass": 1.0}})


def test_gcmpc_on_the_four_wheel_plant_reports_its_margins(twotrack_fmus, slalom, tmp_path):
    """Robustness to model mismatch is measured, not assumed: the margins go to a report file
    (and are printed); only completion and a clear improvement over no assistance are asserted."""
    res = run_bench(slalom, tmp_path / "gcmpc", twotrack_fmus["fmi2"], controller="gcmpc")
    base = run_bench(slalom, tmp_path / "none", twotrack_fmus["fmi2"], controller="none")
    assert res.ok, res.summary.get("error")
    keys = ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak",
            "max_abs_Fyf_over_limit")
    margins = {k: {kind: res.summary[k][kind] for kind in ("robust", "true")} for k in keys}
    missed = {k: {kind: max(0.0, v - 1.0) for kind, v in m.items()} for k, m in margins.items()}
    report = {"plant": res.summary["plant"]["model_name"], "controller": "gcmpc",
              "max_ratio": margins, "missed_by": missed,
              "unassisted_max_ratio": {k: base.summary[k]["robust"] for k in keys}}
    (tmp_path / "robustness.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))
    assert res.summary["max_abs_alpha_r_over_peak"]["robust"] < \
        base.summary["max_abs_alpha_r_over_peak"]["robust"]
