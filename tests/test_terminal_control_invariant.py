"""The vehicle designs' robust control invariant slices and the law they give, and the "hold"
switch rule (issue #11 item 3).

``terminal_sets.control_invariant_slice``: the maximal set of (vy, r) from which SOME input
keeps the design's rows for every box uncertainty sequence. Checked here: (1) every set that is
invariant under a law lies inside it (the 0 deg design's set under the default law: a slice
computed too small would fail); (2) at the 2 deg grid slip, where the default law 0.1 K_{N-1}
has no set, the slice's linear law (``invariant_law``) has one, invariant when stepped
independently of the module's LP check; (3) at the 3 deg grid slip the slice is empty: no law
of any form has a set, and ``design_set`` says so by name; (4) ``DasSettings(switch_rule=
"hold")``: a step whose scheduled design is infeasible uses the previous design's solution.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcmpc_fmu.gcmpc.terminal import TerminalSetEmpty, box_vertices, design_terminal_set
from gcmpc_fmu.schedule import DesignSpec, load_schedule
from gcmpc_fmu.terminal_sets import (
    CONSTANT_STATE,
    DEFAULT_LAW_LPS,
    VEHICLE_STATES,
    control_invariant_slice,
    design_set,
    invariant_law,
    terminal_gain,
)


@pytest.fixture(scope="module")
def schedule():
    return load_schedule(DesignSpec())


@pytest.fixture(scope="module")
def slalom_schedule():
    """The README slalom's refined schedule (350 designs, the additive channel), cached."""
    from testbench.bundled_plant import default_plant
    from testbench.run_setup import build_setup, make_controller_for
    from testbench.scenario import load_scenario

    setup = build_setup(load_scenario("slalom"), default_plant(), "gcmpc", seed=0,
                        controller_settings={"deadline": None})
    return make_controller_for(setup).schedule


def _point(schedule, vx: float, alpha_deg: float):
    i = list(schedule.spec.vx_grid).index(vx)
    j = list(schedule.spec.alpha_grid_deg).index(alpha_deg)
    return schedule.points[i][j]


def test_every_law_invariant_set_lies_inside_the_control_invariant_slice(schedule):
    d = _point(schedule, 20.0, 0.0).design
    ci = control_invariant_slice(d, "box")
    assert ci.converged and ci.volume > 0
    ts = design_terminal_set(d, "box", Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0})
    # the law set's (vy, r) vertices (references 0, constant 1): by LP in each direction
    from scipy.optimize import linprog

    worst = -np.inf
    for P_i, p_i in zip(ci.P, ci.p, strict=True):
        c = np.zeros(ts.A.shape[1])
        c[list(VEHICLE_STATES)] = -P_i
        bounds = [(0.0, 0.0)] * 3 + [(None, None)] * 2 + [(1.0, 1.0)]
        res = linprog(c, A_ub=ts.A, b_ub=ts.b, bounds=bounds, method="highs")
        assert res.status == 0
        worst = max(worst, -res.fun - p_i)
    print(f"law set beyond the control invariant slice by at most {worst:.3g}")
    assert worst <= 1e-7


def test_the_two_degree_design_gets_a_set_from_the_slice_law(slalom_schedule):
    """The slalom schedule's 11.5 m/s, 2 deg design (no set under the default law)."""
    row = next(r for r in slalom_schedule.points if abs(r[0].vx - 11.5) < 1e-9)
    gp = next(g for g in row if abs(np.degrees(g.alpha_hat_r) - 2.0) < 1e-9)
    d = gp.design
    with pytest.raises(TerminalSetEmpty):  # the default law has none here
        design_terminal_set(d, "box", Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0},
                            max_lps=DEFAULT_LAW_LPS)
    ci = control_invariant_slice(d, "box", W_box=gp.system.W_box)  # as design_set does
    Kf, Kp = invariant_law(d, ci, "box")
    assert Kp is None  # a slice without the rate: no previous-input feedback
    assert np.all(Kf[:, :3] == 0)  # no reference feedback
    ts = design_set(gp, "box")
    assert not isinstance(ts, str), ts
    np.testing.assert_array_equal(ts.Kf, Kf)
    assert ts.check["invariance_max"] <= 1e-9 and ts.check["inside_constraints_max"] <= 1e-9
    s = d.system
    verts = box_vertices(s.F, s.G, s.H, s.Ex, s.Eu, ts.Kf)
    rng = np.random.default_rng(5)
    kept = 0
    for _ in range(3000):
        x = np.r_[rng.uniform(-5, 5, 2), rng.uniform(-0.2, 0.2), rng.uniform(-3, 3),
                  rng.uniform(-0.8, 0.8), 1.0]
        if not ts.contains(x):
            continue
        kept += 1
        for _ in range(8):
            assert np.all(d.Mx @ x + d.Mu @ (-ts.Kf @ x) <= d.o + 1e-9)
            x = verts[rng.integers(len(verts))] @ x
            assert ts.contains(x, 1e-9)
    print(f"seed=5: {kept} sampled points inside, {ts.A.shape[0]} facets")
    assert kept >= 20


def test_the_three_degree_design_has_no_control_invariant_set(schedule):
    gp = _point(schedule, 20.0, 3.0)
    with pytest.raises(TerminalSetEmpty, match="ANY terminal law"):
        control_invariant_slice(gp.design, "box")
    reason = design_set(gp, "box")
    assert isinstance(reason, str) and "ANY terminal law" in reason


def test_hold_rule_keeps_the_previous_design_while_the_scheduled_one_is_infeasible():
    """Two designs (0 and 3 deg at 20 m/s): the first step solves the 0 deg design; at the
    second the schedule picks the 3 deg design, whose solve is made to report "infeasible":
    with "hold" the step uses the 0 deg design's (feasible) solution, with "nearest" it is
    infeasible."""
    from gcmpc_fmu.controller import VehicleMeasurement
    from gcmpc_fmu.das import GCMPCController

    spec = DesignSpec(vx_grid=(20.0,), alpha_grid_deg=(0.0, 3.0))
    statuses = {}
    for rule in ("nearest", "hold"):
        ctrl = GCMPCController(spec, soft=False, deadline=None, switch_rule=rule)
        straight, slipping = ctrl.schedule.points[0]
        m1 = ctrl._mpc(slipping)
        orig = m1.solve

        def infeasible(*a, _orig=orig, **k):
            sol = _orig(*a, **k)
            sol.status = "infeasible"
            return sol

        m1.solve = infeasible  # type: ignore[method-assign]
        c0 = ctrl.step(VehicleMeasurement(t=0.0, vx=20.0, vy=0.0, r=0.0), 0.0)
        assert c0.status == "optimal"
        b = ctrl.spec.params.b
        vy = 20.0 * np.tan(np.radians(2.0)) + b * 0.0  # alpha_r = 2 deg: the 3 deg cell
        c1 = ctrl.step(VehicleMeasurement(t=0.02, vx=20.0, vy=vy, r=0.0), 0.0)
        statuses[rule] = (c1.status, ctrl.holds, ctrl.one_step_model()["F"] is
                          straight.design.system.F)
    print(statuses)
    assert statuses["nearest"] == ("infeasible", 0, False)
    assert statuses["hold"][0] != "infeasible" and statuses["hold"][1] == 1
    assert statuses["hold"][2]  # the step's model is the held design's
    with pytest.raises(ValueError, match="switch_rule"):
        GCMPCController(spec, switch_rule="sticky")


def test_rate_augmented_law_feeds_back_the_previous_input():
    """``Kp``: the augmented law is [Kf, Kp] (u = -Kf x - Kp p); None keeps [Kf, 0]."""
    from gcmpc_fmu.gcmpc.terminal import rate_augmented

    F, G = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    H, Ex, Eu = np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1))
    Kf = np.array([[1.0, 2.0]])
    Mx, Mu, o = np.eye(2), np.zeros((2, 1)), np.ones(2)
    plain = rate_augmented(F, G, H, Ex, Eu, Kf, Mx, Mu, o, np.array([0.2]))
    fed = rate_augmented(F, G, H, Ex, Eu, Kf, Mx, Mu, o, np.array([0.2]), Kp=[[0.5]])
    np.testing.assert_array_equal(plain[5], [[1.0, 2.0, 0.0]])
    np.testing.assert_array_equal(fed[5], [[1.0, 2.0, 0.5]])
    for a, b in zip(plain[:5] + plain[6:9], fed[:5] + fed[6:9], strict=True):
        np.testing.assert_array_equal(a, b)  # only the law changes


def _slalom_point(schedule, vx: float, alpha_deg: float):
    row = next(r for r in schedule.points if abs(r[0].vx - vx) < 1e-9)
    return next(g for g in row if abs(np.degrees(g.alpha_hat_r) - alpha_deg) < 1e-9)


@pytest.mark.parametrize(("uncertainty", "outer"), [("box", False), ("block", True),
                                                    ("block", False)])
def test_the_slice_rows_are_shifted_by_the_additive_box_support_not_its_ball(
        slalom_schedule, uncertainty, outer):
    """The slalom's additive channel is the box W_box t, |t_j| <= 1 (``afi.additive_matrices``;
    the system's W = sqrt(p) W_box is the ball around it). Each pre-set row P_i s+ <= p_i is
    shifted by the box's support max_t P_i' W_box t, here by brute force over the box's
    vertices; the ball's sqrt(p) ||W_box' P_i||_2 is larger on a row with unequal components
    (P_0 = e_vy: sqrt(2) x), so rows shifted by the ball fail here."""
    import itertools

    from gcmpc_fmu.terminal_sets import _pre_rows, _slice_system

    gp = _slalom_point(slalom_schedule, 11.5, 2.0)
    W_box = gp.system.W_box
    idx = list(VEHICLE_STATES)
    assert W_box is not None and W_box.shape[1] == 2
    np.testing.assert_allclose(gp.system.W[idx], np.sqrt(2.0) * W_box[idx])
    sysd = _slice_system(gp.design, None, W_box)
    without = (*sysd[:5], None, *sysd[6:])  # the same slice without the additive channel
    rng = np.random.default_rng(7)
    print("seed=7")
    P = np.vstack([[1.0, 0.0], [0.0, 1.0], [1.0, -1.0], rng.normal(size=(5, 2))])
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    p = np.ones(len(P))
    R, r = _pre_rows(P, p, sysd, uncertainty, outer)
    R0, r0 = _pre_rows(P, p, without, uncertainty, outer)
    np.testing.assert_array_equal(R, R0)  # the additive channel shifts the rows only
    shift = (r0 - r).reshape(len(P), -1)  # the rows per P_i, one per tire direction
    Wv = W_box[idx]
    brute = np.array([max(float(Pi @ Wv @ np.array(t))
                          for t in itertools.product((-1.0, 1.0), repeat=Wv.shape[1]))
                      for Pi in P])
    ball = np.linalg.norm(P @ gp.system.W[idx], axis=1)
    print(f"box support {brute[:3]}, ball {ball[:3]}")
    np.testing.assert_allclose(shift, np.repeat(brute[:, None], shift.shape[1], axis=1),
                               rtol=1e-12, atol=1e-18)
    assert np.all(ball >= brute * (1 - 1e-12))
    assert ball[0] > 1.4 * brute[0]  # the ball's shift would fail the comparison above


def test_the_slice_with_the_box_contains_the_slice_with_the_ball(slalom_schedule):
    """The box is inside the ball, so the box's slice is at least as large (here larger: the
    ball's was an inner bound of the vehicle's only)."""
    gp = _slalom_point(slalom_schedule, 11.5, 2.0)
    box = control_invariant_slice(gp.design, "box", W_box=gp.system.W_box)
    ball = control_invariant_slice(gp.design, "box")
    print(f"area with the box {box.volume:.4f}, with the ball {ball.volume:.4f}")
    assert box.W_box is gp.system.W_box or np.array_equal(box.W_box, gp.system.W_box)
    assert ball.W_box is None
    assert np.max(ball.V @ box.P.T - box.p[None, :]) <= 1e-9  # ball's vertices inside box's
    assert box.volume > ball.volume


def test_design_set_computes_the_slice_with_the_grid_points_additive_box(slalom_schedule,
                                                                         monkeypatch):
    import gcmpc_fmu.terminal_sets as terminal_sets

    gp = _slalom_point(slalom_schedule, 11.5, 2.0)
    seen = {}

    def slice_(design, uncertainty="box", outer=False, du_max=None, W_box=None):
        seen["W_box"] = W_box
        raise TerminalSetEmpty("stop here")

    monkeypatch.setattr(terminal_sets, "control_invariant_slice", slice_)
    assert design_set(gp, "box") == "TerminalSetEmpty: stop here"
    assert seen["W_box"] is gp.system.W_box


def _thin_polytopes(seed: int, count: int):
    """``count`` polytopes {z in R^3 : A z <= b}: random facets around a random centre, cut by
    one or two slabs of width 2e-9..1e-7 (scaled units), rows scaled by 1e-3..1e3."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        m = int(rng.integers(8, 80))
        R = rng.normal(size=(m, 3))
        R /= np.linalg.norm(R, axis=1, keepdims=True)
        sc = 10 ** rng.uniform(-1, 3)
        ctr = rng.normal(size=3) * sc
        A, b = [R], [R @ ctr + sc * rng.uniform(0.5, 1.5, m)]
        slabs, t = int(rng.integers(1, 3)), 10 ** rng.uniform(-8.7, -7)
        for _ in range(slabs):
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            A += [n[None], -n[None]]
            b += [[n @ ctr + t], [-(n @ ctr)]]
        A, b = np.vstack(A), np.concatenate([np.ravel(x) for x in b])
        s = 10 ** rng.uniform(-3, 3, len(b))
        yield A * s[:, None], b * s


def test_a_nearly_flat_polytope_is_a_named_terminal_set_error_not_a_qhull_error(monkeypatch):
    """Polytopes with a Chebyshev radius above the 1e-9 'no interior' threshold but too flat
    for Qhull: the half-space intersection (or the hull) fails, and that is a
    ``TerminalSetError`` naming Qhull (which ``design_set`` reports), not a
    ``scipy.spatial.QhullError`` escaping, nor a ``TerminalSetEmpty`` (no proof). Each failure
    path is forced once (a flat hull; Qhull raising in the intersection; an intersection with
    non-finite vertices); then, on 600 seeded thin, badly scaled polytopes, whatever fails is
    named (how many fail depends on the draw: printed, not required)."""
    import scipy.spatial
    from scipy.spatial import QhullError

    from gcmpc_fmu.gcmpc.terminal import TerminalSetError
    from gcmpc_fmu.terminal_sets import _hull, _project

    with pytest.raises(TerminalSetError, match="Qhull failed on the hull") as err:
        _hull(np.c_[np.linspace(0.0, 1.0, 5), np.zeros(5)], "a segment")
    assert not isinstance(err.value, TerminalSetEmpty)
    cube = (np.vstack([np.eye(3), -np.eye(3)]), np.ones(6))  # |z_i| <= 1, projected to 2-D

    class Infinite:  # an intersection that divided by a zero distance
        def __init__(self, *args, **kwargs):
            self.intersections = np.array([[np.inf, 0.0, 0.0], [1.0, 1.0, 1.0],
                                           [-1.0, 1.0, 1.0], [1.0, -1.0, 1.0]])

    def raises(*args, **kwargs):
        raise QhullError("QH6154 Qhull precision error: Initial simplex is flat")

    for fake, match in ((raises, "Qhull failed on the half-space intersection"),
                        (Infinite, "non-finite vertices")):
        with monkeypatch.context() as m:
            m.setattr(scipy.spatial, "HalfspaceIntersection", fake)
            with pytest.raises(TerminalSetError, match=match) as err:
                _project(*cube)
            assert not isinstance(err.value, TerminalSetEmpty)
    assert _project(*cube) is not None  # the real intersection of the cube: no error
    named = 0
    print("seed=1")
    for A, b in _thin_polytopes(1, 600):
        try:
            _project(A, b)
        except TerminalSetError as exc:
            assert not isinstance(exc, TerminalSetEmpty)
            assert "Qhull failed" in str(exc) or "non-finite vertices" in str(exc), exc
            named += 1
    print(f"{named} of 600 thin polytopes: Qhull failed or non-finite vertices, named")


def test_design_set_names_a_qhull_failure_of_the_slice(slalom_schedule, monkeypatch):
    """A Qhull failure inside the slice is the grid point's named reason, not an exception
    out of ``design_set`` (and so out of ``schedule_terminal_sets``)."""
    import scipy.spatial
    from scipy.spatial import QhullError

    def flat(*args, **kwargs):
        raise QhullError("QH6154 Qhull precision error: Initial simplex is flat")

    monkeypatch.setattr(scipy.spatial, "HalfspaceIntersection", flat)
    reason = design_set(_slalom_point(slalom_schedule, 11.5, 2.0), "box")
    print(reason)
    assert reason.startswith("TerminalSetError: Qhull failed on the half-space intersection")
