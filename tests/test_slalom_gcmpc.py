"""The paper's slalom on the bench (plant FMU, 20 ms master) with the GCMPC and its baselines.

These are the main job's claims: with time-varying tires inside the uncertainty box the GCMPC
keeps the yaw rate, the rear slip and the front force inside their bounds while the unassisted
car leaves them; with no uncertainty it behaves like the nominal MPC.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.uncertain_tire import ZERO_BOX
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

SEEDS = (0, 1, 2)
# No compute budget: a deadline (CPU time) would make a step's answer depend on the machine's
# load; the control law's properties are tested here, the deadline rule in test_das_deadline.py.
EXACT = {"deadline": None}


@pytest.fixture(scope="module")
def slalom():
    return load_scenario("slalom")


@pytest.fixture(scope="module")
def gcmpc_runs(plant_fmus, slalom, tmp_path_factory):
    root = tmp_path_factory.mktemp("slalom-gcmpc")
    return {seed: run_bench(slalom, root / f"s{seed}", plant_fmus["fmi2"], controller="gcmpc",
                            seed=seed, controller_settings=EXACT) for seed in SEEDS}


@pytest.mark.parametrize("seed", SEEDS)
def test_gcmpc_keeps_the_envelope_with_time_varying_tires(gcmpc_runs, seed):
    res = gcmpc_runs[seed]
    assert res.ok, res.summary.get("error")
    ts = read_timeseries(res.out_dir / "timeseries.csv")
    assert len(ts["t"]) == 1000
    # the tires really varied inside the box during the run
    assert np.ptp(ts["Cr_scale"]) > 0.2 and np.ptp(ts["mu_r_scale"]) > 0.1
    r, ar, af = (np.abs(np.asarray(ts[k])) for k in ("r", "alpha_r", "alpha_f"))
    fyf = np.abs(np.asarray(ts["Fyf_des"]))
    print(f"seed={seed}: max |r| / r_max_robust {np.max(r / np.asarray(ts['r_max_robust'])):.4f}, "
          f"|Fyf_des| / Fyf_peak_robust {np.max(fyf / np.asarray(ts['Fyf_peak_robust'])):.4f}, "
          f"|alpha_r| / true peak {np.max(ar / np.asarray(ts['alpha_r_peak_true'])):.4f}, "
          f"|alpha_f| / true peak {np.max(af / np.asarray(ts['alpha_f_peak_true'])):.4f}")
    # No tolerance on any bound (measured at b5eb176, seeds 0-2: r 0.924-0.933 of the robust
    # bound, Fyf_des 0.986-0.990 of its robust limit, rear / front slip 0.51-0.54 / 0.71-0.74
    # of the true peak).
    # yaw rate inside the robust sustainable bound mu_min g / vx at every step
    assert np.all(r <= np.asarray(ts["r_max_robust"]))
    # rear slip inside the peak slip of the tire in force at that instant
    assert np.all(ar <= np.asarray(ts["alpha_r_peak_true"]))
    # front: the desired force inside its robust limit, and the front tire never past its peak
    assert np.all(fyf <= np.asarray(ts["Fyf_peak_robust"]))
    assert np.all(af <= np.asarray(ts["alpha_f_peak_true"]))
    s = json.loads((res.out_dir / "summary.json").read_text())
    assert s["max_abs_r_over_r_max"]["robust"] <= 1.0
    assert s["max_abs_alpha_r_over_peak"]["true"] < 1.0
    assert set(s["status_counts"]) <= {"optimal", "soft"}  # no fallback, no infeasible
    # the speed profile of the paper: 10 m/s + 1 m/s^2 t
    assert np.allclose(ts["vx"], 10.0 + np.asarray(ts["t"]), atol=0.5)


def test_unassisted_car_leaves_the_envelope_in_the_same_runs(plant_fmus, slalom, tmp_path):
    worst = []
    for seed in SEEDS:
        res = run_bench(slalom, tmp_path / f"s{seed}", plant_fmus["fmi2"], controller="none",
                        seed=seed)
        s = res.summary
        worst.append(max(s["max_abs_r_over_r_max"]["true"],
                         s["max_abs_alpha_r_over_peak"]["true"],
                         s["max_abs_alpha_f_over_peak"]["true"]))
    assert min(worst) > 1.0  # for every seed: the scenario is hard, not only the controller good


def test_nominal_mpc_leaves_the_envelope_where_the_gcmpc_keeps_it(plant_fmus, slalom, tmp_path,
                                                                  gcmpc_runs):
    seed = 0
    res = run_bench(slalom, tmp_path, plant_fmus["fmi2"], controller="nominal", seed=seed)
    assert res.ok, res.summary.get("error")
    s = res.summary
    g = gcmpc_runs[seed].summary
    print(f"\nslalom seed={seed} (max ratio to the robust / true limit):")
    for key in ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak"):
        print(f"  {key:28s} nominal {s[key]['robust']:.3f} / {s[key]['true']:.3f}   "
              f"gcmpc {g[key]['robust']:.3f} / {g[key]['true']:.3f}")
    for key in ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak",
                "tracking_rms", "controller_time_ms", "status_counts"):
        assert key in s
    # the nominal MPC is told the nominal tire: its rear-slip bound is the nominal peak, wider
    # than the robust one the bench judges against
    ts = read_timeseries(res.out_dir / "timeseries.csv")
    assert np.all(np.asarray(ts["alpha_r_max_ctrl"]) >= np.asarray(ts["alpha_r_peak_robust"]))
    # ... and so it leaves the envelope on this seed (README: rear slip 1.45 x the true peak),
    # in the same runs in which the GCMPC keeps it (test above)
    ar = np.abs(np.asarray(ts["alpha_r"])) / np.asarray(ts["alpha_r_peak_true"])
    assert s["max_abs_alpha_r_over_peak"]["true"] == pytest.approx(np.max(ar), rel=1e-6)
    assert np.max(ar) > 1.0
    assert g["max_abs_alpha_r_over_peak"]["true"] < 1.0


def test_without_uncertainty_gcmpc_equals_the_nominal_mpc(plant_fmus, slalom, tmp_path):
    # the scenario's box reaches the controller: gcmpc designs for the zero box
    nominal_tires = slalom.with_overrides(tire_variation="nominal", duration=8.0, box=ZERO_BOX)
    a = run_bench(nominal_tires, tmp_path / "g", plant_fmus["fmi2"], controller="gcmpc")
    b = run_bench(nominal_tires, tmp_path / "n", plant_fmus["fmi2"], controller="nominal")
    assert a.ok and b.ok
    ta, tb = (read_timeseries(r.out_dir / "timeseries.csv") for r in (a, b))
    for key, tol in (("r", 0.01), ("vy", 0.02), ("delta_applied", np.radians(0.2))):
        assert np.max(np.abs(np.asarray(ta[key]) - np.asarray(tb[key]))) < tol, key


def test_controller_failure_midway_keeps_the_time_series(plant_fmus, slalom, tmp_path):
    from gcmpc_fmu.controllers import make_controller

    ctrl = make_controller("gcmpc")
    real_step = ctrl.step
    calls = {"n": 0}

    def failing_step(meas, delta_driver):
        calls["n"] += 1
        if calls["n"] == 120:
            raise RuntimeError("injected controller failure")
        return real_step(meas, delta_driver)

    ctrl.step = failing_step  # type: ignore[method-assign]
    res = run_bench(slalom, tmp_path, plant_fmus["fmi2"], controller=ctrl)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not res.ok and "injected controller failure" in s["error"]
    assert len(read_timeseries(tmp_path / "timeseries.csv")["t"]) == 119
