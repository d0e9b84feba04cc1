"""What the master adds to every run's summary from the run's parts: the FMVSS 126 judging of a
sine-with-dwell run (its margins in the robustness score, so that a campaign or falsification
can search by the regulation), the controller's reasons, and the run setup's warnings."""

from __future__ import annotations

import json
import signal

import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.das import REASONS
from testbench.master import run_scenario
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario

TT_CAL = "testbench/interfaces/TwoTrack.calibration.toml"


def test_a_sine_with_dwell_run_is_judged_and_its_margins_scored(plant_fmus, tmp_path):
    """The unassisted car at the scenario's amplitude: the block's margins are in the run's
    robustness entry as regulation/<name>, the score's min covers them, and a failed yaw-rate
    ratio is a negative margin there (the verdict and the score agree)."""
    res = run_bench(load_scenario("fmvss126_sine_with_dwell"), tmp_path / "swd",
                    plant_fmus["fmi2"], controller="none")
    s = res.summary
    block = s["regulation"]
    print({k: block.get(k) for k in ("pass", "yaw_ratio_1s", "margins", "error")})
    assert block["standard"] == "FMVSS126" and block["margins"]
    rob = s["robustness"]
    for name, m in block["margins"].items():
        assert rob[f"regulation/{name}"] == m
    assert rob["min"] <= min(block["margins"].values())
    assert (block["yaw_ratio_1s"] <= 0.35) == (rob["regulation/yaw_ratio_1s"] >= 0)


def test_a_run_of_another_driver_has_no_regulation_block(plant_fmus, tmp_path):
    s = run_bench(load_scenario("step_steer"), tmp_path / "st", plant_fmus["fmi2"],
                  controller="none").summary
    assert s["regulation"] is None
    assert not any(k.startswith("regulation/") for k in s["robustness"])


def test_the_controllers_reasons_are_in_the_summary(plant_fmus, tmp_path):
    """A compute budget no solve meets (1 us): every assisted step answers by the deadline
    rule, and the summary counts those steps by reason."""
    s = run_bench(load_scenario("slalom").with_overrides(duration=1.0), tmp_path / "g",
                  plant_fmus["fmi2"], controller="gcmpc",
                  controller_settings={"deadline": 1e-6}).summary
    reasons = s["controller_reasons"]
    print(reasons, s["status_counts"])
    assert set(reasons) <= set(REASONS) and sum(reasons.values()) >= 1
    assert sum(reasons.values()) >= s["status_counts"].get("fallback", 0)


def test_the_setups_warnings_are_the_runs_warnings(plant_fmus, tmp_path):
    """Another plant's calibration, opted in: the set-up's warning is in summary["warnings"]
    (what a reader of the run sees first), not only under setup."""
    setup = build_setup(load_scenario("slalom").with_overrides(duration=0.2), plant_fmus["fmi2"],
                        "none", uncertainty=TT_CAL, uncertainty_any_plant=True)
    assert setup.warnings
    s = run_scenario(setup, tmp_path / "w").summary
    for w in setup.warnings:
        assert w in s["warnings"]


def test_the_cli_prints_the_runs_warnings(plant_fmus, tmp_path, capsys):
    from testbench.cli import print_summary

    setup = build_setup(load_scenario("slalom").with_overrides(duration=0.2), plant_fmus["fmi2"],
                        "none", uncertainty=TT_CAL, uncertainty_any_plant=True)
    print_summary([run_scenario(setup, tmp_path / "w")])
    out = capsys.readouterr().out
    assert all(f"none: warning: {w}" in out for w in setup.warnings), out


def test_a_sine_with_dwell_run_that_did_not_complete_fails_without_margins(plant_fmus, tmp_path):
    """A run ended by an error after COS + 1.75 s: its rows would pass the criteria, but a run
    the bench could not complete is a FAIL with the bench's error (as the regulation procedures
    judge it), and its score has no regulation/ margins."""
    def hook(k, plant):
        if k == 242:  # t = 4.84 s, after COS + 1.75 s of the 4.9 s scenario
            raise RuntimeError("plant failure injected")

    sc = load_scenario("fmvss126_sine_with_dwell")
    sc = sc.with_overrides(driver_spec={**sc.driver_spec, "amplitude_factor": 1.5})
    s = run_bench(sc, tmp_path / "f", plant_fmus["fmi2"], controller="none",
                  step_hook=hook).summary
    block = s["regulation"]
    print(s["error"], {k: block.get(k) for k in ("pass", "error", "margins")})
    assert s["completed"] is False and "plant failure injected" in s["error"]
    assert block["pass"] is False and "plant failure injected" in block["error"]
    assert block["margins"] == {}
    assert not any(k.startswith("regulation/") for k in s["robustness"])


def test_the_margins_use_the_limits_the_run_was_judged_with(plant_fmus, tmp_path):
    """The same record judged with the regulation's limits and with looser ones: each verdict
    agrees with the sign of its own margins."""
    from testbench.regulation.criteria import SineWithDwellLimits, sine_with_dwell_metrics
    from testbench.results import read_timeseries

    sc = load_scenario("fmvss126_sine_with_dwell")
    res = run_bench(sc, tmp_path / "m", plant_fmus["fmi2"], controller="none")
    ts = read_timeseries(res.out_dir / "timeseries.csv")
    A = res.summary["regulation"]["A_deg"]
    amp = res.summary["regulation"]["amplitude_deg"]
    for lim in (SineWithDwellLimits(), SineWithDwellLimits(yaw_ratio_1s=0.99,
                                                           yaw_ratio_1_75s=0.99)):
        r = sine_with_dwell_metrics(*(ts[k] for k in ("t", "handwheel", "r", "vx", "vy", "psi",
                                                      "ay")),
                                    direction="left", amplitude_deg=amp, reference_angle_deg=A,
                                    gvwr_kg=1231.0, limits=lim)
        m = r.margins()
        print(lim.yaw_ratio_1s, r.yaw_ratio_1s, r.stable, m)
        assert (m["yaw_ratio_1s"] >= 0) == (r.yaw_ratio_1s <= lim.yaw_ratio_1s)
        assert (m["yaw_ratio_1_75s"] >= 0) == (r.yaw_ratio_1_75s <= lim.yaw_ratio_1_75s)
        assert r.stable == (m["yaw_ratio_1s"] >= 0 and m["yaw_ratio_1_75s"] >= 0)


def test_a_stop_signal_during_a_batch_write_keeps_the_file_and_the_summary_equal(plant_fmus,
                                                                               tmp_path,
                                                                               monkeypatch):
    """The stop handler called (as a signal would) inside the 5th batch's row formatting: the
    batch is written before the stop is raised, so summary.json counts the rows the file
    holds."""
    import testbench.results as results
    from testbench.master import STOP, Stopped, stop_on_signals

    orig, calls = results._fmt_row, [0]

    def fmt(row, keys):
        calls[0] += 1
        if calls[0] == 4 * 50 + 10:
            STOP.handler(signal.SIGTERM, None)
        return orig(row, keys)

    monkeypatch.setattr(results, "_fmt_row", fmt)
    out = tmp_path / "s"
    with pytest.raises(Stopped), stop_on_signals():
        run_bench(load_scenario("slalom"), out, plant_fmus["fmi2"], controller="none")
    s = json.loads((out / "summary.json").read_text())
    rows = len((out / "timeseries.csv").read_text().splitlines()) - 1
    print(s["error"], s["steps"], rows)
    assert s["error"] == "terminated (SIGTERM)" and s["steps"] == rows >= 250


def test_a_stop_held_by_nested_clean_ups_is_raised_by_the_outermost():
    """A signal that arrives inside a nested hold (a failed run's last rows flushed inside the
    run's clean-up) is not lost: the outermost hold raises it, once."""
    from testbench.master import STOP, Stopped, stop_on_signals

    with stop_on_signals(), pytest.raises(Stopped) as err, STOP.held():
        with STOP.held():
            STOP.handler(signal.SIGTERM, None)
        assert not STOP.raised  # still held by the outer clean-up
    assert err.value.signum == signal.SIGTERM


def test_a_stop_during_a_failed_runs_last_flush_ends_the_run(plant_fmus, tmp_path, monkeypatch):
    """The run fails at step 10 (its rows flushed by the clean-up); a SIGTERM during that flush
    is raised after the clean-up, with the summary written naming the failure."""
    from testbench import master
    from testbench.master import STOP, Stopped, stop_on_signals

    real = master.DriverIntent.steps

    def steps(self, vx, delta):
        STOP.handler(signal.SIGTERM, None)  # as the signal would, inside the flush
        return real(self, vx, delta)

    monkeypatch.setattr(master.DriverIntent, "steps", steps)

    def hook(k, plant):
        if k == 10:
            raise RuntimeError("plant failure at step 10")

    out = tmp_path / "r"
    with pytest.raises(Stopped), stop_on_signals():
        run_bench(load_scenario("slalom").with_overrides(duration=1.0), out,
                  plant_fmus["fmi2"], controller="none", step_hook=hook)
    s = json.loads((out / "summary.json").read_text())
    assert not s["completed"] and "plant failure at step 10" in s["error"]
    assert len((out / "timeseries.csv").read_text().splitlines()) - 1 == s["steps"] == 10
