"""The deadline of the C controller on the worst random in-range states found (#12 item 1).

The states: ``python -m testbench.perf controller -- --engine --random 10000`` (seed 12: vx in
[0, 100] m/s, vy in [-30, 30] m/s, r in [-5, 5] rad/s, the driver's angle in [-pi/2, pi/2],
jumping every step), the 20 slowest steps of gcmpc-c there (6-20 ms CPU for 12-62 DAQP
iterations, over the 5 ms deadline), each with the step before it (the jump and the warm
start). Replayed as pairs from a reset through the default build's library.

Where the time went (callgrind on a C driver replaying them, ``docs/controller_fmu.md``
"Deadline"): DAQP's reordering of the working set (``daqp_pivot_last`` <->
``daqp_remove_constraint``, recursive) when a pivot of the LDL factor is below DAQP's
``pivot_tol`` (1e-8): up to ~5700 row swaps in one solve, e.g. pair 3 (step 3652): 8
iterations, 2166 swaps, 5.7 ms; inside an iteration, so neither the iteration count nor DAQP's
time check (every 32 iterations) saw it. Both controllers now run DAQP with ``pivot_tol`` 0
(``backend_daqp.PIVOT_TOL``, exported into the C data): an iteration is then one row added or
removed, and the iterations bound the work; pair 3: 7 iterations, 0.15 ms.

Asserted (deterministic, no wall time): the setting on both sides; without a deadline (no time
limit) every step ends within the iteration limits (warm solve + cold restart) with a certified
answer: a solution (optimal / soft, reason none) or the saturated fallback with its cost bound
(reason iteration-limit), a finite command inside the rack's range; pair 3 solved in fewer than
32 iterations (DAQP's time-check period). With the default deadline (5 ms, CPU clock; DAQP's
time limit 0.4 of it, the cold restart on the Python rule, ``time_limits.second_solve_limit``,
checked against ``gcmpc_das_restart_limit``), every step is certified likewise with a reason of
the deadline rule's set (the overruns printed, not asserted).
"""

from __future__ import annotations

import math

import pytest

from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu import das
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc.backend_daqp import PIVOT_TOL
from gcmpc_fmu.threads import single_blas_thread

# (step index in the seed-12 sequence, the state before it, the slow state): vx [m/s],
# vy [m/s], r [rad/s], delta_driver [rad]
WORST = [
    (6113, (61.14775665986588, 20.36881164863899, 0.9330004056459318, -0.0451163396517551),
            (3.147944833929344, 11.080433597711881, -0.0026027224296312212, 0.5103152260795487)),
    (985, (41.0023782850096, -6.120402224899621, 0.6119952405915763, 0.9754135324739437),
            (4.296975866780301, 25.349105108013923, -1.3824925077910724, -1.04576657151043)),
    (9086, (45.12243635775845, 12.85139742205628, -2.104127668781597, -0.6678888263131425),
            (5.158880864179395, -2.5343497773141195, 1.8194632686396588, -1.2139311309109517)),
    (3652, (10.883923021203174, 17.8547440758104, -3.607497391483218, 0.447804409138139),
            (10.053240269223451, 20.062337507345504, -1.881627757107458, -1.041628093493276)),
    (3347, (81.9064928074628, 23.26299668750653, 4.701689972026593, -1.366338978548977),
            (4.671604056926682, 18.023980446474937, -4.653615723417328, -1.5389603247899226)),
    (3410, (44.414869543053356, 6.081371160233829, -3.425535677839846, -0.31877351829648304),
            (8.484692457196246, -11.388422300322908, 3.1812108097297127, 0.5351930345137448)),
    (9940, (85.66352888608506, -15.942364625119653, -4.83932781321598, 0.6092716842633088),
            (3.7392098150595103, -26.31726763410653, 3.9304538456413844, 1.220583894302937)),
    (7095, (96.46666877069302, -0.25786896832400785, -0.37931465399139164, 0.10176508591145006),
            (10.75829759872451, 25.25790682451506, -0.5070560332121428, -1.4188523829122228)),
    (8884, (52.60570692768326, 3.6585119922404985, -2.367970371346243, 0.39761659569019914),
            (10.65878648161835, 27.385557272343355, -4.008907102566111, 1.5422934992991117)),
    (7043, (4.99403574999269, -8.972450929834011, -4.052187208588023, 0.462043389953823),
            (4.855750119355662, 22.94491955968747, -2.234474084676438, -0.09688408967705953)),
    (4075, (72.65750261639857, 29.357924355697158, 2.213411878366781, 0.7470147969284602),
            (16.66339522086811, 27.329078450024532, -1.671418960258686, -0.9520151920211598)),
    (9927, (98.88524536160276, -14.770682004234573, -4.55657964550399, -1.5212159943188526),
            (4.57607369068478, 29.865623248368763, -1.8442199323647266, 0.4229157292787735)),
    (2410, (73.98593120672078, -25.536141291182272, 2.5866387913397197, 1.34537573114619),
            (8.8856239538041, -14.76185344617316, 2.4855119155063186, 0.5651352255171838)),
    (986, (4.296975866780301, 25.349105108013923, -1.3824925077910724, -1.04576657151043),
            (54.70257880600241, -27.01772236673553, 4.8967939380530225, -1.3473605306483516)),
    (7487, (94.71221888962029, 26.354869910767036, 2.799397650936686, 0.670926675758571),
            (7.813130297941129, 4.218191864045366, -4.017540756048951, -1.1782814182093795)),
    (4587, (30.439722967538643, 9.713085386995857, 0.3259781010767693, 0.48884149204002414),
            (14.645952863117586, 28.64928932911255, -1.5905427986170095, 1.3399842133967153)),
    (7274, (48.2915686060234, 12.13584436643336, 2.3328329265082868, 1.0743820779363156),
            (10.798333115556488, -11.424833061435777, 4.204633831633171, -1.1210354794360824)),
    (920, (93.22738862663357, 19.69587093779883, 3.997252717685946, -1.3480493978899097),
            (10.715738995720756, 15.52358765379148, -4.627265089215133, 1.2652261082124774)),
    (3291, (20.268317356809874, 29.85485487975481, 4.15815745081291, -0.1459240085808713),
            (4.252544204377955, -29.34455990809564, 0.22191907918296216, 0.5216184260083785)),
    (9992, (24.23898762750656, 20.744632103501885, -3.275787282791679, 0.8362576374826509),
            (8.331994766140241, -15.642648249475709, -1.0437255033829809, 0.13930685817327326)),
]
SOLVED = {"optimal", "soft"}
REASON = {i + 1: name for i, name in enumerate(das.REASONS)}  # the C reason codes


@pytest.fixture(scope="module")
def cbuild():
    with single_blas_thread():
        return build_controller()


def test_both_sides_run_daqp_without_the_reordering(cbuild):
    py = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    assert PIVOT_TOL == 0.0
    assert export_controller(py).scalars["pivot_tol"] == PIVOT_TOL
    c = CController(cbuild.shared_lib)
    c.prepare()  # every design's DAQP workspace set up: the value DAQP itself reads
    tols = [c.pivot_tol(d) for d in range(int(export_controller(py).scalars["n_designs"]))]
    assert tols and all(t == PIVOT_TOL for t in tols), tols


@pytest.mark.parametrize("clock", ["cpu", "wall"])
def test_one_cold_restart_rule_for_python_and_c(cbuild, clock):
    """The C cold restart's start rule and cut limit are the Python one's
    (``time_limits.second_solve_limit`` with das' instants: start before ``t0 + D -
    backup_room``, limit cut to end at ``t0 + solvers_room``, at least the floor, at most the
    configured DAQP limit) at instants across the whole deadline, on the same settings."""
    import dataclasses

    from gcmpc_fmu.gcmpc.time_limits import TIME_LIMIT_FLOOR, second_solve_limit

    py = make_controller("gcmpc", **C_SETTINGS)
    st = dataclasses.replace(py.settings, deadline_clock=clock)
    assert st.deadline is not None
    D = st.deadline
    base = st.library_settings(float(py._lib.du_weight)).options_of("daqp")["time_limit"]
    assert 0 < base < D - st.backup_room < min(D, base + st.solvers_room)  # cases below occur
    c = CController(cbuild.shared_lib)
    c.set_deadline(D, clock)
    t0 = 1000.0
    cases = {"full": 0, "cut": 0, "floor": 0, "none": 0}
    for k in range(0, 241):
        t = t0 + D * (k / 200.0 + 1e-4)  # off the boundaries (float rounding differs)
        want = second_solve_limit(t, t0 + D - st.backup_room, t0 + st.solvers_room, base)
        got = c.restart_limit(t0, t)
        if want is None:
            assert got is None, (k, got)
            cases["none"] += 1
            continue
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (k, got, want)
        cases["full" if want == base else "floor" if want == TIME_LIMIT_FLOOR else "cut"] += 1
    print(f"{clock}: restart cases over the deadline {cases}")
    assert cases["full"] and cases["cut"] and cases["none"], cases  # floor: solvers_end first
    c.set_deadline(None)
    assert c.restart_limit(t0, t0 + 10 * D) == math.inf  # no deadline: always, no limit
    assert second_solve_limit(t0 + 10 * D, math.inf, None, math.inf) == math.inf


def _certified(o, limit: float) -> str:
    status = vocabulary.name_of(o.status)
    reason = REASON.get(o.reason, "")
    assert math.isfinite(o.delta) and abs(o.delta) <= limit
    if reason:
        assert status == "fallback" and math.isfinite(o.cost_bound), (status, reason)
    else:
        assert status in SOLVED and math.isfinite(o.cost_bound), status
    return reason


def test_worst_states_end_within_the_iteration_limits(cbuild):
    py = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    data = export_controller(py)
    limit, angle_max = int(data.scalars["iter_limit"]), float(data.scalars["angle_max"])
    assert limit > 0
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    c.prepare()
    seen = []
    for k, (_step, before, state) in enumerate(WORST):
        c.reset()
        c.step(*before)
        o = c.step(*state)
        reason = _certified(o, angle_max)
        assert o.iterations <= 2 * limit, (k, o.iterations)  # warm solve + cold restart
        assert reason in ("", "iteration-limit"), (k, reason)
        seen.append((o.iterations, reason))
    print(f"{len(WORST)} worst pairs, no deadline: (iterations, reason) {seen}")
    assert seen[3][0] < 32 and not seen[3][1]  # step 3652: 8 iterations and 2166 swaps before
    print(f"iteration-limit answers: {sum(r == 'iteration-limit' for _, r in seen)} of "
          f"{len(seen)}")  # a figure (fewer if DAQP gets better), not a property


def test_python_solves_the_cold_restarted_steps_as_c(cbuild):
    """``GCMPC.solve``'s cold restart against the C step's on the same solves: the worst pairs
    without a deadline (deterministic: no time limit), the Python twin on the C build of DAQP
    (``library``: the same DAQP code, so the same path up to the vectors' rounding): on every
    pair the same status and reason, the angle within the equality tests' 5e-9 rad, and the
    same number of cold restarts (a failed warm solve solved again from the base working set);
    at least one pair restarts. The restart under a deadline (its time limit cut by
    ``second_solve_limit``) is the same code path with another DAQP limit; its rule is the test
    above."""
    from fmu_build.controller.daqp_c import daqp_model_library
    from gcmpc_fmu.controller import VehicleMeasurement

    so = das._default_solver_options()
    so["daqp"]["library"] = str(daqp_model_library())
    py = make_controller("gcmpc", deadline=None, **{**C_SETTINGS, "solver_options": so})
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    c.prepare()
    restarts, worst, rows = 0, 0.0, []
    for k, (_step, before, state) in enumerate(WORST):
        py.reset()
        c.reset()
        for x in (before, state):
            cmd = py.step(VehicleMeasurement(t=0.0, vx=x[0], vy=x[1], r=x[2]), x[3])
            o = c.step(*x)
        assert vocabulary.name_of(o.status) == cmd.status, (k, o.status, cmd.status)
        assert REASON.get(o.reason, "") == cmd.reason, (k, o.reason, cmd.reason)
        assert abs(o.delta - cmd.delta) <= 5e-9, (k, o.delta, cmd.delta)
        assert c.cold_restarts == py.cold_restarts, (k, c.cold_restarts, py.cold_restarts)
        worst = max(worst, abs(o.delta - cmd.delta))
        restarts += c.cold_restarts > 0
        rows.append((k, c.cold_restarts, cmd.reason or "none"))
    print(f"{len(WORST)} worst pairs: (pair, cold restarts, reason) {rows}; max |delta_C - "
          f"delta_py| = {worst:.3g} rad")
    assert restarts >= 1


def test_worst_states_under_the_deadline_are_certified(cbuild):
    py = make_controller("gcmpc", **C_SETTINGS)
    st = py.settings
    assert st.deadline is not None
    c = CController(cbuild.shared_lib)
    c.set_deadline(st.deadline, st.deadline_clock)
    c.prepare()
    angle_max = float(export_controller(py).scalars["angle_max"])
    reasons: dict[str, int] = {}
    over = 0
    for _step, before, state in WORST:
        c.reset()
        for x in (before, state):
            o = c.step(*x)
            r = _certified(o, angle_max)  # a solution, or the fallback with a finite bound
            assert r in ("", "iteration-limit", "time-limit", das.DEADLINE), r
            reasons[r or "none"] = reasons.get(r or "none", 0) + 1
            over += o.solve_time > st.deadline  # a figure of the load, not asserted
    print(f"deadline {st.deadline} s ({st.deadline_clock}): reasons {reasons}; "
          f"{over} of {2 * len(WORST)} steps over it")


def test_the_c_daqp_model_refuses_wrong_shapes_by_name():
    """CDaqpModel (the Python side's DAQP of our C build) checks the shapes before handing the
    arrays to C; a right problem sets up, and its settings are read from the workspace."""
    import numpy as np

    from fmu_build.controller.daqp_c import daqp_model_library
    from gcmpc_fmu.gcmpc.backend_daqp import CDaqpModel

    lib = str(daqp_model_library())
    n, m = 2, 3
    H, f, A = np.eye(n), np.zeros(n), np.ones((1, n))
    bu, bl, s = np.ones(m), -np.ones(m), np.zeros(m, dtype=np.int32)
    bad = {"H": (np.eye(3), f, A, bu, bl, s), "A": (H, f, np.ones((1, 3)), bu, bl, s),
           "bupper": (H, f, A, bu, bl[:2], s), "sense": (H, f, A, bu, bl, s[:2]),
           "rows": (H, f, np.ones((4, n)), bu, bl, s)}
    for name, args in bad.items():
        with pytest.raises(ValueError, match=r"H must|A must|A has|bupper, blower, sense"):
            CDaqpModel(lib).setup(*args)
        print(f"refused: {name}")
    model = CDaqpModel(lib)
    assert model.setup(H, f, A, bu, bl, s) >= 0
    model.settings = {"time_limit": 0.25, "pivot_tol": PIVOT_TOL}
    st = model.settings
    assert st["time_limit"] == 0.25 and st["pivot_tol"] == PIVOT_TOL


def test_pivot_tol_zero_is_tied_to_the_checked_daqp_release():
    import importlib.metadata

    from gcmpc_fmu.gcmpc.backend_daqp import PIVOT_TOL_DAQP, check_daqp_version

    check_daqp_version(importlib.metadata.version("daqp"))  # the wheel in use: the checked one
    with pytest.raises(RuntimeError, match=r"daqp_refine_active.*re-check"):
        check_daqp_version("0.12.0", "the DAQP sdist")
    assert PIVOT_TOL_DAQP == "0.11.0"


def test_an_old_library_without_xref_is_refused_by_name():
    from fmu_build.controller.daqp_c import daqp_model_library

    with pytest.raises(RuntimeError, match=r"gcmpc_das_xref.*too old.*rebuild"):
        CController(daqp_model_library())  # a shared library without the symbol
