"""The C controller (libgcmpc_das, the GCMPC_DAS FMUs) against the Python controller.

Equality: the Python controller built exactly as the FMU (``make_controller("gcmpc",
**C_SETTINGS)``: the default box, the settings the C step mirrors, its own solver path with
``backup=None``: the C controller has no Clarabel backup, a failed DAQP solve takes the
saturated fallback in both) runs the bench on the scenario's maneuver (its driver input,
plant and tire variation; the controller's designs are the FMU's, not the scenario's box) and
every step's inputs are replayed into the C step: the commanded angle must agree within
``TOL_RAD`` and status and reason must be the same on every step (the same inputs give the
same outputs, so the replay is the closed loop). ``TOL_RAD`` = 5e-9 rad is DAQP's tolerance
seen in the angle: after a design switch the two DAQP paths (Python interface, C API, sums in
another order) may stop on plans that differ at the solver's termination tolerance (measured:
1.27e-9 rad on 2 of the slalom's 1000 steps, 4.7e-5 N of force; every other step under 1e-9
rad); the count of steps over 1e-9 rad is printed. The C data come from the exporter at
build time; a change of the Python per-step math without a change of the data fails here.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _bench_helpers import run_bench

from fmu_build.build import FmuBuildError
from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu import das, steering_limits
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.fmu_controller import FmuController
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.vehicle import VehicleParams
from testbench.run_setup import SetupError, build_setup, make_controller_for
from testbench.scenario import load_scenario

TOL_RAD = 5e-9  # rad: the solver's tolerance in the angle (see the module docstring)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cbuild():
    with single_blas_thread():
        return build_controller()


def _python_twin(**extra):
    """The Python controller the FMU is built from (default box, C_SETTINGS), lockstep
    (no deadline), no backup."""
    return make_controller("gcmpc", deadline=None, **{**C_SETTINGS, **extra})


def _recorded_python_run(name: str, plant: Path, out: Path):
    """The bench run of the FMU's Python twin on the scenario's maneuver and every step's
    (inputs, command)."""
    sc = load_scenario(name)
    ctrl = _python_twin()
    calls = []
    step = ctrl.step

    def recorder(meas, dd):
        cmd = step(meas, dd)
        calls.append((meas.vx, meas.vy, meas.r, dd, cmd))
        return cmd

    ctrl.step = recorder
    res = run_bench(sc, out, plant, controller=ctrl)
    assert res.ok
    return ctrl, calls, res


def _replay(c: CController, calls) -> tuple[float, list[int]]:
    c.reset()
    worst, bad = 0.0, []
    for k, (vx, vy, r, dd, cmd) in enumerate(calls):
        o = c.step(vx, vy, r, dd)
        err = abs(o.delta - cmd.delta)
        worst = max(worst, err)
        reason = das.REASONS[o.reason - 1] if o.reason else ""
        if not (err <= TOL_RAD and vocabulary.name_of(o.status) == cmd.status
                and reason == cmd.reason):
            bad.append(k)
    return worst, bad


@pytest.fixture(scope="module")
def runs(plant_fmus, tmp_path_factory):
    root = tmp_path_factory.mktemp("cfmu")
    return {n: _recorded_python_run(n, plant_fmus["fmi2"], root / n)
            for n in ("slalom", "sine_with_dwell")}


@pytest.mark.parametrize("name", ["slalom", "sine_with_dwell"])
def test_c_controller_equals_python_every_step(cbuild, runs, name):
    ctrl, calls, _ = runs[name]
    assert export_controller(ctrl).strings["data_sha256"] == cbuild.data_sha256, \
        "the bench's controller is not the one the FMU was built from"
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    worst, bad = _replay(c, calls)
    c.reset()
    over = sum(1 for vx, vy, r, dd, cmd in calls if abs(c.step(vx, vy, r, dd).delta - cmd.delta)
               > 1e-9)
    statuses = {s: sum(1 for *_, cmd in calls if cmd.status == s) for s in das.STATUSES}
    print(f"{name}: {len(calls)} steps, max |delta_C - delta_py| = {worst:.3g} rad "
          f"({over} steps over 1e-9 rad), statuses {statuses}")
    assert len(calls) > 200 and not bad, f"steps differing: {bad[:10]}"


@pytest.mark.parametrize("change", [{"rate_fraction": 0.8}, {"front_angle": "start"},
                                    {"ax_max": 0.0}])
def test_a_changed_python_step_is_caught(cbuild, runs, change):
    """The equality check can fail: the same inputs through a controller whose per-step rule
    differs (another rate fraction, the front slip at the step's start, the envelope rows at
    the measured speed only) differ from the C step."""
    _, calls, _ = runs["slalom"]
    other = _python_twin(**change)
    changed = [(vx, vy, r, dd, other.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd))
               for vx, vy, r, dd, _ in calls[:400]]
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    worst, bad = _replay(c, changed)
    print(f"{change}: max |delta_C - delta_py| = {worst:.3g} rad on {len(bad)} steps")
    assert bad and worst > 1e-6


def test_fmu_in_the_bench_loop_reproduces_the_python_run(cbuild, runs, plant_fmus, tmp_path):
    """gcmpc-bench's master with the controller FMU (FMI 2 and 3) on the slalom's maneuver: the
    same envelope figures and status counts as its Python twin in the same loop."""
    *_, py = runs["slalom"]
    sc = load_scenario("slalom")
    for v in ("2", "3"):
        fmu = FmuController(cbuild.fmus[v], deadline=None)
        res = run_bench(sc, tmp_path / v, plant_fmus["fmi2"], controller=fmu)
        fmu.close()
        assert res.ok
        s, p = res.summary, py.summary
        for key in ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak",
                    "max_abs_alpha_f_over_peak"):
            for part in ("robust", "true"):
                assert abs(s[key][part] - p[key][part]) <= 1e-9, (v, key, part)
        assert s["status_counts"] == p["status_counts"]
        assert s["controller_data"] == {"schedule_key": cbuild.schedule_key,
                                        "data_sha256": cbuild.data_sha256}  # what it ran
        assert "controller_data" not in p
        print(f"FMI {v}: {s['max_abs_r_over_r_max']}, {s['max_abs_alpha_r_over_peak']}, "
              f"{s['max_abs_alpha_f_over_peak']}, {s['status_counts']}")


def test_the_bench_refuses_the_fmu_for_another_box(cbuild, plant_fmus):
    """`gcmpc-bench run slalom --controller fmu:...`: the slalom's box (additive channel,
    refined schedule) is not the one the FMU holds: a setup error naming it, not a run."""
    setup = build_setup(load_scenario("slalom"), plant_fmus["fmi2"], f"fmu:{cbuild.fmus['2']}")
    with pytest.raises(SetupError, match="rebuild the FMU"):
        make_controller_for(setup)


BAD = [math.nan, math.inf, -math.inf, 1e6]


def test_bad_input_gives_the_saturated_fallback(cbuild):
    """NaN / inf / 1e6 in each input and out-of-range speeds: status fallback, reason
    invalid-measurement, a finite command inside the rate guard and the rack's range, the same
    as the Python controller's; the FMU's outputs are finite too."""
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    py = _python_twin()
    fmu = FmuController(cbuild.fmus["2"], deadline=None)
    good = (20.0, 0.1, 0.05, 0.02)
    seq = []
    for i in range(4):
        for b in BAD:
            x = list(good)
            x[i] = b
            seq += [tuple(good), tuple(x)]
    seq += [tuple(good), (150.0, 0.0, 0.0, 0.0), (-150.0, 0.0, 0.0, 0.0), tuple(good)]
    h_min = 0.9 * min(steering_limits.RATE_MAX) * 0.02
    prev = None
    n_rejected = 0
    for vx, vy, r, dd in seq:
        o = c.step(vx, vy, r, dd)
        q = py.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        f = fmu.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        st = py.settings
        rejected = not (abs(vx) <= st.max_abs_vx and abs(vy) <= st.max_abs_vy
                        and abs(r) <= st.max_abs_r and abs(dd) <= st.max_abs_delta)
        assert math.isfinite(o.delta) and abs(o.delta) <= steering_limits.ANGLE_MAX
        assert abs(o.delta - q.delta) <= TOL_RAD and vocabulary.name_of(o.status) == q.status
        assert abs(f.delta - o.delta) <= TOL_RAD and f.status == q.status
        if rejected:
            n_rejected += 1
            assert q.status == "fallback" and q.reason == das.INVALID
            assert f.reason == das.INVALID
            assert prev is not None and abs(o.delta - prev) <= h_min + 1e-12
        prev = o.delta
    assert n_rejected == 18
    fmu.close()


def test_the_fmu_refuses_another_vehicle(cbuild):
    heavy = dataclasses.replace(VehicleParams(), m=VehicleParams().m * 1.1)
    with pytest.raises(ValueError, match="another vehicle"):
        make_controller(f"fmu:{cbuild.fmus['2']}", vehicle=heavy)
    with pytest.raises(ValueError, match="design field such as horizon"):  # built at N = 15
        make_controller(f"fmu:{cbuild.fmus['2']}", horizon=10)
    with pytest.raises(ValueError, match=r"\['spec'\] are objects"):
        make_controller(f"fmu:{cbuild.fmus['2']}", spec=None)


def test_fmu_contents_and_exports(cbuild, tmp_path):
    import zipfile

    from fmpy import read_model_description

    for v, path in cbuild.fmus.items():
        names = zipfile.ZipFile(path).namelist()
        assert "documentation/licenses/DAQP-LICENSE.txt" in names
        assert "sources/gcmpc_das.c" in names and "sources/daqp.c" in names
        md = read_model_description(str(path))
        start = {x.name: x.start for x in md.modelVariables}
        assert start["schedule_key"] == cbuild.schedule_key
        assert start["data_sha256"] == cbuild.data_sha256
        lib = next(n for n in names if n.startswith("binaries/") and n.endswith(".so"))
        so = Path(zipfile.ZipFile(path).extract(lib, path=str(tmp_path / v)))
        nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                            text=True)
        if nm.returncode == 0:
            syms = [ln.split()[-1] for ln in nm.stdout.splitlines() if ln.strip()]
            assert syms and all(s.startswith(f"fmi{v}") for s in syms if s[0] != "_"), syms


def test_c_example_and_third_party_master(cbuild, plant_fmus):
    ex = subprocess.run([str(cbuild.example)], capture_output=True, text=True, timeout=60)
    assert ex.returncode == 0 and cbuild.schedule_key in ex.stdout
    script = REPO / "docs" / "examples" / "fmpy_closed_loop.py"
    run = subprocess.run([sys.executable, str(script), str(plant_fmus["fmi2"]),
                          str(cbuild.fmus["2"])], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    peak = float(run.stdout.split("max |r|/r_max")[1].split()[0])
    print(run.stdout.strip())
    assert 0.5 < peak <= 1.0  # follows the driver, inside the yaw-rate bound


def test_export_refuses_what_c_does_not_mirror():
    """Each setting the C step does not implement is refused by name (the Python default
    backup included), so no FMU silently differs from the controller it was built from."""
    with pytest.raises(ValueError, match="blend"):
        export_controller(make_controller("gcmpc", blend_vx=1.0, **C_SETTINGS))
    with pytest.raises(ValueError, match="backup='clarabel' is not mirrored"):
        export_controller(make_controller("gcmpc"))
    # a terminal set (its sets take ~40 s to compute cold): the settings' value is refused
    # before anything is exported
    ctrl = make_controller("gcmpc", **C_SETTINGS)
    ctrl.settings = dataclasses.replace(ctrl.settings, terminal="invariant")
    with pytest.raises(ValueError, match="terminal='invariant' is not mirrored"):
        export_controller(ctrl)
    ctrl.settings = dataclasses.replace(ctrl.settings, terminal="none", switch_rule="hold")
    with pytest.raises(ValueError, match="switch_rule='hold' is not mirrored"):
        export_controller(ctrl)
    with pytest.raises(FmuBuildError, match="backend 'clarabel'"):
        build_controller(controller=make_controller("gcmpc", backend="clarabel", **C_SETTINGS))


def test_reset_makes_a_new_instance(cbuild, runs):
    _, calls, _ = runs["sine_with_dwell"]
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    first = np.array([c.step(*x[:4]).delta for x in calls])
    c.reset()
    again = np.array([c.step(*x[:4]).delta for x in calls])
    assert np.array_equal(first, again)


def test_spent_budget_gives_the_deadline_fallback_as_in_python(cbuild, runs):
    """A budget spent before any solve (1 ns): every optimizing step is the saturated feedback
    with reason "deadline", in C as in Python (the same rule), finite and rate-guarded."""
    _, calls, _ = runs["sine_with_dwell"]
    py = make_controller("gcmpc", deadline=1e-9, **C_SETTINGS)
    c = CController(cbuild.shared_lib)
    c.set_deadline(1e-9)
    n = 0
    for vx, vy, r, dd, _ in calls[:150]:
        q = py.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
        o = c.step(vx, vy, r, dd)
        assert q.reason == das.DEADLINE and das.REASONS[o.reason - 1] == das.DEADLINE
        assert abs(o.delta - q.delta) <= TOL_RAD and math.isfinite(o.delta)
        n += 1
    assert n == 150


def test_fmpy_simulate_fmu_runs_both_fmus_alike(cbuild):
    """fmpy's own master (simulate_fmu, its validation on) runs the FMI 2 and FMI 3 FMUs on the
    same input table: the same finite commands."""
    import fmpy

    t = np.arange(0.0, 2.0 + 1e-9, 0.02)
    sig = np.array(list(zip(t, np.full_like(t, 20.0), np.zeros_like(t), np.zeros_like(t),
                            0.05 * np.sin(2 * np.pi * 0.5 * t), strict=True)),
                   dtype=[("time", float), ("vx", float), ("vy", float), ("r", float),
                          ("delta_driver", float)])
    out = {v: fmpy.simulate_fmu(str(p), stop_time=2.0, step_size=0.02, output_interval=0.02,
                                input=sig, output=["delta", "status"], validate=True)
           for v, p in cbuild.fmus.items()}
    d2, d3 = out["2"]["delta"], out["3"]["delta"]
    assert len(d2) == len(t) and np.isfinite(d2).all() and np.array_equal(d2, d3)
    assert np.abs(d2).max() > 0.01  # it steers (follows the driver's 0.05 rad sine)


def _python_iterations(ctrl, calls) -> tuple[list[int], list[float], list[str]]:
    """Replay ``calls`` through the Python controller ``ctrl``: each step's DAQP iterations
    (0 without a solve), command [rad] and status."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    its: list[int] = []
    orig = DaqpBackend.solve

    def counted(self):
        res = orig(self)
        its.append(res.iterations)
        return res

    out_it, out_d, out_s = [], [], []
    DaqpBackend.solve = counted
    try:
        for vx, vy, r, dd, _ in calls:
            its.clear()
            cmd = ctrl.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
            out_it.append(sum(its))
            out_d.append(cmd.delta)
            out_s.append(cmd.status)
    finally:
        DaqpBackend.solve = orig
    return out_it, out_d, out_s


def test_prepared_instance_steps_as_an_unprepared_one(cbuild, runs):
    """gcmpc_das_prepare sets every design's DAQP workspace up (one set-up per design) and the
    steps after it are those of an instance that sets them up on first use, bit for bit; no
    step of a prepared instance sets one up, and a reset keeps them (a second run after it sets
    none up either, and repeats the first run)."""
    _, calls, _ = runs["slalom"]
    lazy, ready = CController(cbuild.shared_lib), CController(cbuild.shared_lib)
    for c in (lazy, ready):
        c.set_deadline(None)
    assert lazy.workspace_setups == 0
    ready.prepare()
    n_designs = ready.workspace_setups
    assert n_designs > 10

    def run(c):  # each step's outputs, read before the next step reuses the structure
        return [(o.delta, o.Fyf_des, o.status, o.reason, o.iterations, o.design)
                for o in (c.step(*x[:4]) for x in calls)]

    a, b = run(lazy), run(ready)
    visited = len({row[5] for row in a if row[5] >= 0})
    assert a == b, "a prepared instance steps differently"
    assert ready.workspace_setups == n_designs  # none set up during the steps
    assert lazy.workspace_setups == visited < n_designs  # one per design on its first solve
    for c in (lazy, ready):
        before = c.workspace_setups
        c.reset()
        assert run(c) == a and c.workspace_setups == before
    print(f"{n_designs} designs prepared; the unprepared instance set {visited} up in its run")


def test_python_prepare_and_reset_keep_the_steps(runs):
    """The Python mirror: a controller whose DAQP models are set up before the run
    (``prepare(solvers=True)``) steps as one that sets them up on first use, bit for bit, sets
    none up during the steps, and a reset (which keeps the models) repeats the run."""
    from gcmpc_fmu.gcmpc.backend_daqp import DaqpBackend

    _, calls, _ = runs["slalom"]
    lazy, ready = _python_twin(), _python_twin()
    ready.prepare(solvers=True)
    setups = []
    orig = DaqpBackend._setup

    def counted(self):
        setups.append(1)
        return orig(self)

    DaqpBackend._setup = counted
    try:
        _, d_ready, s_ready = _python_iterations(ready, calls)
        n_ready = len(setups)
        _, d_lazy, s_lazy = _python_iterations(lazy, calls)
        n_lazy = len(setups) - n_ready
        ready.reset()
        _, d_again, _ = _python_iterations(ready, calls)
    finally:
        DaqpBackend._setup = orig
    assert d_ready == d_lazy and s_ready == s_lazy and d_again == d_ready
    assert n_ready == 0 and n_lazy > 10 and len(setups) == n_lazy
    assert d_lazy == [cmd.delta for *_, cmd in calls]  # the recorded bench run


def test_c_warm_start_follows_python_iteration_for_iteration(cbuild, runs):
    """The C step hands the working set over at a design switch as the Python backend does
    (the soft rows' slack states, each 1-norm epigraph block's sign row at the last solution):
    the DAQP iteration counts agree on the switch steps too, not only the commands (a C warm
    start that differed would take other iteration counts on most of the ~6 % switch steps).
    The Python twin on the C DAQP build (option ``library``): the row screening
    (backend_daqp.SCREEN_KEEP) flags rows in place, which the PyPI wheel cannot."""
    from fmu_build.controller.daqp_c import daqp_model_library

    so = das._default_solver_options()
    so["daqp"]["library"] = str(daqp_model_library())
    for name in ("slalom", "sine_with_dwell"):
        _, calls, _ = runs[name]
        py_it, _, _ = _python_iterations(_python_twin(solver_options=so), calls)
        c = CController(cbuild.shared_lib)
        c.set_deadline(None)
        c_it, designs = [], []
        for x in calls:
            o = c.step(*x[:4])
            c_it.append(o.iterations)
            designs.append(o.design)
        switch = [k for k in range(1, len(calls)) if designs[k] != designs[k - 1] >= 0]
        same = sum(a == b for a, b in zip(py_it, c_it, strict=True))
        same_sw = sum(py_it[k] == c_it[k] for k in switch)
        print(f"{name}: iterations equal on {same} of {len(calls)} steps, {same_sw} of "
              f"{len(switch)} switches; total C {sum(c_it)}, Python {sum(py_it)}")
        assert switch and same >= 0.98 * len(calls) and same_sw >= 0.9 * len(switch)


def test_the_switch_warm_start_keeps_the_answer_and_saves_iterations(runs, monkeypatch):
    """The handed-over working set with the soft rows' slack states and the epigraph blocks'
    sign rows against the plain one (multiplier signs only, as before): the same commands
    (the same QPs, to the solver's tolerance) and statuses, fewer DAQP iterations in total
    and on the switch steps."""
    from gcmpc_fmu.gcmpc import backend_daqp

    _, calls, _ = runs["slalom"]
    new_it, new_d, new_s = _python_iterations(_python_twin(), calls)
    plain_active = backend_daqp.DaqpBackend.active_set

    def lam_signs_only(self):
        s = plain_active(self)
        return None if s is None else s & ~backend_daqp._SLACK_FIXED

    monkeypatch.setattr(backend_daqp.DaqpBackend, "active_set", lam_signs_only)
    monkeypatch.setattr(backend_daqp.DaqpBackend, "_epigraph_rows", lambda self, s, x: s)
    old_it, old_d, old_s = _python_iterations(_python_twin(), calls)
    worst = max(abs(a - b) for a, b in zip(new_d, old_d, strict=True))
    print(f"slalom: DAQP iterations {sum(new_it)} (handed-over slack states and sign rows) vs "
          f"{sum(old_it)} (multiplier signs only); max |delta difference| {worst:.3g} rad")
    assert worst <= TOL_RAD and new_s == old_s
    assert sum(new_it) < 0.95 * sum(old_it)


def test_a_failed_warm_start_is_solved_again_from_the_cold_start(cbuild):
    """A bad warm start forced through the step inputs: pairs of steps with independent random
    states (beyond the envelope), so that the second step's design (another vx or slip)
    starts from the first design's working set at a very different state. Some of these
    warm starts cycle or hit DAQP's iteration limit; the cold restart solves the same problem
    from the base working set. Required: steps where both sides' warm start failed and both
    cold restarts solved it, with the same command (within TOL_RAD) and status; and on every
    step where both DAQPs solved, the same command and status. On these nearly degenerate
    problems the two DAQP builds (the Python wheel, ours from the sdist) may still part: one
    side cycles or stops at the limit where the other solves (printed, not required; the pair
    ends there, since its next step starts from two different commands). Which pairs part
    depends on the machine's DAQP builds (seen: pair 142 on one machine, not on another)."""
    seed, pairs = 0, 200
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    py = _python_twin()
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    bad, both, parted, restarts = [], [], [], [0, 0]
    for i in range(pairs):
        py.reset()
        c.reset()
        steps = [(rng.uniform(8.0, 35.0), rng.uniform(-1.5, 1.5), rng.uniform(-0.6, 0.6),
                  rng.uniform(-0.1, 0.1)) for _ in range(2)]  # drawn before a pair can end
        for vx, vy, r, dd in steps:
            p0, c0 = py.cold_restarts, c.cold_restarts
            cmd = py.step(VehicleMeasurement(t=0.0, vx=vx, vy=vy, r=r), dd)
            o = c.step(vx, vy, r, dd)
            same = (abs(o.delta - cmd.delta) <= TOL_RAD
                    and vocabulary.name_of(o.status) == cmd.status)
            if cmd.reason or o.reason:  # a DAQP failure (after the restart) on a side
                if not (same and o.reason and das.REASONS[o.reason - 1] == cmd.reason):
                    parted.append(i)
                    break  # the sides' commands differ: the pair's next step has other rate rows
                continue
            if not same:
                bad.append(i)
            if py.cold_restarts > p0 and c.cold_restarts > c0:
                both.append(i)
        restarts[0] += py.cold_restarts  # (a reset zeroes the counts)
        restarts[1] += c.cold_restarts
    print(f"{pairs} pairs of steps: cold restarts Python {restarts[0]}, C {restarts[1]}; "
          f"solved by the cold restart on both sides: pairs {both}; "
          f"a DAQP failure on one side only: pairs {parted}")
    assert not bad, f"pairs differing where both solved: {bad[:10]}"
    assert both, "no warm start failed and was solved again on both sides"


@pytest.mark.parametrize("name", ["slalom", "sine_with_dwell"])
def test_python_on_the_c_daqp_build_equals_c_to_rounding(cbuild, runs, name):
    """The Python twin with the DaqpBackend option ``library`` (the C controller's DAQP build,
    ``fmu_build.controller.daqp_c``) replayed on the recorded inputs: every step's angle within
    1e-11 rad of the C step's (the same DAQP machine code: what is left is numpy's and C's
    rounding of the vectors; with the PyPI wheel the bound is TOL_RAD), the same status, and
    the same DAQP iterations."""
    from fmu_build.controller.daqp_c import daqp_model_library

    so = das._default_solver_options()
    so["daqp"]["library"] = str(daqp_model_library())
    _, calls, _ = runs[name]
    its_py, d_py, s_py = _python_iterations(_python_twin(solver_options=so), calls)
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    worst, bad, its_c = 0.0, [], []
    for k, (vx, vy, r, dd, _cmd) in enumerate(calls):
        o = c.step(vx, vy, r, dd)
        its_c.append(o.iterations)
        err = abs(o.delta - d_py[k])
        worst = max(worst, err)
        if not (err <= 1e-11 and vocabulary.name_of(o.status) == s_py[k]):
            bad.append(k)
    print(f"{name}, Python on the C DAQP build: max |delta_C - delta_py| = {worst:.3g} rad; "
          f"iterations equal on {sum(a == b for a, b in zip(its_py, its_c, strict=True))} of "
          f"{len(calls)}")
    assert not bad, f"steps differing: {bad[:10]}"
    assert its_py == its_c


def test_the_build_stamps_follow_the_schedule_key():
    """Equal exported data from another design source (another schedule key): the FMU's stamp
    and gcmpc-c's library key change, so neither reuses a build that carries the old key."""
    import dataclasses

    from fmu_build.controller import build as cbuild_mod
    from fmu_build.controller import clib
    from fmu_build.controller.daqp_source import daqp_source

    data = export_controller(_python_twin())
    other = dataclasses.replace(data, strings={**data.strings, "schedule_key": "0" * 64})
    daqp = daqp_source(cbuild_mod.REPO_ROOT / "build")
    files = daqp.sources + daqp.headers
    cc = cbuild_mod.compiler()
    assert cbuild_mod._fingerprint(data, files, cc) != cbuild_mod._fingerprint(other, files, cc)
    sha = data.strings["data_sha256"]
    assert clib._build_key(sha, files, cc, data.strings["schedule_key"]) != \
        clib._build_key(sha, files, cc, other.strings["schedule_key"])
