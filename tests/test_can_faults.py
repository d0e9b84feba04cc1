"""Fault injection on the CAN path: deterministic per seed, what was injected is recorded, and
the GCMPC slalom keeps its envelope under loss without a single Fault episode at 5 %.

The full matrix (seeds 0-2; 5 % and 20 % loss, bursts of 3, 20 % delay) is
``python -m testbench.perf can -- --fault-matrix``; CI runs a representative subset.
"""

from __future__ import annotations

import can
import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.can.faults import FaultConfig, FaultInjector
from gcmpc_fmu.can.transport import BusConfig, make_bus
from testbench.cli import main as bench_main
from testbench.cli import make_path_factory
from testbench.scenario import load_scenario, scenario_from_dict


def _traffic(cfg: FaultConfig, cycles: int = 200) -> tuple[list[list[int]], dict]:
    bc = BusConfig().resolved()
    tx_bus, rx_bus = make_bus(bc), make_bus(bc)
    inj = FaultInjector(cfg, 0.02)
    tx = inj.wrap(tx_bus, "to_ecu")
    seen = []
    try:
        for k in range(cycles):
            inj.tick()
            for i in range(3):
                tx.send(can.Message(arbitration_id=0x100 + i, data=bytes([k % 256]),
                                    is_extended_id=False))
            got, msg = [], rx_bus.recv(timeout=0.0)
            while msg is not None:
                got.append(msg.data[0])
                msg = rx_bus.recv(timeout=0.0)
            seen.append(got)
    finally:
        tx_bus.shutdown()
        rx_bus.shutdown()
    return seen, inj.summary()


def test_injection_is_deterministic_per_seed_and_counted() -> None:
    cfg = FaultConfig(loss=0.2, delay=0.2, seed=5)
    a, sa = _traffic(cfg)
    b, sb = _traffic(cfg)
    c, _ = _traffic(FaultConfig(loss=0.2, delay=0.2, seed=6))
    assert a == b and sa == sb and a != c
    n = sa["counts"]["to_ecu"]
    assert n["sent"] == 600 and 0.1 < n["lost"] / 600 < 0.3 and n["delayed"] > 40
    received = sum(len(x) for x in a)
    # every delayed frame arrives, except those delayed in the last cycle (still pending)
    assert 600 - n["lost"] - 3 <= received <= 600 - n["lost"]
    # a delayed frame comes one cycle late, before that cycle's own frames (order kept)
    for got in a:
        assert got == sorted(got)


def test_bursts_lose_every_frame_of_n_cycles_each_second() -> None:
    seen, s = _traffic(FaultConfig(burst=3), cycles=160)
    empty = [k for k, got in enumerate(seen) if not got]
    assert empty == [50, 51, 52, 100, 101, 102, 150, 151, 152]
    assert s["counts"]["to_ecu"]["burst_lost"] == 27


def test_direction_filter() -> None:
    seen, s = _traffic(FaultConfig(loss=1.0, direction="from_ecu"), cycles=10)
    assert all(len(got) == 3 for got in seen) and s["counts"]["to_ecu"]["lost"] == 0


def test_bad_fault_settings_are_refused() -> None:
    for kw in ({"loss": 1.5}, {"delay": -0.1}, {"burst": -1}, {"direction": "sideways"}):
        with pytest.raises(ValueError):
            FaultConfig(**kw)
    with pytest.raises(ValueError, match="unknown CAN fault"):
        FaultConfig.from_mapping({"los": 0.1})


def test_scenario_can_table_and_cli_options(tmp_path, capsys) -> None:
    sc = scenario_from_dict({"scenario": {"name": "x", "duration": 1.0, "step": 0.02},
                             "initial": {"vx": 10.0}, "can": {"loss": 0.05, "seed": 3}})
    assert sc.can == {"loss": 0.05, "seed": 3}
    assert bench_main(["run", "--bus", "none", "--can-loss", "0.05", "--out",
                       str(tmp_path / "x")]) == 2
    assert "needs a CAN bus" in capsys.readouterr().err
    assert bench_main(["run", "--can-loss", "2", "--out", str(tmp_path / "y")]) == 2


@pytest.fixture(scope="module")
def lossy_runs(plant_fmus, tmp_path_factory):
    sc = load_scenario("slalom")
    root = tmp_path_factory.mktemp("can-faults")
    out = {}
    for name, settings, seed in (("loss5", {"loss": 0.05, "seed": 0}, 0),
                                 ("loss20", {"loss": 0.2, "seed": 1}, 1)):
        factory = make_path_factory("virtual", None, False, "inprocess", settings)
        out[name] = run_bench(sc, root / name, plant_fmus["fmi2"], "gcmpc", seed=seed,
                              path_factory=factory)
    return out


@pytest.mark.parametrize("name", ["loss5", "loss20"])
def test_slalom_keeps_the_envelope_under_loss(lossy_runs, name) -> None:
    res = lossy_runs[name]
    assert res.ok, res.summary.get("error")
    s = res.summary
    assert s["max_abs_r_over_r_max"]["robust"] <= 1.0
    assert s["max_abs_alpha_r_over_peak"]["true"] < 1.0
    assert s["max_abs_alpha_f_over_peak"]["true"] < 1.0
    can_s = s["can"]
    inj = can_s["faults"]
    assert inj["config"]["loss"] in (0.05, 0.2)
    lost = inj["counts"]["to_ecu"]["lost"] + inj["counts"]["from_ecu"]["lost"]
    assert lost > 0.6 * inj["config"]["loss"] * (inj["counts"]["to_ecu"]["sent"]
                                                 + inj["counts"]["from_ecu"]["sent"])
    # every lost car-side frame shows up as a cycle without data at the ECU
    e2e = can_s["ecu"]["e2e"]
    assert sum(e["no_new_data"] for e in e2e.values()) > 0
    assert can_s["ecu"]["episodes"].get("DEGRADED", 0) > 0
    if name == "loss5":
        assert can_s["ecu"]["episodes"].get("FAULT", 0) == 0
