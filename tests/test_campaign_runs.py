"""Campaigns on the plant FMU: process pool vs Dask LocalCluster, kill and resume, failures,
the report against the saved summaries."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from gcmpc_fmu.controllers import available_controllers
from testbench.campaign.report import METRICS, compute_report, replay_commands, write_report
from testbench.campaign.runner import run_campaign
from testbench.campaign.spec import load_campaign
from testbench.campaign.store import RunStore, physics_view

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = ["none"] + (["gcmpc"] if "gcmpc" in available_controllers() else [])


def _write_campaign(path: Path, plant: Path, extra: str = "") -> Path:
    ctrls = ", ".join(f'"{c}"' for c in CONTROLLERS)
    path.write_text(f"""
[campaign]
name = "ci"
seed = 11
runs_per_cell = 2
controllers = [{ctrls}]
friction = [1.0, 0.8]
plant = "{plant}"

[[maneuvers]]
scenario = "slalom"
duration = 1.5

[[maneuvers]]
scenario = "sine_with_dwell"
duration = 3.0

[[tires]]
variation = "uniform"
correlation_time = 0.3

[[tires]]
variation = "switching"
dwell = 0.4
{extra}
""")
    return path


@pytest.fixture(scope="session")
def campaign_file(tmp_path_factory: pytest.TempPathFactory, plant_fmus: dict[str, Path]) -> Path:
    return _write_campaign(tmp_path_factory.mktemp("camp") / "ci.toml", plant_fmus["fmi2"])


@pytest.fixture(scope="session")
def pool_run(campaign_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pool")
    res = run_campaign(load_campaign(campaign_file), out, workers=2, progress=False)
    assert res.n_failed == 0 and res.n_ok == res.n_runs
    write_report(load_campaign(campaign_file), out, figures=True)
    return out


def _physics(out: Path) -> dict[int, dict[str, Any]]:
    return {i: physics_view(r["summary"]) for i, r in RunStore(out).load().items()}


def _strip(o: Any) -> Any:
    """A report without its timing figures and folder-dependent replay commands."""
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if k not in ("timing", "replay")}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


def test_pool_and_dask_give_identical_runs(campaign_file: Path, pool_run: Path,
                                           tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    spec = load_campaign(campaign_file)
    res = run_campaign(spec, tmp_path, workers=2, dask="local", progress=False)
    assert res.n_ok == spec.n_runs
    a, b = _physics(pool_run), _physics(tmp_path)
    assert set(a) == set(b) == set(range(spec.n_runs))
    for i in a:
        assert a[i] == b[i], f"run {i} differs between the process pool and Dask"
    # and each run equals a fresh single replay of it
    from testbench.campaign.runner import replay_run

    i = spec.n_runs - 1
    assert physics_view(replay_run(spec, i, tmp_path / "replay")) == a[i]


def test_killed_campaign_resumes_to_the_same_report(campaign_file: Path, pool_run: Path,
                                                    tmp_path: Path) -> None:
    spec = load_campaign(campaign_file)
    out = tmp_path / "out"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbench.cli", "campaign", str(campaign_file), "--out", str(out),
         "--workers", "1", "--quiet", "--no-report"],
        cwd=REPO, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    target = spec.n_runs // 3
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            runs = out / "runs.jsonl"
            if runs.exists() and len(runs.read_text().splitlines()) >= target:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its pool worker
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:] \
        if proc.stderr else ""
    before = RunStore(out).load()
    assert target <= len(before) < spec.n_runs
    res = run_campaign(spec, out, workers=2, resume=True, progress=False)
    assert res.n_skipped == len(before) and res.n_done == spec.n_runs - len(before)
    lines = [json.loads(ln) for ln in (out / "runs.jsonl").read_text().splitlines()
             if ln.strip().endswith("}")]
    indices = [ln["index"] for ln in lines]
    assert sorted(indices) == list(range(spec.n_runs))  # nothing redone, nothing missing
    assert _strip(compute_report(spec, out)) == _strip(compute_report(spec, pool_run))
    with pytest.raises(Exception, match="--resume"):
        run_campaign(spec, out, workers=1, progress=False)


def test_failed_runs_are_recorded_and_the_rest_complete(plant_fmus: dict[str, Path],
                                                        tmp_path: Path) -> None:
    f = tmp_path / "fail.toml"
    f.write_text(f"""
[campaign]
name = "fail"
seed = 1
runs_per_cell = 2
controllers = ["none"]
plant = "{plant_fmus['fmi2']}"

[[maneuvers]]
scenario = "step_steer"
duration = 1.0

[[maneuvers]]
scenario = "slalom"
name = "slalom-broken-plant"
duration = 1.0
plant = "{tmp_path / 'missing.fmu'}"

[[maneuvers]]
scenario = "slalom"
name = "slalom-bad-controller-config"
duration = 1.0

[controller_config.none]
""")
    out = tmp_path / "out"
    from testbench.cli import main

    rc = main(["campaign", str(f), "--out", str(out), "--workers", "2", "--quiet",
               "--no-figures"])
    assert rc == 1  # some runs failed
    recs = RunStore(out).load()
    assert len(recs) == 6
    bad = {i: r for i, r in recs.items() if r["status"] == "failed"}
    assert {r["maneuver"] for r in bad.values()} == {"slalom-broken-plant"}
    assert all("plant FMU not found" in r["error"] and "missing.fmu" in r["error"]
               for r in bad.values())
    assert all(r["status"] == "ok" for i, r in recs.items() if i not in bad)
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["runs_failed"] == 2 and {x["index"] for x in rep["failures"]} == set(bad)
    assert "plant FMU not found" in (out / "report" / "report.md").read_text()


def test_report_counts_match_the_saved_summaries(campaign_file: Path, pool_run: Path) -> None:
    """Recount violations from runs/*/summary.json (the worker-written files, not runs.jsonl)."""
    rep = json.loads((pool_run / "report" / "report.json").read_text())
    spec = load_campaign(campaign_file)
    counts: dict[tuple[str, str, str, str], int] = {}
    totals: dict[tuple[str, str], int] = {}
    for i in range(spec.n_runs):
        run = spec.run(i)
        s = json.loads((pool_run / "runs" / f"{i:05d}" / "summary.json").read_text())
        assert s["seed"] == run.seed and s["controller"] == run.controller
        totals[(run.controller, run.maneuver)] = totals.get((run.controller, run.maneuver), 0) + 1
        for m, key in METRICS.items():
            for kind in ("robust", "true"):
                v = s[key][kind]
                k = (run.controller, run.maneuver, m, kind)
                counts[k] = counts.get(k, 0) + int(v is not None and v > 1.0)
    assert len(rep["groups"]) == len(totals)
    for g in rep["groups"]:
        assert g["runs"] == totals[(g["controller"], g["maneuver"])]
        for m in METRICS:
            for kind in ("robust", "true"):
                assert g["violations"][m][kind]["violations"] == \
                    counts[(g["controller"], g["maneuver"], m, kind)]
    # the pass-through sine with dwell at 6.5 A saturates the rear axle: the report sees it
    g = next(g for g in rep["groups"]
             if g["controller"] == "none" and g["maneuver"] == "sine_with_dwell")
    assert g["violations"]["rear_slip"]["true"]["rate"] >= 0.5
    md = (pool_run / "report" / "report.md").read_text()
    assert "gcmpc-bench run" in md and "--seed" in md
    assert list((pool_run / "report" / "figures").glob("margins-*.png"))
    assert list((pool_run / "report" / "figures").glob("worst-*.png"))
    # the printed replay command of a worst run reproduces it
    w = next((x for x in g["worst"] if x["replay"]["bench_is_exact"]), g["worst"][0])
    from testbench.cli import main

    cmd = w["replay"]["bench"].split()[1:]
    assert main(cmd) == 0
    out = Path(cmd[cmd.index("--out") + 1])
    again = json.loads((out / "summary.json").read_text())
    orig = RunStore(pool_run).load()[w["index"]]["summary"]
    # same motion (tracking errors); the ratios too when the replay is the same setup (the
    # saved scenario carries the friction level to the plant and to the bench's limits)
    kinds = ("robust", "true") if w["replay"]["bench_is_exact"] else ()
    assert kinds or w["friction"] != 1.0
    for key in METRICS.values():
        for kind in kinds:
            want = orig[key][kind]
            assert again[key][kind] == (None if want is None else pytest.approx(want, rel=1e-12))
    assert again["tracking_rms"] == pytest.approx(orig["tracking_rms"], rel=1e-12)
    if "gcmpc" not in CONTROLLERS:
        return
    # a GCMPC run on the reduced friction, not told by the campaign's default (#14): its
    # saved scenario says so, and the printed command replays it exactly
    rec = next(r for r in RunStore(pool_run).load().values()
               if r["controller"] == "gcmpc" and r["friction"] != 1.0)
    assert rec["friction_told"] is False
    cmd = replay_commands(rec, spec, pool_run)["bench"].split()[1:]
    assert main(cmd) == 0
    again = json.loads((Path(cmd[cmd.index("--out") + 1]) / "summary.json").read_text())
    assert again["setup"]["friction_known"] is False
    for key in [*METRICS.values(), "tracking_rms", "friction_estimate", "model_validity",
                "status_counts"]:
        assert again.get(key) == rec["summary"].get(key), key
