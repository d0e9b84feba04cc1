"""The paper's slalom on the bench over the CAN path (virtual bus, in-process ECU, lockstep):
the GCMPC keeps its own road-wheel rate under the ECU's safety monitor, so the monitor never
rate-limits it, and the robust yaw-rate bound holds (it did not when the monitor clipped the
command: the applied force was not the planned one).

The bench's ``path_*`` columns carry the ECU status's mode, intervention and E2E counters but
not ``St_RateLimited``; the flag is read from the CAN log the path writes (``sbw.log``, candump
format), decoded with the project's DBC: ``St_RateLimited`` of every ``SBW_EcuStatus`` and
``Cmd_RateLimited`` of every ``SBW_RoadWheelCmd``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cantools
import numpy as np
import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.steering_limits import rate_limit
from testbench.cli import make_path_factory
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

DBC = Path(__file__).resolve().parents[1] / "can_dbc" / "sbw.dbc"
SEEDS = (0, 1)


def decode_flags(log: Path) -> dict[str, list[int]]:
    """Per frame: St_RateLimited / St_Mode of SBW_EcuStatus, Cmd_RateLimited of the command."""
    db = cantools.database.load_file(str(DBC))
    st, cmd = db.get_message_by_name("SBW_EcuStatus"), db.get_message_by_name("SBW_RoadWheelCmd")
    out: dict[str, list[int]] = {"St_RateLimited": [], "St_Mode": [], "Cmd_RateLimited": []}
    for line in log.read_text().splitlines():
        fid_s, data = line.split()[2].split("#")
        fid = int(fid_s, 16)
        if fid == st.frame_id:
            sig = st.decode(bytes.fromhex(data), decode_choices=False)
            out["St_RateLimited"].append(int(sig["St_RateLimited"]))
            out["St_Mode"].append(int(sig["St_Mode"]))
        elif fid == cmd.frame_id:
            sig = cmd.decode(bytes.fromhex(data), decode_choices=False)
            out["Cmd_RateLimited"].append(int(sig["Cmd_RateLimited"]))
    return out


@pytest.fixture(scope="module")
def can_runs(plant_fmus, tmp_path_factory):
    sc = load_scenario("slalom")
    root = tmp_path_factory.mktemp("slalom-can-rate")
    factory = make_path_factory("virtual", None, False)
    runs = {}
    for seed in SEEDS:
        ctrl = make_controller("gcmpc", deadline=None)  # no load-dependent compute budget
        res = run_bench(sc, root / f"s{seed}", plant_fmus["fmi2"], controller=ctrl,
                        seed=seed, path_factory=factory)
        runs[seed] = (res, ctrl)
    return runs


@pytest.mark.parametrize("seed", SEEDS)
def test_monitor_never_rate_limits_the_gcmpc_over_can(can_runs, seed):
    res, ctrl = can_runs[seed]
    assert res.ok, res.summary.get("error")
    flags = decode_flags(res.out_dir / "sbw.log")
    assert len(flags["St_Mode"]) >= 1000
    assert flags["St_Mode"][0] == 0  # the wake-up cycle (Init)
    assert all(m == 1 for m in flags["St_Mode"][1:])  # then Active throughout
    assert sum(flags["St_RateLimited"]) == 0
    assert sum(flags["Cmd_RateLimited"]) == 0
    assert ctrl.rate_stats["guard"] == 0, ctrl.rate_stats  # the MPC's own bound sufficed
    ts = read_timeseries(res.out_dir / "timeseries.csv")
    # the applied command (decoded, 0.01 deg LSB) under the monitor's table, with 10 % margin
    # minus the quantization (two half LSBs)
    da = np.diff(np.asarray(ts["delta_applied"]))
    lim = np.array([rate_limit(v) for v in np.asarray(ts["vx"])[1:]]) * 0.02
    assert np.all(np.abs(da) <= 0.9 * lim + np.radians(0.01) + 1e-9)
    assert np.max(np.abs(da) / lim) > 0.8  # the bound is really used


@pytest.mark.parametrize("seed", SEEDS)
def test_robust_yaw_rate_bound_holds_over_can(can_runs, seed):
    res, _ctrl = can_runs[seed]
    s = json.loads((res.out_dir / "summary.json").read_text())
    assert s["max_abs_r_over_r_max"]["robust"] <= 1.0
    assert s["max_abs_alpha_r_over_peak"]["true"] < 1.0
    assert set(s["status_counts"]) <= {"optimal", "soft"}
