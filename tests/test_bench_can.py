"""The bench over the CAN bridge (lockstep, in-process virtual bus) vs the bench without CAN."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _bench_helpers import run_bench

from testbench.cli import make_path_factory
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
LSB_RWA = np.radians(0.01)  # road-wheel angle resolution of the handwheel request and command


@pytest.fixture(scope="module")
def runs(plant_fmus, tmp_path_factory):
    # the first 6 s of the slalom, before the unassisted car loses its rear axle: a stable
    # trajectory, so the comparison measures the bus and not a spin's sensitivity
    sc = load_scenario("slalom").with_overrides(duration=6.0)
    root = tmp_path_factory.mktemp("bench-can")
    direct = run_bench(sc, root / "direct", plant_fmus["fmi2"], controller="none", seed=4)
    can = run_bench(sc, root / "can", plant_fmus["fmi2"], controller="none", seed=4,
                    path_factory=make_path_factory("virtual", None, False))
    assert direct.ok and can.ok, (direct.summary.get("error"), can.summary.get("error"))
    return direct, can


def test_the_bus_changes_the_trajectory_only_by_quantization(runs):
    _, can = runs
    a, b = (read_timeseries(r.out_dir / "timeseries.csv") for r in runs)
    # every command crossed the bus: driver -> handwheel frame -> ECU -> command -> rack
    d = np.abs(np.asarray(a["delta_applied"]) - np.asarray(b["delta_applied"]))
    assert d.max() <= 2 * (LSB_RWA / 2) + 1e-12  # two roundings of 0.01 deg
    assert d.max() > 0  # and it did cross: quantized, not the same float
    # a perturbation of at most 0.01 deg of steering moves the states very little
    for key, tol in (("vy", 5e-3), ("r", 5e-3), ("alpha_r", 1e-3), ("Y", 2e-2)):
        assert np.max(np.abs(np.asarray(a[key]) - np.asarray(b[key]))) < tol, key
    assert can.summary["control_path"] == "CanPath"
    modes = set(b["path_ecu_mode"]) if "path_ecu_mode" in b else set()
    assert modes == {"active"}, modes  # no E2E error, no timeout, no degraded cycle
    # the driver's slalom (31 deg/s at most) is inside the monitor's rate limit: never clipped
    assert not np.any(np.asarray(b["path_monitor_rate_limited"]))


def test_the_recorded_log_decodes_with_cantools(runs):
    _, can = runs
    log = can.out_dir / "sbw.log"
    assert log.exists() and (can.out_dir / "sbw.blf").exists()
    out = subprocess.run([sys.executable, "-m", "cantools", "decode",
                          str(REPO / "can_dbc" / "sbw.dbc")], input=log.read_text(),
                         capture_output=True, text=True, check=True).stdout
    angles = [float(m) for m in re.findall(r"Cmd_RoadWheelAngle: (-?[\d.]+) deg", out)]
    ts = read_timeseries(can.out_dir / "timeseries.csv")
    assert len(angles) == len(ts["t"])  # one command frame per 20 ms step
    assert np.allclose(np.radians(angles), ts["delta_applied"], atol=LSB_RWA / 2 + 1e-9)
