"""The "gcmpc-c" controller (fmu_build.controller.engine): the GCMPC DAS stepped in process by
its exported, compiled C, against the Python controller it is exported from.

The Python twin is ``make_controller("gcmpc", deadline=None, **C_SETTINGS)`` (backup None,
terminal none: what the C step implements), default box (63 designs; the slalom box's 350
designs compile for ~20 s and are not used here). Its bench run on the slalom's maneuver is
recorded (inputs, command, one-step model) and replayed into "gcmpc-c": the angle within
``TOL_RAD`` = 5e-9 rad (the solver's tolerance, as tests/test_controller_fmu.py states for the
C library) and the same status and reason on every step. The library is compiled into the
shared design cache on first use (``<cache>/clib/``), so only a cold cache pays the compile.
"""

from __future__ import annotations

import math
import re
from importlib import metadata

import numpy as np
import pytest
from _bench_helpers import run_bench

from fmu_build.controller import clib
from fmu_build.controller.engine import GcmpcCController
from fmu_build.controller.export import C_SETTINGS
from gcmpc_fmu import controllers, das, steering_limits
from gcmpc_fmu.controller import SteeringController, VehicleMeasurement
from gcmpc_fmu.controllers import available_controllers, controller_takes_vehicle, make_controller
from gcmpc_fmu.threads import single_blas_thread
from testbench.run_setup import build_setup
from testbench.scenario import load_scenario

TOL_RAD = 5e-9  # rad: the solver's tolerance in the angle (tests/test_controller_fmu.py)
ENVELOPE_TOL = 0.002  # the bench figures of gcmpc-c against the Python run's
FIGURES = ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak")


@pytest.fixture(scope="module")
def engine():
    with single_blas_thread():
        ctl = make_controller("gcmpc-c", deadline=None)
    yield ctl
    ctl.close()


@pytest.fixture(scope="module")
def python_run(plant_fmus, tmp_path_factory):
    """The bench run of the Python twin on the slalom's maneuver: every step's inputs, its
    command and its one-step model, and the run's summary."""
    ctrl = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    calls = []
    step = ctrl.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append((meas.vx, meas.vy, meas.r, dd, cmd, ctrl.one_step_model()))
        return cmd

    ctrl.step = recorder
    res = run_bench(load_scenario("slalom"), tmp_path_factory.mktemp("py"), plant_fmus["fmi2"],
                    controller=ctrl)
    assert res.ok
    return calls, res.summary


def test_registered_as_a_model_based_controller(engine):
    assert "gcmpc-c" in available_controllers() and controller_takes_vehicle("gcmpc-c")
    assert isinstance(engine, GcmpcCController) and isinstance(engine, SteeringController)
    assert engine.name == "gcmpc-c" and engine.period == 0.02
    assert engine.settings.backup is None and engine.settings.terminal == "none"


def test_equals_the_python_controller_every_step(engine, python_run):
    """Angle within the solver's tolerance, the same status and reason, and the other fields
    of the command and of the one-step model (the driver-reference state the wrapper mirrors,
    the design it maps the C index to) the same."""
    calls, _ = python_run
    engine.reset()
    worst, bad, worst_F, n_model = 0.0, [], 0.0, 0
    for k, (vx, vy, r, dd, cmd, model) in enumerate(calls):
        o = engine.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        err = abs(o.delta - cmd.delta)
        worst = max(worst, err)
        if not (err <= TOL_RAD and o.status == cmd.status and o.reason == cmd.reason):
            bad.append(k)
        worst_F = max(worst_F, abs(o.Fyf_des - cmd.Fyf_des))
        for f in ("r_max", "alpha_r_max", "Fyf_max"):
            assert getattr(o, f) == pytest.approx(getattr(cmd, f), rel=1e-12), (k, f)
        assert o.slack == pytest.approx(cmd.slack, abs=1e-6), k
        assert o.cost_bound == pytest.approx(cmd.cost_bound, rel=1e-6), k
        m = engine.one_step_model()
        assert (m is None) == (model is None), k
        if m is not None:
            n_model += 1
            for f in ("F", "G", "H", "Ex", "Eu"):  # the same design
                assert np.array_equal(m[f], model[f]), (k, f)
            assert np.allclose(m["x"], model["x"], rtol=0, atol=1e-12), k
            assert abs(m["u"][0] - model["u"][0]) * engine.spec.force_scale <= 1e-3, k
    statuses = {s: sum(1 for c in calls if c[4].status == s) for s in das.STATUSES}
    print(f"{len(calls)} steps, max |delta_c - delta_py| = {worst:.3g} rad, max |Fyf| diff "
          f"{worst_F:.3g} N, statuses {statuses}")
    assert len(calls) > 200 and n_model > 200 and not bad, f"steps differing: {bad[:10]}"
    assert engine.reasons == {}  # every step solved in time (no reason counted)


def test_prepare_sets_every_workspace_up_before_the_steps(engine, python_run):
    """After ``prepare`` the steps set no DAQP workspace up (none allocated in the loop) and
    give the same commands as the lazily set-up instance."""
    calls, _ = python_run
    engine.reset()
    engine.prepare()
    ready = engine._c.workspace_setups
    assert ready > 0
    worst = 0.0
    for vx, vy, r, dd, cmd, _model in calls:
        out = engine.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        worst = max(worst, abs(out.delta - cmd.delta))
    assert engine._c.workspace_setups == ready
    assert worst <= TOL_RAD
    assert engine.cold_restarts == 0  # no DAQP failure on the default box's slalom


def test_bench_run_gives_the_python_envelope(engine, python_run, plant_fmus, tmp_path):
    """gcmpc-bench's master with gcmpc-c: the envelope figures within ENVELOPE_TOL of the
    Python run's, the same status counts, and the model-validity check computed."""
    _, py = python_run
    res = run_bench(load_scenario("slalom"), tmp_path, plant_fmus["fmi2"], controller=engine)
    assert res.ok
    s = res.summary
    diff = max(abs(s[key][part] - py[key][part]) for key in FIGURES for part in ("robust", "true"))
    print(f"largest envelope difference gcmpc-c - gcmpc: {diff:.3g}")
    assert diff <= ENVELOPE_TOL
    assert s["status_counts"] == py["status_counts"]
    mv, mp = s["model_validity"], py["model_validity"]
    assert mv["steps"] == mp["steps"] > 0
    assert mv["max_ratio"] == pytest.approx(mp["max_ratio"], abs=1e-6)
    assert s["design"]["cells"] == py["design"]["cells"]
    print({k: s[k] for k in FIGURES}, s["status_counts"], mv)


BAD = [math.nan, math.inf, -math.inf, 1e6]


def test_bad_input_gives_the_fallback_with_its_reason(engine):
    """NaN / inf / 1e6 in each input, out-of-range speeds and a non-measurement: status
    fallback, reason invalid-measurement (counted), a finite command inside the rate guard of
    the previous one and the rack's range, no one-step model."""
    engine.reset()
    good = (20.0, 0.1, 0.05, 0.02)
    seq: list = []
    for i in range(4):
        for b in BAD:
            x = list(good)
            x[i] = b
            seq += [good, tuple(x)]
    seq += [good, (150.0, 0.0, 0.0, 0.0), (-150.0, 0.0, 0.0, 0.0), good, None]
    h_min = 0.9 * min(steering_limits.RATE_MAX) * engine.period
    prev, n_bad = None, 0
    for x in seq:
        if x is None:  # not a measurement at all
            cmd = engine.step(None, 0.0)  # type: ignore[arg-type]
        else:
            cmd = engine.step(VehicleMeasurement(t=0.0, vx=x[0], vy=x[1], r=x[2]), x[3])
        assert math.isfinite(cmd.delta) and abs(cmd.delta) <= steering_limits.ANGLE_MAX
        if x is None or x not in (good,):
            n_bad += 1
            assert cmd.status == "fallback" and cmd.reason == das.INVALID, x
            assert prev is not None and abs(cmd.delta - prev) <= h_min + 1e-12
            assert engine.one_step_model() is None
            assert math.isnan(cmd.Fyf_des) and math.isnan(cmd.r_max)
        else:
            assert cmd.reason == "" and engine.one_step_model() is not None
        prev = cmd.delta
    assert n_bad == 19 and engine.reasons == {das.INVALID: 19}


def test_the_deadline_rule_runs_in_c():
    """A spent budget (1 ns of CPU time): every step that would solve takes the certified
    fallback with reason deadline, counted."""
    with single_blas_thread():
        ctl = make_controller("gcmpc-c", deadline=1e-9)
    for k in range(20):
        cmd = ctl.step(VehicleMeasurement(t=0.0, vx=20.0, vy=0.0, r=0.0),
                       0.02 * math.sin(0.3 * k))
        assert cmd.status == "fallback" and cmd.reason == das.DEADLINE
        assert math.isfinite(cmd.delta) and math.isfinite(cmd.cost_bound)
    assert ctl.reasons == {das.DEADLINE: 20}
    ctl.close()


def test_a_second_construction_reuses_the_build(engine):
    """The same schedule again: no compile (the process's build counter and the library's
    modification time unchanged), the same library file."""
    n, mtime = clib.BUILD_COUNT["builds"], engine.library.path.stat().st_mtime_ns
    with single_blas_thread():
        again = make_controller("gcmpc-c", deadline=None)
    assert again.library.built is False and clib.BUILD_COUNT["builds"] == n
    assert again.library.path == engine.library.path
    assert engine.library.path.stat().st_mtime_ns == mtime
    again.close()


def test_install_race_keeps_the_first(tmp_path):
    """Two workers that compiled the same build: the first rename wins, the second is told
    and the winner's library stays."""
    final = tmp_path / "sha" / "key"
    final.parent.mkdir()
    staged = []
    for who in ("first", "second"):
        d = tmp_path / f".build-{who}"
        d.mkdir()
        (d / clib.LIB_NAME).write_text(who)
        staged.append(d)
    assert clib.install(staged[0], final) is True
    assert clib.install(staged[1], final) is False
    assert (final / clib.LIB_NAME).read_text() == "first" and staged[1].is_dir()


@pytest.mark.parametrize(("setting", "match"), [({"backup": "clarabel"}, "backup"),
                                                ({"terminal": "invariant"}, "terminal"),
                                                ({"blend_vx": 1.0}, "blend"),
                                                ({"backend": "clarabel"}, "backend"),
                                                ({"switch_rule": "hold"}, "switch_rule"),
                                                ({"actuator_tau": 0.05}, "actuator_tau")])
def test_refused_settings_are_named(setting, match):
    with pytest.raises(ValueError, match=match):
        make_controller("gcmpc-c", **setting)


def test_the_bench_setup_treats_it_as_the_das(plant_fmus):
    """A lockstep bench setup of gcmpc-c gets no compute budget, as "gcmpc" does."""
    setup = build_setup(load_scenario("slalom"), plant_fmus["fmi2"], "gcmpc-c")
    assert setup.controller_settings == {"deadline": None}


def test_a_plugin_that_cannot_load_is_named(monkeypatch):
    """An entry point whose module is missing: a ValueError naming the controller and the
    plugin, not an ImportError from inside the registry; an unknown name lists gcmpc-c."""
    ep = metadata.EntryPoint(name="broken-c", value="no_such_module_x:make",
                             group=controllers.PLUGIN_GROUP)
    real = controllers._plugins
    monkeypatch.setattr(controllers, "_plugins", lambda: {**real(), "broken-c": ep})
    with pytest.raises(ValueError, match=re.escape("'broken-c' (plugin no_such_module_x:make) "
                                                   "cannot be loaded")):
        make_controller("broken-c")
    with pytest.raises(ValueError, match=r"unknown controller 'nope'.*gcmpc-c"):
        make_controller("nope")
