"""The falsifier: its search space and spec, the ``schedule`` tire variation, and a small search
on the plant FMU that finds a violating run, resumes, and whose worst run ``gcmpc-bench run``
replays bit for bit."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.campaign.spec import scenario_toml
from testbench.campaign.store import RunStore, physics_view
from testbench.falsify.space import FalsifyError, SearchSpace, TireSpace
from testbench.falsify.spec import falsify_from_dict, load_falsify
from testbench.scenario import load_scenario
from testbench.tire_variation import SCALE_ROLES, TireVariation, half_widths

SEED = 3


def _spec_dict(**search: object) -> dict[str, object]:
    return {"falsify": {"controllers": ["none"]},
            "maneuvers": [{"scenario": "slalom", "duration": 1.0}],
            "search": search or {"friction": [0.9, 1.1]}}


def test_unknown_and_unsupported_dimensions_are_refused() -> None:
    with pytest.raises(FalsifyError, match=r"can\.loss, can\.delay"):
        falsify_from_dict(_spec_dict(can={"seed": [0.0, 9.0]}))
    with pytest.raises(FalsifyError, match=r"can.loss: the range must lie in \[0, 1\]"):
        falsify_from_dict(_spec_dict(can={"loss": [0.0, 1.2]}))
    with pytest.raises(FalsifyError, match="need a CAN path"):
        falsify_from_dict({**_spec_dict(can={"loss": [0.0, 0.2]}),
                           "falsify": {"controllers": ["none"], "bus": "none"}})
    with pytest.raises(FalsifyError, match="give each in one place"):
        falsify_from_dict({**_spec_dict(can={"loss": [0.0, 0.2]}), "can": {"loss": 0.1}})
    with pytest.raises(FalsifyError, match="unknown search dimension 'wind'"):
        falsify_from_dict(_spec_dict(wind=[0.0, 1.0]))
    with pytest.raises(FalsifyError, match=r"\[lo, hi\]"):
        falsify_from_dict(_spec_dict(friction=[1.1, 0.9]))
    with pytest.raises(FalsifyError, match="amplitude_deg"):
        falsify_from_dict(_spec_dict(driver={"amplitude_deg": ["a", "b"]}))
    with pytest.raises(FalsifyError, match="margins"):
        falsify_from_dict({**_spec_dict(), "falsify": {"margins": ["yaw"]}})


def test_tire_space_stays_in_the_box_and_vertex_mode_hits_vertices() -> None:
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    box = UncertaintyBox(C=0.2, mu=0.1, R_mu=0.1)
    w = half_widths(box)
    for mode in ("piecewise", "vertex"):
        ts = TireSpace(mode, 3)
        for _ in range(50):
            u = rng.uniform(size=len(ts.names))
            sch = ts.schedule(u, 4.0, box)
            t = np.array(sch["times"])
            assert t[0] == 0.0 and np.all(np.diff(t) >= 0.0) and t[-1] <= 4.0
            s = np.array(sch["scales"])
            assert s.shape == (3, 6) and np.all(np.abs(s - 1.0) <= w + 1e-15)
            if mode == "vertex":
                assert np.allclose(np.abs(s - 1.0), w, rtol=0.0, atol=1e-15)
            tv = TireVariation(box, 4.0, "schedule", schedule=sch)
            for k, tk in enumerate(t):  # row k in force from t_k (the last of equal times)
                last = int(np.flatnonzero(t == tk)[-1])
                assert list(tv.scales(tk).values()) == list(s[last])
                del k
    space = SearchSpace((), TireSpace("piecewise", 1))
    with pytest.raises(FalsifyError):
        space.check(np.zeros(3))


def test_schedule_variation_is_checked_and_round_trips_through_the_scenario_file(
        tmp_path: Path) -> None:
    box = UncertaintyBox()
    with pytest.raises(ValueError, match="inside the box"):
        TireVariation(box, 2.0, "schedule", schedule={"times": [0.0], "scales": [[1.5] * 6]})
    with pytest.raises(ValueError, match="start at 0"):
        TireVariation(box, 2.0, "schedule", schedule={"times": [0.1], "scales": [[1.0] * 6]})
    with pytest.raises(ValueError, match="needs times"):
        TireVariation(box, 2.0, "schedule")
    sch = {"times": [0.0, 0.7300000000000001, 1.2],
           "scales": [[1.0 + 0.1 * (-1) ** k * (i + 1) / 6 for i in range(6)] for k in range(3)]}
    sc = load_scenario("slalom").with_overrides(tire_variation="schedule", tire_schedule=sch)
    path = tmp_path / "s.toml"
    path.write_text(scenario_toml(sc))
    back = load_scenario(path)
    assert back.tire_schedule == sch
    a, b = sc.tires(0), back.tires(123)  # the seed plays no part
    for t in np.arange(0.0, 2.0, 0.02):
        assert a.scales(t) == b.scales(t)
    assert a.scales(0.74) == dict(zip(SCALE_ROLES, sch["scales"][1], strict=True))


def test_decode_is_the_linear_map_and_friction_is_on_its_grid() -> None:
    spec = falsify_from_dict({**_spec_dict(friction=[0.5, 0.8], speed=[8.0, 12.0]),
                              "tires": {"mode": "nominal"}})
    p = spec.space.decode(np.array([0.333, 0.25]))
    assert p["friction"] == pytest.approx(0.6) and p["speed"] == pytest.approx(9.0)
    run = spec.run(spec.searches[0], "search", 0, np.array([1.0, 0.5]))
    assert run.friction == pytest.approx(0.8) and run.speed == 10.0
    # the friction level goes into the scenario's [tires] friction; the run setup applies it
    assert run.scenario.friction == pytest.approx(0.8) and "mu" not in run.scenario.plant_parameters


FALSIFY_TOML = """
[falsify]
name = "ci"
seed = {seed}
budget = 12
controllers = ["nominal"]
popsize = 4
plant = "{plant}"
worst = 1

[[maneuvers]]
scenario = "slalom"
duration = 3.0

[tires]
mode = "piecewise"
segments = 2

[search]
friction = [0.9, 1.1]
driver = {{ amplitude_deg = [2.0, 9.0] }}
"""


@pytest.mark.slow
def test_falsifier_finds_a_violation_of_the_nominal_mpc_resumes_and_replays(
        tmp_path: Path, plant_fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """Nominal MPC on a 3 s slalom, amplitude 2..9 deg (the centre of the space, 5.5 deg, keeps
    every margin positive): CMA-ES finds negative robustness within its 12 evaluations."""
    from testbench.cli import main
    from testbench.falsify.report import write_report
    from testbench.falsify.search import run_falsification

    print(f"seed {SEED}")
    path = tmp_path / "f.toml"
    path.write_text(FALSIFY_TOML.format(seed=SEED, plant=plant_fmus["fmi2"]))
    spec = load_falsify(path)
    out = tmp_path / "out"
    centre = spec.run(spec.searches[0], "search", 0, np.full(spec.space.dim, 0.5))
    from testbench.campaign.runner import execute_run

    assert execute_run(centre, str(plant_fmus["fmi2"]), str(tmp_path / "centre"),
                       "none")["robustness"]["min"] > 0.0
    res = run_falsification(spec, out, workers=2, progress=False)[0]
    search, rand = res.phases["search"], res.phases["random"]
    print("search", search.scores, "random", rand.scores)
    assert len(search.scores) == len(rand.scores) == 12
    assert search.best < 0.0, "CMA-ES found no violation in 12 evaluations"
    # every stored score is the stored summary's robustness
    recs = RunStore(out / spec.searches[0].label / "search").load()
    assert [recs[i]["score"] for i in range(12)] == search.scores
    assert all(r["score"] == r["summary"]["robustness"]["min"] for r in recs.values())
    # resume: nothing re-run, same scores; a larger budget continues the same CMA-ES sequence
    again = run_falsification(spec, out, workers=1, progress=False)[0]
    assert again.phases["search"].evaluated == 0 and again.phases["search"].scores == search.scores
    from dataclasses import replace

    more = run_falsification(replace(spec, budget=14), out, workers=1, progress=False,
                             phases=("search",))[0]
    assert more.phases["search"].evaluated == 2
    assert more.phases["search"].scores[:12] == search.scores
    # the report writes the worst run; gcmpc-bench run replays it bit for bit
    md = write_report(spec, out, figures=False)
    rep = json.loads((md.parent / "report.json").read_text())["searches"][0]
    assert rep["phases"]["search"]["min"] == search.best
    worst = rep["worst"][0]
    assert worst["score"] == min(search.best, rand.best) < 0.0
    argv = shlex.split(worst["command"])
    assert argv[:2] == ["gcmpc-bench", "run"]
    assert main([*argv[1:], "--quiet"]) == 0
    capsys.readouterr()
    replayed = json.loads((Path(argv[argv.index("--out") + 1]) / "summary.json").read_text())
    stored = next(r for r in RunStore(out / spec.searches[0].label / worst["phase"]).load()
                  .values() if r["index"] == worst["index"])["summary"]
    assert physics_view(replayed) == physics_view(stored)
    assert replayed["robustness"]["min"] == worst["score"]


def test_cli_refuses_a_bad_can_setting_with_a_clear_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from testbench.cli import main

    path = tmp_path / "can.toml"
    path.write_text('[falsify]\ncontrollers = ["gcmpc"]\n[[maneuvers]]\nscenario = "slalom"\n'
                    '[search]\ncan = { loss = [0.0, 0.3] }\n[can]\nburst = -2\n')
    assert main(["falsify", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[can]" in err and "burst" in err
    assert not (tmp_path / "o").exists()


CAN_TOML = """
[falsify]
name = "ci-can"
seed = {seed}
budget = 12
controllers = ["gcmpc"]
popsize = 4
plant = "{plant}"
margins = ["yaw_rate/robust", "yaw_rate/true", "rear_slip/robust", "rear_slip/true",
           "front_force/true"]
worst = 1

[[maneuvers]]
scenario = "slalom"
duration = 5.0

[tires]
mode = "nominal"

[search]
speed = [10.0, 16.0]
driver = {{ amplitude_deg = [6.0, 18.0] }}
can = {{ loss = [0.0, 1.0], burst = [0, 25] }}
"""
CAN_SEED = 2


@pytest.mark.slow
def test_the_can_fault_search_finds_no_violation_of_the_gcmpc_and_replays_its_worst_run(
        tmp_path: Path, plant_fmus: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """GCMPC on a 5 s slalom (nominal tires) with CAN frame loss and loss bursts searched
    (CMA-ES, 12 evaluations, seed 2): no run leaves the guaranteed envelope. Before the rack's
    hold was bounded by the envelope angle at its own speed and the ECU's clamp took the
    unknown-speed envelope after a motion loss (2026-12-24), the same search found a violating
    run (score -0.085: a burst of lost frames, the handwheel's too, held a slalom angle); the
    faults did happen in the worst run, and ``gcmpc-bench run --bus local`` replays it, fault
    seed included, bit for bit."""
    from testbench.cli import main
    from testbench.falsify.report import write_report
    from testbench.falsify.search import run_falsification

    print(f"seed {CAN_SEED}")
    path = tmp_path / "f.toml"
    path.write_text(CAN_TOML.format(seed=CAN_SEED, plant=plant_fmus["fmi2"]))
    spec = load_falsify(path)
    assert spec.campaign.bus == "local"  # CAN dimensions: the lockstep CAN path by default
    out = tmp_path / "out"
    res = run_falsification(spec, out, workers=2, progress=False, phases=("search",))[0]
    scores = res.phases["search"].scores
    print("search", scores)
    assert len(scores) == 12 and min(scores) >= 0.0, "a CAN-fault run left the envelope"
    md = write_report(spec, out, figures=False, phases=("search",))
    worst = json.loads((md.parent / "report.json").read_text())["searches"][0]["worst"][0]
    assert worst["score"] == min(scores) and worst["bus"] == "local"
    recs = RunStore(out / spec.searches[0].label / "search").load()
    rec = recs[worst["index"]]
    faults = rec["summary"]["can"]["faults"]
    assert faults["config"]["seed"] == rec["seed"] == worst["can"]["seed"]
    assert faults["counts"]["to_ecu"]["lost"] + faults["counts"]["to_ecu"]["burst_lost"] > 0
    # gcmpc-bench run replays the worst run from its scenario file ([can] table, fault seed)
    argv = shlex.split(worst["command"])
    assert argv[argv.index("--bus") + 1] == "local"
    assert main([*argv[1:], "--quiet"]) == 0
    capsys.readouterr()
    replayed = json.loads((Path(argv[argv.index("--out") + 1]) / "summary.json").read_text())
    assert physics_view(replayed) == physics_view(rec["summary"])
    assert spec.objective(replayed) == worst["score"] >= 0.0


def test_diagnosis_separates_the_moving_limit_from_the_enforced_bound(tmp_path: Path) -> None:
    """A yaw rate inside the controller's bound of the previous step but above the bench's limit
    at the new (higher) speed: the diagnosis shows the negative margin and the positive one
    against the bound the command was planned with, and the planning step's status / slack."""
    from testbench.falsify.diagnose import describe, diagnose
    from testbench.results import TimeSeriesWriter

    w = TimeSeriesWriter(tmp_path / "timeseries.csv")
    g, mu = 9.81, 1.0
    for k, (vx, r) in enumerate([(30.0, 0.20), (30.02, 0.30), (30.04, 0.32667)]):
        w.write({"t": 0.02 * k, "vx": vx, "r": r, "r_max_robust": mu * g / vx,
                 "r_max_ctrl": mu * g / vx, "status": "optimal", "slack": 0.0})
    w.close()
    summary = {"model_validity": {"steps": 2, "steps_outside": 1, "max_ratio": 1.5},
               "status_counts": {"optimal": 3}, "slack": {"steps_with_slack": 0}}
    d = diagnose(tmp_path, "yaw_rate/robust", summary)
    assert d is not None and d["index"] == 2
    assert d["margin_value"] < 0.0 < d["margin_vs_previous_limit"]
    assert d["margin_value"] == pytest.approx(1 - 0.32667 * 30.04 / g)
    assert d["margin_vs_previous_limit"] == pytest.approx(1 - 0.32667 * 30.02 / g)
    assert d["planned_by"]["status"] == "optimal" and d["planned_by"]["slack"] == 0.0
    assert "1 of 2 steps outside" in describe(d)
    assert diagnose(tmp_path, "no-such-margin", summary) is None
