"""Campaign runs on the lockstep CAN path: the faults reach each run with the run's seed, the
traces are kept or not written at all, and ``gcmpc-bench run`` replays a run bit for bit from
its saved scenario file."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from testbench.campaign.report import replay_commands
from testbench.campaign.runner import run_campaign
from testbench.campaign.spec import load_campaign
from testbench.campaign.store import RunStore, physics_view

CAMPAIGN = """
[campaign]
name = "ci-can"
seed = 5
runs_per_cell = 2
controllers = ["gcmpc"]
plant = "{plant}"
bus = "local"

[[maneuvers]]
scenario = "slalom"
duration = 1.5

[[tires]]
variation = "uniform"
correlation_time = 0.3

[can]
loss = 0.15
delay = 0.05
burst = 3
burst_period = 0.5
"""


def test_campaign_can_faults_per_run_seed_and_bit_for_bit_replay(
        tmp_path: Path, plant_fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    from testbench.cli import main

    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.format(plant=plant_fmus["fmi2"]))
    spec = load_campaign(path)
    out = tmp_path / "out"
    res = run_campaign(spec, out, workers=2, progress=False, keep_timeseries="none")
    assert res.n_ok == spec.n_runs == 2
    recs = RunStore(out).load()
    counts = []
    for i, rec in recs.items():
        s = rec["summary"]
        assert s["control_path"] == "CanPath"
        faults = s["can"]["faults"]
        assert faults["config"]["seed"] == rec["seed"] == spec.run(i).seed
        assert faults["config"]["loss"] == 0.15 and faults["config"]["burst"] == 3
        c = faults["counts"]
        assert c["to_ecu"]["lost"] > 0 and c["from_ecu"]["burst_lost"] > 0
        counts.append(c)
        # keep_timeseries none: neither the time series nor the bus log was written
        assert sorted(p.name for p in Path(rec["run_dir"]).iterdir()) == ["scenario.toml",
                                                                          "summary.json"]
    assert counts[0] != counts[1]  # each run draws its faults from its own seed
    # the report's replay command: the run's scenario file (its [can] table holds the faults
    # and their seed) on the same CAN path
    rec = recs[1]
    cmd = replay_commands(rec, spec, out)
    assert cmd["bench_is_exact"]
    argv = shlex.split(cmd["bench"])
    assert argv[argv.index("--bus") + 1] == "local"
    assert main([*argv[1:], "--quiet"]) == 0
    capsys.readouterr()
    replay_dir = Path(argv[argv.index("--out") + 1])
    replayed = json.loads((replay_dir / "summary.json").read_text())
    assert physics_view(replayed) == physics_view(rec["summary"])
    assert (replay_dir / "sbw.log").exists()
