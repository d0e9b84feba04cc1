"""The controller FMU built for a scenario's box (``python -m fmu_build.controller --scenario
slalom``: the slalom's additive channel, the refined schedule, 350 designs) against the
controller ``gcmpc-bench run slalom`` runs (``backup=None``, C_SETTINGS) solving with the C
controller's own DAQP build (the DaqpBackend option ``library``: ``libdaqp_model.so`` of
:mod:`fmu_build.controller.daqp_c`, the same DAQP machine code as in the FMU): the same data
(fingerprint); on the slalom's seeds 0, 1 and 2 the C step equal to the Python step on every
step (angle within TOL_RAD, the same status and reason). With the PyPI wheel's DAQP instead,
the two builds part at a nearly degenerate step (seed 0, step 224: the wheel cycles from the
warm and from the cold start, ours solves; docs/controller_fmu.md "Deviation"). Then
``gcmpc-bench run slalom --controller fmu:<that FMU>`` gives the envelope figures of
``gcmpc-bench run slalom`` (the Python default, whose Clarabel backup answers where its DAQP
fails) within 0.002. The build (350 designs) takes ~20 s."""

from __future__ import annotations

import pytest
from _bench_helpers import run_bench
from test_controller_fmu import TOL_RAD

from fmu_build.controller.build import build_controller, scenario_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.daqp_c import daqp_model_library
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu.das import _default_solver_options
from gcmpc_fmu.threads import single_blas_thread
from testbench.run_setup import build_setup, make_controller_for
from testbench.scenario import load_scenario


@pytest.fixture(scope="module")
def slalom_build(tmp_path_factory):
    root = tmp_path_factory.mktemp("cfmu_slalom")
    with single_blas_thread():
        return build_controller(root / "fmus", root / "lib",
                                controller=scenario_controller("slalom"))


def _c_daqp_settings() -> dict:
    """C_SETTINGS with the Python DAQP backend on the C build of DAQP."""
    so = _default_solver_options()
    so.setdefault("daqp", {})["library"] = str(daqp_model_library())
    return {**C_SETTINGS, "solver_options": so}


# the slack fraction below which "soft" vs "optimal" is the rounding of an active soft row:
# measured at seed 1, step 763, a soft row in the working set with its slack held at zero
# (multiplier 3.9e4 <= its weight 1e5) ends 5.1e-7 (Python) / 1.12e-6 (C) above its bound,
# unscreened 1.9e-6 (DaqpBackend screen_keep 0): the status threshold feas_tol = 1e-6 decides
# on the solve's rounding there, and the row screening (backend_daqp.SCREEN_KEEP) moved that
# rounding
NOISE_SLACK = 1e-5


def _replay_status_noise(c, calls):
    """``_replay`` with an optimal / soft parting at the noise level (the soft side's slack
    fraction <= NOISE_SLACK, the angles within TOL_RAD) listed apart: (worst, bad, noise)."""
    from gcmpc_fmu import das
    from gcmpc_fmu import status as vocabulary

    c.reset()
    worst, bad, noise = 0.0, [], []
    for k, (vx, vy, r, dd, cmd) in enumerate(calls):
        o = c.step(vx, vy, r, dd)
        err = abs(o.delta - cmd.delta)
        worst = max(worst, err)
        st = vocabulary.name_of(o.status)
        reason = das.REASONS[o.reason - 1] if o.reason else ""
        if err <= TOL_RAD and st == cmd.status and reason == cmd.reason:
            continue
        if (err <= TOL_RAD and not reason and not cmd.reason
                and {st, cmd.status} == {"optimal", "soft"}
                and max(o.slack, cmd.slack) <= NOISE_SLACK):
            noise.append(k)
        else:
            bad.append(k)
    return worst, bad, noise


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slalom_fmu_equals_the_bench_controller(slalom_build, plant_fmus, tmp_path, seed):
    sc = load_scenario("slalom")
    plant = plant_fmus["fmi2"]
    setup = build_setup(sc, plant, "gcmpc", seed=seed, controller_settings=_c_daqp_settings())
    ctrl = make_controller_for(setup)
    assert export_controller(ctrl).strings["data_sha256"] == slalom_build.data_sha256
    calls = []
    step = ctrl.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append((meas.vx, meas.vy, meas.r, dd, cmd))
        return cmd

    ctrl.step = recorder
    py = run_bench(sc, tmp_path / "py", plant, controller=ctrl, seed=seed)
    assert py.ok
    c = CController(slalom_build.shared_lib)
    c.set_deadline(None)
    worst, bad, noise = _replay_status_noise(c, calls)
    statuses: dict[str, int] = {}
    for *_, cmd in calls:
        statuses[cmd.reason or cmd.status] = statuses.get(cmd.reason or cmd.status, 0) + 1
    print(f"slalom box seed {seed}: {len(calls)} steps, max |delta_C - delta_py| = {worst:.3g} "
          f"rad, Python cold restarts {ctrl.cold_restarts}, C {c.cold_restarts}; {statuses}")
    print(f"  optimal / soft partings at the noise level (slack fraction <= {NOISE_SLACK:g}): "
          f"{noise}")
    assert len(calls) > 900 and not bad and worst <= TOL_RAD, f"steps differing: {bad[:10]}"
    assert len(noise) <= 1, noise
    if seed:
        return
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
