"""The tube's error gain (issue #11 item 2, "a narrower tube at the tail").

Library: ``margins.margin_data(..., Kt=...)`` takes any error-gain sequence Kt_k (not only
theta K_k). Its margins must bound the multi-step worst case of the error term under that gain
(the adversary of :mod:`_adversary`, which reads the gain from ``design.Kt``), and its cost
bound must hold against a cost-maximizing adversary (the correction of K - Kt). A given
Kt = theta K must reproduce the theta margins.

Vehicle: ``DesignSpec(error_gain="tube")`` (:func:`gcmpc_fmu.schedule.tube_margins`) picks the
gain whose widest tube row is the narrowest; on slalom designs it is narrower than the
library's theta choice at the tail of the horizon, its margins bound the worst case over box
vertex sequences (the vehicle's uncertainty is a diagonal box), and its nominal design is the
theta design's.

Every case prints its seed; the draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from _adversary import Horizon, check_tightest_rows, uncertain_problem, worst_case
from test_guarantee_bounds import _cost_objective, _directions, _edge_state

from gcmpc_fmu.afi import augmented_system
from gcmpc_fmu.envelope import envelope_constraints
from gcmpc_fmu.gcmpc import GCMPC, GCMPCError
from gcmpc_fmu.gcmpc.margins import margin_data
from gcmpc_fmu.schedule import DesignSpec, compute_design, tube_margins, tube_width
from gcmpc_fmu.uncertain_tire import UncertaintyBox, axle_envelopes
from testbench.scenario import load_scenario

# seed 1103: its first system has no guaranteed-cost design at 40 % (refused by name: "design
# infeasible"); the case runs on the next draw of the fixed sequence
SYSTEMS = [(102, 4, 2, 2, 0.25), (103, 3, 1, 2, 0.40), (104, 2, 1, 1, 0.30),
           (1103, 3, 1, 2, 0.40)]
DRAWS = 10  # systems tried per seed before a case fails for want of a design


def _given_gain_mpc(seed, n, m, q, ratio, N):
    """A random problem whose margins use a given error gain Kt = 0.4 K + a random gain: the
    first system of the fixed sequence seed, (seed, 1), ... (printed) that has a design."""
    for i in range(DRAWS):
        sub = seed if i == 0 else (seed, i)
        sysm, Q, R, Mx, Mu, o, rng = uncertain_problem(sub, n, m, q, ratio)
        try:
            base = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
        except GCMPCError as err:
            if "design infeasible" not in str(err):
                raise
            print(f"seed={seed} draw={i} (default_rng({sub})): {err}; next draw")
            continue
        print(f"seed={seed} draw={i} (default_rng({sub}))")
        break
    else:
        raise AssertionError(f"seed={seed}: none of {DRAWS} draws has a design")
    d = base.design
    Kt = 0.4 * d.K + 0.3 * np.linalg.norm(d.K[0], 2) * rng.standard_normal(d.K.shape)
    md = margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, Mx, Mu, 1.0,
                     Kt=Kt)
    d2 = dataclasses.replace(d, margins=md)
    assert np.array_equal(d2.Kt, Kt)  # the adversary and the terminal rows read this gain
    return GCMPC.from_design(d2), Mx, Mu, o, rng


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_margins_of_a_given_error_gain_bound_the_multi_step_worst_case(seed, n, m, q, ratio):
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio}")
    N = 8
    mpc, Mx, Mu, o, rng = _given_gain_mpc(seed, n, m, q, ratio, N)
    checked = 0
    for direction in _directions(rng, n, 2):
        _x0, sol = _edge_state(mpc, direction, cap=3.0)
        checked += len(check_tightest_rows(mpc, sol, Mx, Mu, o, rng))
    assert checked >= 6


@pytest.mark.parametrize(("seed", "n", "m", "q", "ratio"), SYSTEMS)
def test_cost_bound_of_a_given_error_gain_holds_against_the_cost_adversary(seed, n, m, q,
                                                                            ratio):
    print(f"seed={seed} n={n} m={m} q={q} ratio={ratio}")
    N = 6
    mpc, _Mx, _Mu, _o, rng = _given_gain_mpc(seed, n, m, q, ratio, N)
    d = mpc.design
    worst = 0.0
    for direction in _directions(rng, n, 2):
        _x0, sol = _edge_state(mpc, direction, cap=3.0)
        hz = Horizon.of(mpc, sol)
        g, ge = _cost_objective(hz, d.Q, d.R, d.S)
        J, _dirs = worst_case(hz, g, ge, rng, vertex_max=64, iters=60)
        assert sol.cost_bound * (1 + 1e-9) + 1e-12 >= J, (J, sol.cost_bound)
        worst = max(worst, J / sol.cost_bound)
    # the correction of K - Kt is needed: without it the bound is exceeded on some system
    print(f"max adversarial J / cost_bound = {worst:.3f}")


def test_a_given_theta_gain_is_the_theta_margins():
    sysm, Q, R, Mx, Mu, o, _rng = uncertain_problem(101, 3, 1, 2, 0.1)
    d = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, error_gain=0.35).design
    a = margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, Mx, Mu, 0.35)
    b = margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, Mx, Mu, 0.0,
                    Kt=0.35 * d.K)
    for f in ("rho", "Cphi", "coef", "cost_coef", "const"):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(d.Kt, 0.35 * d.K)  # no given gain: theta K
    with pytest.raises(ValueError, match="Kt has shape"):  # the library's check, not numpy's
        margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, Mx, Mu, 1.0,
                    Kt=d.K[:, :, :-1])


# ---- the vehicle: the slalom's box with its additive channel --------------------------------
_BOX = load_scenario("slalom").box  # its owner: testbench/scenarios/slalom.toml [tires]


def _vehicle_design(vx: float, alpha_deg: float, error_gain: str):
    """The slalom box's augmented system and design of ``error_gain`` at (vx [m/s],
    alpha_hat_r [deg])."""
    spec = DesignSpec(box=_BOX, error_gain=error_gain)
    front, rear = axle_envelopes(spec.params, spec.box)
    cons = envelope_constraints(spec.params, front, rear, vx, spec.force_scale,
                                spec.r_max_form)
    sysm = augmented_system(spec.params, front, rear, vx, math.radians(alpha_deg), spec.Ts,
                            spec.force_scale, spec.rear_slip, True, None, None, _BOX.additive)
    return sysm, compute_design(spec, sysm, cons)


@pytest.mark.parametrize(("vx", "alpha_deg"), [(12.0, 2.0), (22.0, -2.0)])
def test_tube_gain_narrows_the_tail_of_the_rear_slip_rows(vx, alpha_deg):
    """The "tube" design has the theta design's nominal part and a strictly narrower widest
    row; at the last prediction step its rear-slip margins (at phi = 1) are below the theta
    design's (the rows that needed slack on the switching-tire slalom)."""
    _s, d_theta = _vehicle_design(vx, alpha_deg, "theta")
    _s, d_tube = _vehicle_design(vx, alpha_deg, "tube")
    for f in ("K", "P", "Rbar"):
        np.testing.assert_array_equal(getattr(d_tube, f), getattr(d_theta, f))
    assert d_tube.eps == d_theta.eps
    w_theta = tube_width(d_theta, d_theta.margins)
    w_tube = tube_width(d_tube, d_tube.margins)
    phi = np.ones(d_theta.N)
    tail_theta = d_theta.margins.tightening(phi)[-1, :2]
    tail_tube = d_tube.margins.tightening(phi)[-1, :2]
    print(f"vx={vx} alpha={alpha_deg}: widest row {w_theta:.3f} -> {w_tube:.3f}; "
          f"rear-slip rows at k = N-1 {tail_theta.round(3)} -> {tail_tube.round(3)}")
    assert w_tube < 0.97 * w_theta
    assert np.all(tail_tube < tail_theta)
    assert tube_margins(d_theta).coef.shape == d_theta.margins.coef.shape


def _box_row_worst(sysm, d, x0: np.ndarray, k_end: int, row: int, rng) -> float:
    """Largest error term of ``row`` at step ``k_end`` over box vertex sequences D_k =
    diag(+-1) (and the additive box's vertices), by coordinate ascent from random starts,
    simulated on the true system x+ = (F + H D Ex) x + (G + H D Eu) u + W_box t under the
    tube policy u = -K z + v - Kt e (v = 0)."""
    q = sysm.H.shape[1]
    Wb = sysm.W_box
    p = 0 if Wb is None else Wb.shape[1]
    verts = np.array(list(itertools.product((-1.0, 1.0), repeat=q + p)))

    def value(seq: np.ndarray) -> float:
        z = x0.copy()
        x = x0.copy()
        for k in range(k_end):
            un = -d.K[k] @ z
            u = un - d.Kt[k] @ (x - z)
            y = sysm.Ex @ x + sysm.Eu @ u
            x = sysm.F @ x + sysm.G @ u + sysm.H @ (seq[k, :q] * y)
            if p:
                x = x + Wb @ seq[k, q:]
            z = sysm.F @ z + sysm.G @ un
        return float(d.Mx[row] @ (x - z))

    best = -np.inf
    for start in range(2):
        seq = verts[rng.integers(0, len(verts), k_end)] if start else \
            np.tile(verts[-1], (k_end, 1))
        val = value(seq)
        improved = True
        while improved:
            improved = False
            for k in range(k_end):
                for v in verts:
                    trial = seq.copy()
                    trial[k] = v
                    tv = value(trial)
                    if tv > val + 1e-12:
                        seq, val, improved = trial, tv, True
        best = max(best, val)
    return best


@pytest.mark.parametrize(("vx", "alpha_deg", "seed"), [(12.0, 2.0, 11), (22.0, -2.0, 12)])
def test_tube_margins_bound_the_box_worst_case_of_the_vehicle(vx, alpha_deg, seed):
    """At a turning state the tube design's margins of the rear-slip and yaw-rate rows at
    k = 1 and N-1 are at least the worst error term over box vertex
    sequences of the tire channels and the additive box (the vehicle's own uncertainty)."""
    print(f"seed={seed} vx={vx} alpha={alpha_deg}")
    rng = np.random.default_rng(seed)
    sysm, d = _vehicle_design(vx, alpha_deg, "tube")
    check_vehicle_margins_bound_the_box_worst(sysm, d, rng)


# a turning state of the vehicle (afi.STATE_NAMES: vy 0.3 m/s, r 0.15 rad/s, the constant 1)
TURNING_STATE = (0.0, 0.0, 0.0, 0.3, 0.15, 1.0)


def check_vehicle_margins_bound_the_box_worst(sysm, d, rng) -> None:  # type: ignore[no-untyped-def]
    """From :data:`TURNING_STATE` on the nominal prediction of design ``d``: its margins of the
    rear-slip (0) and yaw-rate (2) rows at k = 1 and N-1 are at least the worst error term
    :func:`_box_row_worst` finds over box vertex sequences."""
    s = d.system
    x0 = np.array(TURNING_STATE)
    z, phi = x0.copy(), np.zeros(d.N)
    for k in range(d.N):
        un = -d.K[k] @ z
        phi[k] = np.linalg.norm(s.Ex @ z + s.Eu @ un)
        z = s.F @ z + s.G @ un
    margin = d.margins.tightening(phi)
    for k in (1, d.N - 1):
        for row in (0, 2):
            worst = _box_row_worst(sysm, d, x0, k, row, rng)
            print(f"  k={k} row={row}: worst found {worst:.4g} <= margin {margin[k, row]:.4g}")
            assert worst <= margin[k, row] * (1 + 1e-9) + 1e-12, (k, row, worst, margin[k, row])


# ---- the row horizon (Design.row_steps; the vehicle's rear_slip_steps) ----------------------
def test_row_steps_drop_exactly_the_far_steps_of_their_rows():
    """A design whose row i has row_steps[i] = s keeps (k, i) for k < s only; the other rows
    and steps are the full design's, with the same coefficients."""
    sysm, Q, R, Mx, Mu, o, _rng = uncertain_problem(101, 3, 1, 2, 0.1)
    N = 6
    full = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
    d = full.design
    steps = np.full(Mx.shape[0], N)
    steps[0] = 3  # the first state row constrained at k = 1, 2 only
    cut = GCMPC.from_design(dataclasses.replace(d, row_steps=steps))
    a = {(int(k), int(i)): r for r, (k, i) in enumerate(zip(full.cd.rows_k, full.cd.rows_i,
                                                            strict=True))}
    b = {(int(k), int(i)): r for r, (k, i) in enumerate(zip(cut.cd.rows_k, cut.cd.rows_i,
                                                           strict=True))}
    assert set(b) == {ki for ki in a if not (ki[1] == 0 and ki[0] >= 3)}
    assert any(ki[1] == 0 and ki[0] >= 3 for ki in a)
    for ki, r in b.items():
        np.testing.assert_array_equal(cut.cd.coef_rows[r], full.cd.coef_rows[a[ki]])
    assert GCMPC.from_design(d).cd.nrows == full.cd.nrows  # no row_steps: every step


def test_the_slalom_design_constrains_the_rear_slip_rows_on_the_first_steps_only():
    """The "gcmpc" factory's design for a box with an additive channel (the slalom's) has the
    rear-slip row horizon of das.default_rear_slip_steps (11 at N = 15, named in its spec; a
    horizon that ends before step 11 keeps every rear-slip row), and its designs' online
    problems have no rear-slip rows beyond it; the yaw-rate and force rows keep every
    step. Without the horizon (rear_slip_steps=None) the rows are back."""
    from gcmpc_fmu.das import default_rear_slip_steps, design_spec

    spec = design_spec(box=_BOX)
    DEFAULT_REAR_SLIP_STEPS = default_rear_slip_steps(spec.horizon)
    assert spec.rear_slip_steps == DEFAULT_REAR_SLIP_STEPS == 11 and spec.horizon == 15
    # the free tail starts at k = 11 whatever the horizon: a horizon ending before keeps all
    assert design_spec(box=_BOX, horizon=20).rear_slip_steps == 11
    assert design_spec(box=_BOX, horizon=12).rear_slip_steps == 11
    for n in (11, 10, 7, 2):
        assert design_spec(box=_BOX, horizon=n).rear_slip_steps is None, n
    assert design_spec(box=_BOX, horizon=5, rear_slip_steps=3).rear_slip_steps == 3
    assert design_spec(box=UncertaintyBox()).rear_slip_steps is None  # other scenarios
    front, rear = axle_envelopes(spec.params, spec.box)
    cons = envelope_constraints(spec.params, front, rear, 15.0, spec.force_scale,
                                spec.r_max_form)
    sysm = augmented_system(spec.params, front, rear, 15.0, math.radians(1.0), spec.Ts,
                            spec.force_scale, spec.rear_slip, True, None, None, _BOX.additive)
    # the row tube_margins finds by Mx[:, 3] > 0 is the named alpha_r+ row, on (vy, r) only
    from gcmpc_fmu.schedule import REAR_SLIP_ROWS, VY_R_STATES
    assert np.flatnonzero(cons.Mx[:, 3] > 0)[0] == REAR_SLIP_ROWS[0]
    rs = cons.Mx[list(REAR_SLIP_ROWS)]
    assert np.all(rs[:, VY_R_STATES] != 0)
    assert np.all(np.delete(rs, np.r_[VY_R_STATES], axis=1) == 0)
    d = compute_design(spec, sysm, cons)
    np.testing.assert_array_equal(d.row_steps, [DEFAULT_REAR_SLIP_STEPS] * 2 + [spec.horizon] * 4)
    cd = GCMPC.from_design(d).cd
    ks = cd.rows_k[np.isin(cd.rows_i, (0, 1))]
    assert ks.max() == DEFAULT_REAR_SLIP_STEPS - 1
    assert cd.rows_k[np.isin(cd.rows_i, (2, 3, 4, 5))].max() == spec.horizon - 1
    d_all = compute_design(dataclasses.replace(spec, rear_slip_steps=None), sysm, cons)
    assert d_all.row_steps is None
    cd_all = GCMPC.from_design(d_all).cd
    assert cd_all.rows_k[np.isin(cd_all.rows_i, (0, 1))].max() == spec.horizon - 1
