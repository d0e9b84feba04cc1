"""End-to-end bench runs on the bundled plant FMU (no controller optimization: fast)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _bench_helpers import run_bench

from testbench.cli import main as bench_main
from testbench.plant_interface import PlantInterface, bundled_interface
from testbench.results import read_timeseries
from testbench.run_setup import SetupError
from testbench.scenario import load_scenario


@pytest.fixture(scope="module")
def slalom():
    return load_scenario("slalom")


def _ratio(ts, num, den):
    n, d = np.abs(np.asarray(ts[num])), np.asarray(ts[den])
    return float(np.max(n / d))


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_unassisted_slalom_runs_and_exceeds_the_envelope(plant_fmus, slalom, tmp_path, fmi):
    res = run_bench(slalom, tmp_path, plant_fmus[fmi], controller="none", seed=1)
    assert res.ok, res.summary.get("error")
    ts = read_timeseries(tmp_path / "timeseries.csv")
    t = np.asarray(ts["t"])
    assert len(t) == 1000
    assert np.array_equal(t, np.arange(1000) * 0.02)  # t_k = t0 + k h, no accumulation
    # pass-through: the applied angle is the driver's; the handwheel turns 15 times as far
    assert np.allclose(ts["delta_applied"], ts["delta_driver"])
    assert np.allclose(ts["handwheel"], 15.0 * np.asarray(ts["delta_driver"]), rtol=1e-14)
    assert np.max(np.abs(ts["delta_driver"])) == pytest.approx(math.radians(10.0), rel=1e-3)
    # actuator off: the angle read at t_k is the command held over [t_{k-1}, t_k)
    assert np.allclose(ts["delta"][1:], ts["delta_applied"][:-1], atol=1e-12)
    # the speed follows 10 m/s + 1 m/s^2 t (speed-tracking traction demand) while the car is
    # still under control; the unassisted car spins out later in the slalom
    lost = np.abs(ts["alpha_r"]) > ts["alpha_r_peak_true"]
    assert lost.any()  # the unassisted car does lose its rear axle in this slalom
    early = t < t[np.argmax(lost)]
    assert early.sum() > 100
    assert np.allclose(ts["vx"][early], 10.0 + t[early], atol=0.6)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"]["fmi_version"].startswith(fmi[-1])
    # the summary is the CSV's numbers
    assert s["max_abs_r_over_r_max"]["robust"] == pytest.approx(
        _ratio(ts, "r", "r_max_robust"), rel=1e-12)
    assert s["max_abs_alpha_r_over_peak"]["true"] == pytest.approx(
        _ratio(ts, "alpha_r", "alpha_r_peak_true"), rel=1e-12)
    # every exceeded limit is named with the fraction by which it was missed
    assert s["envelope_missed_by"]["max_abs_alpha_r_over_peak/true"] == pytest.approx(
        _ratio(ts, "alpha_r", "alpha_r_peak_true") - 1.0, rel=1e-12)
    # the scenario is hard: without assistance the car leaves the robust envelope
    worst = max(s["max_abs_r_over_r_max"]["robust"], s["max_abs_alpha_r_over_peak"]["robust"],
                s["max_abs_alpha_f_over_peak"]["robust"])
    assert worst > 1.0


def test_fmi2_and_fmi3_give_the_same_trajectory(plant_fmus, slalom, tmp_path):
    short = slalom.with_overrides(duration=4.0)
    a = run_bench(short, tmp_path / "a", plant_fmus["fmi2"], controller="none", seed=3)
    b = run_bench(short, tmp_path / "b", plant_fmus["fmi3"], controller="none", seed=3)
    assert a.ok and b.ok
    ta, tb = (read_timeseries(p / "timeseries.csv") for p in (a.out_dir, b.out_dir))
    for k in ("vx", "vy", "r", "X", "Y", "alpha_r", "Fyf"):
        assert np.array_equal(ta[k], tb[k]), k


def test_injected_fmu_error_keeps_the_rows_and_names_the_failure(plant_fmus, slalom, tmp_path):
    def hook(k, plant):
        if k == 250:
            plant.set_input("Cf_scale", -1.0)  # invalid: the FMU must refuse the step

    res = run_bench(slalom, tmp_path, plant_fmus["fmi2"], controller="none", step_hook=hook)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["completed"] is False
    assert "PlantError" in s["error"] and "Cf_scale" in s["error"]
    ts = read_timeseries(tmp_path / "timeseries.csv")
    assert len(ts["t"]) == 250  # every step before the failure is on disk
    assert ts["t"][-1] == pytest.approx(249 * 0.02)
    assert s["steps"] == 250 and not res.ok


def test_interface_mismatch_is_one_listed_error(plant_fmus, slalom, tmp_path):
    good = bundled_interface("SingleTrack")
    data = {
        "plant": {"name": "renamed"},
        "inputs": {"steering": "delta_command", "accel": "ax_cmd"},
        "outputs": {"vx": "vx", "vy": "v_y", "r": "r"},
    }
    with pytest.raises(SetupError) as refused:  # refused before the run: nothing written
        run_bench(slalom, tmp_path / "run", plant_fmus["fmi2"], controller="none",
                  interface=PlantInterface.from_dict(data))
    err = str(refused.value)
    assert not (tmp_path / "run").exists()
    assert "does not fit plant interface 'renamed'" in err and "2 problem(s)" in err
    assert "'delta_command' missing" in err and "delta_cmd" in err  # closest name offered
    assert "'v_y' missing" in err and "vy" in err
    assert good.inputs["steering"].name == "delta_cmd"


def test_cli_run_writes_results_and_figure(plant_fmus, tmp_path, capsys):
    out = tmp_path / "run"
    rc = bench_main(["run", "slalom", "--controller", "none", "--bus", "none", "--out", str(out),
                     "--plant", str(plant_fmus["fmi2"]), "--quiet"])
    assert rc == 0
    assert (out / "figure3.png").stat().st_size > 20_000
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] and s["steps"] == 1000
    printed = capsys.readouterr().out
    assert "max |r|/r_max (robust)" in printed
    assert f"{s['max_abs_r_over_r_max']['robust']:.3f}" in printed


def test_cli_rejects_unknown_scenario(capsys):
    assert bench_main(["run", "no-such-scenario", "--bus", "none"]) == 2
    assert "not found" in capsys.readouterr().err


def test_summary_is_strict_json(plant_fmus, slalom, tmp_path):
    res = run_bench(slalom.with_overrides(duration=1.0), tmp_path, plant_fmus["fmi2"],
                    controller="none")
    text = (tmp_path / "summary.json").read_text()
    assert "NaN" not in text
    s = json.loads(text)
    # pass-through has no controller bounds: reported as null, not NaN
    assert s["max_abs_r_over_r_max"]["controller"] is None
    assert math.isfinite(s["max_abs_r_over_r_max"]["true"])
    assert res.ok


def test_run_without_timeseries_file_has_the_same_summary(plant_fmus, slalom, tmp_path):
    """timeseries=False (campaigns that keep no time series) writes no CSV and the same
    summary as a run with it, wall times aside."""
    a = run_bench(slalom, tmp_path / "a", plant_fmus["fmi2"], controller="none")
    b = run_bench(slalom, tmp_path / "b", plant_fmus["fmi2"], controller="none",
                  timeseries=False)
    assert (tmp_path / "a" / "timeseries.csv").exists()
    assert not (tmp_path / "b" / "timeseries.csv").exists()
    assert (tmp_path / "b" / "summary.json").exists()

    def strip(s):
        return {k: v for k, v in s.items() if k not in ("wall_time_s", "controller_time_ms")}

    assert a.ok and b.ok and strip(a.summary) == strip(b.summary)
