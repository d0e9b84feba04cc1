"""The controller FMU built for a scenario's box (``python -m fmu_build.controller --scenario
slalom``: the slalom's additive channel, the refined schedule, 350 designs) against the
controller ``gcmpc-bench run slalom`` runs (with ``backup=None``, C_SETTINGS): the same data
(fingerprint), the C step equal to the Python step on every step up to the first step where
Python's DAQP fails (exit flag -2, cycling, on this run: step 224, where the C DAQP solves; from
there the closed loops are no longer the same, the Python one took the saturated fallback),
that step a Python solver failure; and ``gcmpc-bench run slalom --controller fmu:<that FMU>``
giving the envelope figures of ``gcmpc-bench run slalom`` (the Python default, whose Clarabel
backup solves that step) within 0.002. The build (350 designs) takes ~20 s."""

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
    c_fail = next((k for k, x in enumerate(calls) if c.step(*x[:4]).reason == SOLVER_FAILED),
                  len(calls))
    fail = min(py_fail, c_fail)  # the first DAQP failure on either side
    c.reset()
    worst, bad = _replay(c, calls[:fail])
    c.reset()
    first_diff = next((k for k, (vx, vy, r, dd, cmd) in enumerate(calls)
                       if abs(c.step(vx, vy, r, dd).delta - cmd.delta) > TOL_RAD), None)
    n = sum(gp.design is not None for row in ctrl.schedule.points for gp in row)
    print(f"slalom box, {n} designs: first DAQP failure at step {py_fail} in Python, {c_fail} "
          f"in C; max |delta_C - delta_py| = {worst:.3g} rad before; first step over "
          f"{TOL_RAD:g} rad: {first_diff}")
    assert fail > 100 and not bad and worst <= TOL_RAD, f"steps differing: {bad[:10]}"
    assert first_diff is None or first_diff == fail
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
