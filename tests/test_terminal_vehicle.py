"""The vehicle designs' terminal sets (gcmpc_fmu.terminal_sets, issue #11 item 3).

The set of a design is computed on its controllable subsystem: the terminal law does not feed
back the driver-reference states (a tenth of the design's gain on vy, r), the constant state is
held at 1. At the straight-ahead grid
slip the set exists and is invariant (checked here independently of the module's own LP check,
by stepping sampled points of the set under sampled box vertices and arbitrary reference
states); at a 3 deg grid slip it is empty and says so by name.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from gcmpc_fmu.gcmpc.terminal import (
    TerminalSetEmpty,
    box_vertices,
    constrained_states,
    design_terminal_set,
)
from gcmpc_fmu.schedule import DesignSpec, load_schedule
from gcmpc_fmu.terminal_sets import CONSTANT_STATE, terminal_gain


def _sampled_states(rng: np.random.Generator, count: int, vy_max: float, r_max: float
                    ) -> Iterator[np.ndarray]:
    """``count`` uniform states (afi.STATE_NAMES) of a vehicle design: vy_ref, r_ref in [-5, 5],
    delta_ref in [-0.2, 0.2] rad, vy in [-vy_max, vy_max] m/s, r in [-r_max, r_max] rad/s, the
    constant state 1. Drawn one at a time, so the loop body's own draws interleave with them."""
    for _ in range(count):
        yield np.r_[rng.uniform(-5, 5, 2), rng.uniform(-0.2, 0.2), rng.uniform(-vy_max, vy_max),
                    rng.uniform(-r_max, r_max), 1.0]


@pytest.fixture(scope="module")
def schedule():
    return load_schedule(DesignSpec())


def test_straight_ahead_design_has_an_invariant_terminal_set(schedule):
    i = list(schedule.spec.vx_grid).index(20.0)
    j = list(schedule.spec.alpha_grid_deg).index(0.0)
    d = schedule.points[i][j].design
    assert list(constrained_states(d)) == [3, 4]  # vy, r: the references never move them
    ts = design_terminal_set(d, "box", Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0})
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, check {ts.check}")
    assert ts.check["invariance_max"] <= 1e-9 and ts.check["chebyshev_radius"] > 0.01
    assert np.all(ts.A[:, :3] == 0)  # a cylinder over the references and delta_ref
    assert np.all(ts.Kf[:, :3] == 0)
    s = d.system
    verts = box_vertices(s.F, s.G, s.H, s.Ex, s.Eu, ts.Kf)
    rng = np.random.default_rng(3)
    kept = 0
    for x in _sampled_states(rng, 400, vy_max=2.0, r_max=0.6):
        if not ts.contains(x):
            continue
        kept += 1
        for _ in range(5):
            x = verts[rng.integers(len(verts))] @ x
            assert ts.contains(x, 1e-9)
            assert np.all(d.Mx @ x + d.Mu @ (-ts.Kf @ x) <= d.o + 1e-9)
    assert kept >= 20


def test_a_design_without_a_set_says_so_by_name(schedule):
    i = list(schedule.spec.vx_grid).index(20.0)
    j = list(schedule.spec.alpha_grid_deg).index(3.0)
    with pytest.raises(TerminalSetEmpty, match="emptied"):
        d = schedule.points[i][j].design
        design_terminal_set(d, "box", Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0})


def test_controller_wires_the_sets_and_names_the_points_without_one(tmp_path):
    """DasSettings.terminal: the grid points with a set get its rows in their online problem,
    the others are listed in ``terminal_missing`` with the named error; the sets are cached
    (a second controller reads them back)."""
    from gcmpc_fmu.das import GCMPCController

    spec = DesignSpec(vx_grid=(20.0,), alpha_grid_deg=(0.0, 3.0))
    ctrl = GCMPCController(spec, cache_dir=tmp_path, terminal="invariant-box", soft=False,
                           deadline=None)
    assert list(ctrl.terminal_missing) == [(20.0, np.radians(3.0))]
    assert ctrl.terminal_missing[(20.0, np.radians(3.0))].startswith("TerminalSetEmpty")
    with_set, without = ctrl.schedule.points[0]
    m0, m1 = ctrl._mpc(with_set), ctrl._mpc(without)
    assert m0.terminal_set is not None and m0.cd.nrows - m0.cd.n_design_rows == \
        m0.terminal_set.A.shape[0]
    assert m1.terminal_set is None and m1.cd.nrows == m1.cd.n_design_rows
    assert any(p.name.startswith("terminal-") for p in tmp_path.iterdir())
    again = GCMPCController(spec, cache_dir=tmp_path, terminal="invariant-box")
    np.testing.assert_array_equal(again._mpc(again.schedule.points[0][0]).terminal_set.A,
                                  m0.terminal_set.A)


def test_straight_ahead_design_has_a_rate_aware_set(schedule):
    """The rate-aware set of the 20 m/s, 0 deg design (du_max 0.25 scaled force per step, the
    bound testbench.perf.terminal_slalom uses): it exists, passes its own a-posteriori check
    and, stepped independently under sampled box vertices from sampled points, keeps the rows,
    the law's rate |-Kf x - p| <= du_max, and itself."""
    i = list(schedule.spec.vx_grid).index(20.0)
    j = list(schedule.spec.alpha_grid_deg).index(0.0)
    d = schedule.points[i][j].design
    du = 0.25
    ts = design_terminal_set(d, "box", Kf=terminal_gain(d), fixed={CONSTANT_STATE: 1.0},
                             du_max=du)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, check {ts.check}")
    assert ts.rate is not None and ts.A.shape[1] == 7
    assert ts.check["invariance_max"] <= 1e-9 and ts.check["inside_constraints_max"] <= 1e-9
    s = d.system
    verts = box_vertices(s.F, s.G, s.H, s.Ex, s.Eu, ts.Kf)
    rng = np.random.default_rng(4)
    kept = 0
    for x in _sampled_states(rng, 2000, vy_max=1.0, r_max=0.3):
        p = -ts.Kf @ x + rng.uniform(-du, du, 1)  # near the law's input: the set is thin
        if not ts.contains(np.r_[x, p]):
            continue
        kept += 1
        for _ in range(5):
            u = -ts.Kf @ x
            assert abs(u[0] - p[0]) <= du + 1e-9
            assert np.all(d.Mx @ x + d.Mu @ u <= d.o + 1e-9)
            x, p = verts[rng.integers(len(verts))] @ x, u
            assert ts.contains(np.r_[x, p], 1e-9)
    print(f"seed=4: {kept} sampled points inside")
    assert kept >= 10
