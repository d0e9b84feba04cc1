"""One status vocabulary end to end: the same run reports the same status counts whether the
controller's command reaches the plant directly (``--bus none``) or over the CAN bridge, where
the status travels as a DBC code and is decoded back by the car side."""

from __future__ import annotations

import pytest
from _bench_helpers import run_bench

from testbench.cli import make_path_factory
from testbench.scenario import load_scenario


@pytest.mark.parametrize("bus", ["virtual", "local"])
def test_status_counts_are_the_same_with_and_without_the_bus(plant_fmus, tmp_path, bus) -> None:
    # vx_min above the start speed (10 m/s): the first half second is the low-speed
    # pass-through, a status that once came back from the bus as "other"
    short = load_scenario("slalom").with_overrides(duration=3.0)
    settings = {"vx_min": 10.5, "deadline": None}
    direct = run_bench(short, tmp_path / "none", plant_fmus["fmi2"], "gcmpc", seed=0,
                       controller_settings=settings)
    factory = make_path_factory(bus, None, False)
    over = run_bench(short, tmp_path / bus, plant_fmus["fmi2"], "gcmpc", seed=0,
                     controller_settings=settings, path_factory=factory)
    assert direct.ok and over.ok, (direct.summary.get("error"), over.summary.get("error"))
    counts = direct.summary["status_counts"]
    assert counts.get("passthrough-low-speed", 0) > 0 and counts.get("optimal", 0) > 0
    assert over.summary["status_counts"] == counts
