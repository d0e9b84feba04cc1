"""What the master adds to every run's summary from the run's parts: the FMVSS 126 judging of a
sine-with-dwell run (its margins in the robustness score, so that a campaign or falsification
can search by the regulation), the controller's reasons, and the run setup's warnings."""

from __future__ import annotations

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
