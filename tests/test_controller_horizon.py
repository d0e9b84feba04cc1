"""The exported C controller at other prediction horizons than the paper's N = 15 (issue #19:
N = 7 is the configuration whose C step meets the 30 us target; docs/controller_fmu.md, "The
prediction horizon").

For each N of ``HORIZONS`` the "gcmpc-c" controller ``make_controller("gcmpc-c", deadline=None,
horizon=N)`` (default box, 63 designs; its library compiled into the design cache's ``clib/``
on first use, reused after) runs the bench on the slalom's and on the sine with dwell's
maneuver; every step's inputs are replayed into its Python twin ``make_controller("gcmpc",
deadline=None, horizon=N, **C_SETTINGS)``: the angle within ``TOL_RAD`` = 5e-9 rad and the
same status and reason on every step (tests/test_gcmpc_c_engine.py at N = 15, the other way
round: there the Python run is recorded and replayed into C). The C run's envelope figures
(the bench summary's robust and true ``max_abs_*``: yaw rate, rear slip, front force) stay
below 1, and the C data hold the horizon asked (every exported design's ``N``, and the loaded
library's data fingerprint is the twin's export's).
"""

from __future__ import annotations

import pytest
from _bench_helpers import run_bench

from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.threads import single_blas_thread
from testbench.scenario import load_scenario

TOL_RAD = 5e-9  # rad: the solver's tolerance in the angle (tests/test_controller_fmu.py)
HORIZONS = (7, 10)
SCENARIOS = ("slalom", "sine_with_dwell")
ENVELOPE = ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_Fyf_over_limit")


def _twin(horizon: int):
    return make_controller("gcmpc", deadline=None, horizon=horizon, **C_SETTINGS)


@pytest.fixture(scope="module", params=HORIZONS, ids=[f"N{n}" for n in HORIZONS])
def c_runs(request, plant_fmus, tmp_path_factory):
    """N, the "gcmpc-c" controller at horizon N, and its bench run on each scenario: every
    step's inputs and command, and the run's summary."""
    n = request.param
    with single_blas_thread():
        engine = make_controller("gcmpc-c", deadline=None, horizon=n)
    runs = {}
    for name in SCENARIOS:
        calls = []
        step = engine.step

        def recorder(meas, dd, step=step, calls=calls):
            cmd = step(meas, dd)
            calls.append((meas.vx, meas.vy, meas.r, dd, cmd))
            return cmd

        engine.step = recorder
        res = run_bench(load_scenario(name), tmp_path_factory.mktemp(f"c{n}-{name}"),
                        plant_fmus["fmi2"], controller=engine)
        engine.step = step
        assert res.ok
        runs[name] = (calls, res.summary)
    yield n, engine, runs
    engine.close()


@pytest.mark.parametrize("name", SCENARIOS)
def test_equals_the_python_twin_every_step(c_runs, name):
    n, _, runs = c_runs
    calls, _ = runs[name]
    twin = _twin(n)
    twin.reset()
    worst, bad = 0.0, []
    for k, (vx, vy, r, dd, c) in enumerate(calls):
        p = twin.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        err = abs(p.delta - c.delta)
        worst = max(worst, err)
        if not (err <= TOL_RAD and p.status == c.status and p.reason == c.reason):
            bad.append((k, err, p.status, c.status, p.reason, c.reason))
        for f in ("r_max", "alpha_r_max", "Fyf_max"):
            assert getattr(c, f) == pytest.approx(getattr(p, f), rel=1e-12, nan_ok=True), (k, f)
    print(f"N = {n}, {name}: {len(calls)} steps, max |delta_c - delta_py| = {worst:.3g} rad")
    assert len(calls) > 200 and not bad, f"steps differing (k, err, py, c): {bad[:5]}"


@pytest.mark.parametrize("name", SCENARIOS)
def test_envelope_of_the_c_run_below_one(c_runs, name):
    n, _, runs = c_runs
    calls, s = runs[name]
    figures = {k: {p: s[k][p] for p in ("robust", "true")} for k in ENVELOPE}
    print(f"N = {n}, {name}: {figures}, status {s['status_counts']}")
    assert len(calls) == s["steps"] > 200
    assert all(0.0 < v < 1.0 for f in figures.values() for v in f.values()), figures


def test_c_data_hold_the_horizon_asked(c_runs):
    n, engine, _ = c_runs
    data = export_controller(_twin(n))
    assert engine.spec.horizon == n
    assert data.designs and {d["N"] for d in data.designs} == {n}
    assert engine._c.data_sha256 == data.strings["data_sha256"]


def test_the_slalom_box_at_n7_equals_its_python_twin(plant_fmus, tmp_path):
    """The documented 30 us configuration itself: the bench's "gcmpc-c" on the slalom's box
    (additive channel, 350 refined designs, every rear-slip row at N = 7:
    das.default_rear_slip_steps) against its Python twin on the same set-up, every step of
    the slalom (angle within TOL_RAD, same status and reason), and its envelope below 1."""
    from testbench.run_setup import build_setup, make_controller_for

    sc = load_scenario("slalom")
    settings = {"horizon": 7, "deadline": None}
    with single_blas_thread():
        engine = make_controller_for(build_setup(sc, plant_fmus["fmi2"], "gcmpc-c",
                                                 controller_settings=settings))
        twin = make_controller_for(build_setup(sc, plant_fmus["fmi2"], "gcmpc",
                                               controller_settings={**settings, **C_SETTINGS}))
    assert engine.spec.rear_slip_steps is None and engine.spec.box.has_additive
    calls = []
    step = engine.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append((meas, dd, cmd))
        return cmd

    engine.step = recorder
    try:
        res = run_bench(sc, tmp_path, plant_fmus["fmi2"], controller=engine)
    finally:
        engine.close()
    assert res.ok and len(calls) == res.summary["steps"] > 900
    worst, bad = 0.0, []
    for k, (meas, dd, c) in enumerate(calls):
        p = twin.step(meas, dd)
        err = abs(p.delta - c.delta)
        worst = max(worst, err)
        if not (err <= TOL_RAD and p.status == c.status and p.reason == c.reason):
            bad.append((k, err, p.status, c.status))
    s = res.summary
    figures = {k: {p: s[k][p] for p in ("robust", "true")} for k in ENVELOPE}
    print(f"slalom box, N = 7: max |delta_c - delta_py| = {worst:.3g} rad, {figures}, "
          f"status {s['status_counts']}")
    assert not bad, f"steps differing (k, err, py, c): {bad[:5]}"
    assert all(0.0 < v < 1.0 for f in figures.values() for v in f.values()), figures
