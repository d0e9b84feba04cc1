"""Campaign files: enumeration, seeds, overrides, friction, errors; the run store."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from gcmpc_fmu.controller import PassThrough
from testbench.campaign.spec import CampaignError, campaign_from_dict, friction_told
from testbench.campaign.store import RunStore

BASE = {
    "campaign": {"name": "t", "seed": 42, "runs_per_cell": 3, "controllers": ["none", "nominal"],
                 "speeds": [10.0, 20.0], "friction": [1.0, 0.6]},
    "maneuvers": [{"scenario": "slalom", "duration": 2.0},
                  {"scenario": "double_lane_change", "distance": 90.0}],
    "tires": [{"variation": "uniform", "correlation_time": 0.3},
              {"variation": "switching", "dwell": 0.25}, {"variation": "vertex"}],
}


def test_enumeration_covers_the_product_once() -> None:
    spec = campaign_from_dict(BASE)
    assert spec.n_runs == 2 * 3 * 2 * 2 * 3 * 2
    runs = spec.runs()
    seen = {(r.maneuver, r.tire, r.speed, r.friction, r.replicate, r.controller) for r in runs}
    expected = set(itertools.product(
        ["slalom", "double_lane_change"],
        ["uniform(Tc=0.3s)", "switching(0.25s)", "vertex"], [10.0, 20.0], [1.0, 0.6],
        range(3), ["none", "nominal"]))
    assert seen == expected and len(runs) == len(expected)
    with pytest.raises(IndexError):
        spec.run(spec.n_runs)


def test_seeds_from_campaign_seed_and_index() -> None:
    spec = campaign_from_dict(BASE)
    again = campaign_from_dict(json.loads(json.dumps(BASE)))
    for i in (0, 1, 7, spec.n_runs - 1):
        ss = np.random.SeedSequence(42, spawn_key=(i // 2,))
        assert spec.run(i).seed == int(ss.generate_state(1, dtype=np.uint32)[0])
        assert again.run(i) == spec.run(i)  # rebuilt from (campaign, index) alone
    seeds = [spec.run(i).seed for i in range(0, spec.n_runs, 2)]
    assert len(set(seeds)) == len(seeds)  # one tire realization per sample
    assert spec.run(4).seed == spec.run(5).seed  # controllers share it (common random numbers)
    other = campaign_from_dict({**BASE, "campaign": {**BASE["campaign"], "seed": 43}})
    assert other.run(0).seed != spec.run(0).seed


def test_overrides_reach_the_scenario() -> None:
    spec = campaign_from_dict(BASE)
    r = next(r for r in spec.runs() if r.maneuver == "double_lane_change" and r.speed == 20.0
             and r.friction == 0.6 and r.tire.startswith("uniform"))
    sc = r.scenario
    assert sc.vx0 == 20.0
    assert sc.duration == pytest.approx(4.5)  # 90 m at 20 m/s, on the 20 ms grid
    assert sc.tire_variation == "uniform" and sc.tire_hold == pytest.approx(0.4)  # 4 Tc / 3
    assert sc.friction == pytest.approx(0.6) and "mu" not in sc.plant_parameters
    s = next(r for r in spec.runs() if r.tire.startswith("switching")).scenario
    assert s.tire_variation == "switching" and s.tire_hold == 0.25
    one = next(r for r in spec.runs() if r.friction == 1.0)
    assert one.scenario.friction == 1.0


def test_friction_told_to_model_based_controllers(monkeypatch: pytest.MonkeyPatch) -> None:
    from gcmpc_fmu import controllers as ctrl_mod
    from gcmpc_fmu.vehicle import VehicleParams

    monkeypatch.setattr(ctrl_mod, "_REGISTRY", dict(ctrl_mod._REGISTRY))  # no leak to others
    seen: list[object] = []

    def model_based(vehicle: VehicleParams | None = None, **config: object) -> PassThrough:
        seen.append(vehicle)
        return PassThrough()

    ctrl_mod.register_controller("test-model", model_based, takes_vehicle=True)
    ctrl_mod.register_controller("test-plain", lambda **config: PassThrough())
    assert friction_told("test-model") is True
    assert friction_told("test-model", "never") is False
    assert friction_told("test-plain") is None
    assert friction_told("none") is None
    assert friction_told("gcmpc") is True and friction_told("nominal") is True
    # the vehicle reaches only the model-based factory
    ctrl_mod.make_controller("test-model", vehicle=VehicleParams(mu=0.6))
    ctrl_mod.make_controller("test-plain", vehicle=VehicleParams(mu=0.6))
    assert len(seen) == 1 and seen[0].mu == pytest.approx(0.6)
    data = {**BASE, "campaign": {**BASE["campaign"], "controllers": ["test-model", "test-plain"],
                                 "friction_to_controller": "auto"}}
    spec = campaign_from_dict(data)
    runs = [r for r in spec.runs() if r.friction == 0.6][:2]
    assert runs[0].friction_told and runs[0].scenario.friction == pytest.approx(0.6)
    assert runs[0].scenario.friction_known
    assert runs[1].friction_told is None


def test_campaign_default_friction_unknown_and_saved_in_the_run_scenario(tmp_path: Path) -> None:
    """#14: a campaign does not tell the friction unless it says "auto"; the run's saved
    scenario carries that (and a wet patch), so `gcmpc-bench run` of it builds the same setup."""
    from testbench.campaign.spec import scenario_toml
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    data = {**BASE, "campaign": {**BASE["campaign"], "controllers": ["gcmpc"]},
            "maneuvers": [{"scenario": "slalom_wet_patch", "duration": 2.0}]}
    spec = campaign_from_dict(data)
    assert spec.friction_to_controller == "never"
    run = next(r for r in spec.runs() if r.friction == 0.6)
    assert run.friction_told is False and not run.scenario.friction_known
    path = tmp_path / "scenario.toml"
    path.write_text(scenario_toml(run.scenario))
    back = load_scenario(path)
    assert not back.friction_known and back.friction == pytest.approx(0.6)
    assert back.friction_patches == run.scenario.friction_patches == ((8.5, 11.5, 0.6),)
    from testbench.bundled_plant import default_plant

    plant = default_plant()  # the setups only: no run
    a = build_setup(run.scenario, plant, "gcmpc", tell_friction=False).as_dict()
    b = build_setup(back, plant, "gcmpc").as_dict()
    assert a["controller_vehicle"] == b["controller_vehicle"]
    assert a["controller_vehicle"]["mu"] == pytest.approx(a["vehicle"]["mu"] / 0.6)


@pytest.mark.parametrize("patch, message", [
    ({"maneuvers": []}, "at least one"),
    ({"maneuvers": [{"scenario": "nope"}]}, "not found"),
    ({"maneuvers": [{"scenario": "slalom", "speed": 3}]}, "unknown field"),
    ({"maneuvers": [{"scenario": "slalom"}, {"scenario": "slalom"}]}, "distinct"),
    ({"maneuvers": [{"scenario": "slalom", "driver": {"bogus": 1}}]}, "driver"),
    ({"tires": [{"variation": "sometimes"}]}, "variation"),
    ({"tires": [{"variation": "uniform", "correlation_time": -1}]}, "correlation_time"),
    ({"campaign": {"runs_per_cell": 0}}, "runs_per_cell"),
    ({"campaign": {"friction": [0.0]}}, "friction"),
    ({"campaign": {"seed": "x"}}, "seed"),
    ({"campaign": {"interface": "no-such.toml"}}, r"interface: .*no-such.toml not found"),
    ({"controller_config": {"gcmpc": {}}}, "controller_config"),
    ({"extra": {}}, "unknown table"),
    ({"can": {"loss": 0.1}}, "need a CAN path"),
    ({"campaign": {"bus": "socketcan"}}, "in-process CAN interface"),
    ({"campaign": {"bus": "local"}, "can": {"loss": 2.0}}, "probability"),
    ({"campaign": {"bus": "local"}, "can": {"jitter": 1}}, "unknown CAN"),
    ({"campaign": {"bus": "local"}, "can": {"mode": "realtime"}}, "belong to the run setup"),
])
def test_bad_campaigns_name_the_problem(patch: dict, message: str) -> None:
    data = {**BASE, **patch}
    with pytest.raises(CampaignError, match=message):
        campaign_from_dict(data)


def test_can_settings_and_the_fault_seed_reach_each_run() -> None:
    data = {**BASE, "campaign": {**BASE["campaign"], "bus": "local"},
            "can": {"loss": 0.1, "burst": 2}}
    runs = campaign_from_dict(data).runs()[:4]
    for r in runs:
        assert r.bus == "local"
        assert r.scenario.can == {"seed": r.seed, "loss": 0.1, "burst": 2}
        assert r.describe()["can"] == r.scenario.can
    fixed = campaign_from_dict({**data, "can": {"loss": 0.1, "seed": 7}}).run(3)
    assert fixed.scenario.can["seed"] == 7
    plain = campaign_from_dict(BASE).run(0)
    assert plain.bus == "none" and plain.scenario.can == {}


def test_store_torn_lines_last_record_wins_and_folder_checks(tmp_path: Path) -> None:
    spec = campaign_from_dict(BASE)
    store = RunStore(tmp_path)
    assert store.open(spec, resume=False) == {}
    store.append({"index": 3, "status": "failed"})
    with store.runs_path.open("a") as fh:
        fh.write('{"index": 4, "status": "o')  # a writer killed mid-line
    store.append({"index": 3, "status": "ok", "x": float("nan")})
    recs = store.load()
    assert set(recs) == {3} and recs[3]["status"] == "ok" and recs[3]["x"] is None
    with pytest.raises(CampaignError, match="--resume"):
        RunStore(tmp_path).open(spec, resume=False)
    assert set(RunStore(tmp_path).open(spec, resume=True)) == {3}
    other = campaign_from_dict({**BASE, "campaign": {**BASE["campaign"], "seed": 1}})
    with pytest.raises(CampaignError, match="fingerprint"):
        RunStore(tmp_path).open(other, resume=True)
