"""The controller FMU built for a scenario's box (``python -m fmu_build.controller --scenario
slalom``: the slalom's additive channel, the refined schedule, 350 designs) against the
controller ``gcmpc-bench run slalom`` runs (with ``backup=None``, C_SETTINGS): the same data
(fingerprint); the C step equal to the Python step (within TOL_RAD, the same status and reason)
on every step up to the first step where a DAQP fails after its cold restart (on this run:
Python's at step 224, cycling from the warm and from the cold start, where the C DAQP's cold
restart solves; from there the closed loops are no longer the same, the Python one took the
saturated fallback), including the steps where the C DAQP's warm start failed and its cold
restart solved (step 123, where Python's warm start solves); and ``gcmpc-bench run slalom
--controller fmu:<that FMU>`` giving the envelope figures of ``gcmpc-bench run slalom`` (the
Python default, whose Clarabel backup solves step 224) within 0.002. The build (350 designs)
takes ~20 s."""

from __future__ import annotations

import pytest
from _bench_helpers import run_bench
from test_controller_fmu import TOL_RAD, _replay

from fmu_build.controller.build import build_controller, scenario_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu.threads import single_blas_thread
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario

SOLVER_FAILED = 4  # GCMPC_DAS_REASON_SOLVER_FAILED (gcmpc_das.h)


@pytest.fixture(scope="module")
def slalom_build(tmp_path_factory):
    root = tmp_path_factory.mktemp("cfmu_slalom")
    with single_blas_thread():
        return build_controller(root / "fmus", root / "lib",
                                controller=scenario_controller("slalom"))


def test_slalom_fmu_equals_the_bench_controller(slalom_build, plant_fmus, tmp_path):
    sc = load_scenario("slalom")
    plant = plant_fmus["fmi2"]
    setup = build_setup(sc, plant, "gcmpc", controller_settings=dict(C_SETTINGS))
    ctrl = make_controller_for(setup)
    assert export_controller(ctrl).strings["data_sha256"] == slalom_build.data_sha256
    calls = []
    step = ctrl.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append((meas.vx, meas.vy, meas.r, dd, cmd))
        return cmd

    ctrl.step = recorder
    py = run_bench(sc, tmp_path / "py", plant, controller=ctrl)
    assert py.ok
    c = CController(slalom_build.shared_lib)
    c.set_deadline(None)
    py_fail = next((k for k, (*_, cmd) in enumerate(calls) if cmd.reason == "solver-failed"),
                   len(calls))
    c_fail, c_restarts = len(calls), []
    for k, x in enumerate(calls):
        n = c.cold_restarts
        if c.step(*x[:4]).reason == SOLVER_FAILED:
            c_fail = min(c_fail, k)
        if c.cold_restarts > n:
            c_restarts.append(k)
    fail = min(py_fail, c_fail)  # the first DAQP failure after the cold restart on either side
    c.reset()
    worst, bad = _replay(c, calls[:fail])
    restarted = [k for k in c_restarts if k < fail]
    c.reset()
    first_diff = next((k for k, (vx, vy, r, dd, cmd) in enumerate(calls)
                       if abs(c.step(vx, vy, r, dd).delta - cmd.delta) > TOL_RAD), None)
    n = sum(gp.design is not None for row in ctrl.schedule.points for gp in row)
    print(f"slalom box, {n} designs: first DAQP failure after the cold restart at step "
          f"{py_fail} in Python ({ctrl.cold_restarts} cold restarts), {c_fail} in C (cold "
          f"restarts at steps {c_restarts}); max |delta_C - delta_py| = {worst:.3g} rad before; "
          f"first step over {TOL_RAD:g} rad: {first_diff}")
    assert fail > 100 and not bad and worst <= TOL_RAD, f"steps differing: {bad[:10]}"
    assert first_diff is None or first_diff == fail
    # the C warm start fails (cycling, on this run at step 123) where Python's solves: the
    # cold restart gives Python's answer there (checked in the replay above)
    assert restarted, "no C warm start failed before the first failure"
    # gcmpc-bench's setup with "fmu:<path>": the key check passes; the figures of the Python
    # default (`gcmpc-bench run slalom`)
    res = run_bench(sc, tmp_path / "fmu", plant, controller=f"fmu:{slalom_build.fmus['2']}")
    ref = run_bench(sc, tmp_path / "default", plant)
    assert res.ok and ref.ok
    s, p = res.summary, ref.summary
    for key in ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak",
                "max_abs_alpha_f_over_peak"):
        for part in ("robust", "true"):
            assert abs(s[key][part] - p[key][part]) <= 0.002, (key, part)
    print(f"fmu: {s['max_abs_r_over_r_max']}, {s['max_abs_alpha_r_over_peak']}, "
          f"{s['max_abs_alpha_f_over_peak']}, {s['status_counts']}; default "
          f"{p['max_abs_r_over_r_max']}, {p['status_counts']}")
