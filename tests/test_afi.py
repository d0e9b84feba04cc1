"""AFI / augmented model: finite differences of the nonlinear plant, Delta existence, ZOH."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from gcmpc_fmu.afi import (
    afi_matrices,
    augmented_system,
    discretize_zoh,
    linear_bicycle,
    rear_linearization,
    reference_step,
    slip_window,
)
from gcmpc_fmu.tire import fiala_force, fiala_stiffness
from gcmpc_fmu.uncertain_tire import ZERO_BOX, axle_envelopes
from gcmpc_fmu.vehicle import VehicleParams, derivatives, tire_forces

P = VehicleParams()
FRONT, REAR = axle_envelopes(P)
FRONT0, REAR0 = axle_envelopes(P, ZERO_BOX)


def lateral_nl(vx: float, vy: float, r: float, Fyf: float) -> np.ndarray:
    """Nonlinear lateral dynamics with cos(delta) = 1, exact rear slip atan((vy - b r)/vx)."""
    Fyr = tire_forces(vx, vy, r, 0.0, P)[3]
    return np.array([(Fyf + Fyr) / P.m - vx * r, (P.a * Fyf - P.b * Fyr) / P.Iz])


def test_lateral_nl_is_the_vehicle_model_at_zero_steer() -> None:
    # At delta = 0, cos(delta) = 1 holds exactly: our helper equals gcmpc_fmu.vehicle.derivatives.
    vx, vy, r = 17.0, 0.4, 0.2
    Fyf = tire_forces(vx, vy, r, 0.0, P)[2]
    d = derivatives(np.array([0, 0, 0, vx, vy, r, 0.0]), 0.0, 0.0, P)
    np.testing.assert_allclose(lateral_nl(vx, vy, r, Fyf), d[4:6], rtol=1e-12)


@pytest.mark.parametrize("alpha_hat_deg", [-2.5, 0.0, 1.0, 3.0])
@pytest.mark.parametrize("vx", [8.0, 25.0])
def test_afi_matches_finite_differences(vx: float, alpha_hat_deg: float) -> None:
    """With the nominal tire (zero box) and rear_slip='tan', A_afi and c_afi are the exact
    first-order expansion of the nonlinear lateral dynamics about a point with
    atan((vy0 - b r0)/vx) = alpha_hat (any Fyf: the model is affine in it)."""
    ah = math.radians(alpha_hat_deg)
    r0 = 0.1
    vy0 = vx * math.tan(ah) + P.b * r0
    Fyf = -1500.0
    lin = rear_linearization(REAR0, ah, "tan")
    A, B, c = afi_matrices(P, vx, lin)
    h = 1e-6
    J = np.zeros((2, 2))
    for j, dx in enumerate(([h, 0.0], [0.0, h])):
        J[:, j] = (lateral_nl(vx, vy0 + dx[0], r0 + dx[1], Fyf)
                   - lateral_nl(vx, vy0 - dx[0], r0 - dx[1], Fyf)) / (2 * h)
    np.testing.assert_allclose(A, J, rtol=1e-5, atol=1e-6)
    x0 = np.array([vy0, r0])
    np.testing.assert_allclose(A @ x0 + B[:, 0] * Fyf + c, lateral_nl(vx, vy0, r0, Fyf),
                               rtol=1e-6, atol=1e-6)
    dB = (lateral_nl(vx, vy0, r0, Fyf + 1.0) - lateral_nl(vx, vy0, r0, Fyf - 1.0)) / 2.0
    np.testing.assert_allclose(B[:, 0], dB, rtol=1e-8)
    # Paper's small-angle form: stiffness not scaled by cos^2(alpha_hat).
    lin_a = rear_linearization(REAR0, ah, "angle")
    assert lin_a.Cz_bar * math.cos(ah) ** 2 == pytest.approx(lin.Cz_bar, rel=1e-12)
    assert A[1, 0] > 0.0  # +b C/(Iz vx): the notes' sign correction


def test_augmented_structure() -> None:
    s = augmented_system(P, FRONT, REAR, 20.0, math.radians(2.0))
    A_l, B_l = linear_bicycle(P, 20.0)
    np.testing.assert_array_equal(s.A[0:2, 0:2], A_l)
    np.testing.assert_array_equal(s.A[0:2, 2:3], B_l)
    assert not s.A[2].any() and not s.A[5].any()
    assert not s.A[3:5, 0:3].any() and not s.A[0:2, 3:6].any()
    np.testing.assert_allclose(s.B[:, 0], 1000.0 * np.array([0, 0, 0, 1 / P.m, P.a / P.Iz, 0]))
    hr = np.array([1 / P.m, -P.b / P.Iz]) * 1000.0
    np.testing.assert_allclose(s.Hc[3:5, 0], hr)
    np.testing.assert_allclose(s.Hc[3:5, 1], hr)
    np.testing.assert_allclose(s.Hc[3:5, 2], s.B[3:5, 0])
    assert s.Eu[2, 0] == pytest.approx(FRONT.e_b)
    n = augmented_system(P, FRONT, REAR, 20.0, math.radians(2.0), uncertain=False)
    assert not n.Ex.any() and not n.Eu.any()


def test_zoh_matches_scipy() -> None:
    s = augmented_system(P, FRONT, REAR, 12.0, math.radians(-1.5))
    Bc = np.hstack([s.B, s.Hc])
    Fd, Gd, *_ = cont2discrete((s.A, Bc, np.eye(6), np.zeros((6, 4))), 0.02, method="zoh")
    np.testing.assert_allclose(s.F, Fd, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.hstack([s.G, s.H]), Gd, rtol=1e-10, atol=1e-12)
    Fr, Gr = reference_step(P, 12.0)
    A_l, B_l = linear_bicycle(P, 12.0)
    Fd2, Gd2, *_ = cont2discrete((A_l, B_l, np.eye(2), np.zeros((2, 1))), 0.02, method="zoh")
    np.testing.assert_allclose(Fr, Fd2, rtol=1e-10)
    np.testing.assert_allclose(Gr, Gd2, rtol=1e-10)


def test_true_afi_equals_uncertain_model_for_some_bounded_delta() -> None:
    """For p in W (both axles), the AFI dynamics with the TRUE tire equal
    (A + Hc D Ex) x + (B + Hc D Eu) u for a diagonal D with |D_ii| <= 1: we solve for D by least
    squares over the matrix entries and check the residual and the bound."""
    rng = np.random.default_rng(7)
    vx = 15.0
    for _ in range(200):
        ah = math.radians(rng.uniform(-3.3, 3.3))
        pr = REAR.tire
        Cr = pr.C * rng.uniform(0.8, 1.2)
        mur = pr.mu * rng.uniform(0.9, 1.1)
        Rr = pr.R_mu * rng.uniform(0.9, 1.1)
        pf = FRONT.tire
        Cf = pf.C * rng.uniform(0.8, 1.2)
        muf = pf.mu * rng.uniform(0.9, 1.1)
        Rf = pf.R_mu * rng.uniform(0.9, 1.1)
        u_N = rng.uniform(-1, 1) * FRONT.F_bar_max
        s = augmented_system(P, FRONT, REAR, vx, ah)
        # True AFI (tan slip): true rear stiffness/force at ah; true front force at the slip that
        # F_bar_f^{-1} commands for u.
        Cz = float(fiala_stiffness(ah, Cr, mur, Rr, pr.Fz)) * math.cos(ah) ** 2
        Fr = float(fiala_force(ah, Cr, mur, Rr, pr.Fz))
        Ff = float(fiala_force(FRONT.inverse_F_bar(u_N), Cf, muf, Rf, pf.Fz))
        A_true = s.A.copy()
        m, Iz, b = P.m, P.Iz, P.b
        A_true[3:5, 3:5] = [[-Cz / (m * vx), b * Cz / (m * vx) - vx],
                            [b * Cz / (Iz * vx), -b * b * Cz / (Iz * vx)]]
        f0 = Fr + Cz * math.tan(ah)
        A_true[3:5, 5] = [f0 / m, -b * f0 / Iz]
        u = u_N / 1000.0
        B_true = s.B * (Ff / u_N)
        # Unknown d (3): vec(Hc diag(d) Ex) = sum_i d_i vec(h_i e_i'), same for Eu.
        cols = [np.concatenate([np.outer(s.Hc[:, i], s.Ex[i]).ravel(),
                                (s.Hc[:, i] * s.Eu[i, 0] * u)]) for i in range(3)]
        Mls = np.array(cols).T
        rhs = np.concatenate([(A_true - s.A).ravel(), (B_true[:, 0] - s.B[:, 0]) * u])
        d, *_ = np.linalg.lstsq(Mls, rhs, rcond=None)
        np.testing.assert_allclose(Mls @ d, rhs, atol=1e-9 * max(1.0, np.abs(rhs).max()))
        assert np.all(np.abs(d) <= 1.0 + 1e-6), d


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="vx"):
        augmented_system(P, FRONT, REAR, 0.0, 0.0)
    with pytest.raises(ValueError, match="rear_slip"):
        augmented_system(P, FRONT, REAR, 10.0, 0.0, rear_slip="sin")
    with pytest.raises(ValueError, match="Ts"):
        discretize_zoh(np.eye(2), np.ones((2, 1)), np.zeros((2, 0)), -1.0)


def test_slip_window_bounds_cover_the_rear_force_over_the_window() -> None:
    """Sound extension: for p in W and any slip in the window, the true rear force equals
    F_bar(a_hat) + g_f dF(a_hat) - (Cz_bar + g_c dCz)(z - z_hat) with |g_f|, |g_c| <= 1
    (z = tan alpha); without the window the point bounds do not cover it."""
    rng = np.random.default_rng(3)
    t = REAR.tire
    worst_point = 0.0
    for _ in range(300):
        ah = math.radians(rng.uniform(-2.0, 2.0))
        win = slip_window(REAR, ah, math.radians(1.0))
        lin = rear_linearization(REAR, ah, "tan", win)
        lin0 = rear_linearization(REAR, ah, "tan")
        C, mu, R = (t.C * rng.uniform(0.8, 1.2), t.mu * rng.uniform(0.9, 1.1),
                    t.R_mu * rng.uniform(0.9, 1.1))
        a = rng.uniform(*win)
        if abs(a - ah) < 1e-4:
            continue
        F_hat = float(fiala_force(ah, C, mu, R, t.Fz))
        g_f = (F_hat - lin.Fr_bar) / lin.dFr
        assert abs(g_f) <= 1.0 + 1e-3
        C_eff = -(float(fiala_force(a, C, mu, R, t.Fz)) - F_hat) / (math.tan(a) - lin.z_hat)
        assert abs(C_eff - lin.Cz_bar) <= lin.dCz * (1 + 1e-6) + 1.0
        worst_point = max(worst_point, abs(C_eff - lin0.Cz_bar) / lin0.dCz)
    assert worst_point > 1.0  # the point bounds alone are not sound away from a_hat


def test_slip_window_is_clipped_to_the_robust_range() -> None:
    pk = REAR.alpha_peak_robust
    lo, hi = slip_window(REAR, math.radians(3.0), math.radians(1.0))
    assert hi == pytest.approx(pk) and lo == pytest.approx(math.radians(2.0))
    with pytest.raises(ValueError, match="robust slip range"):
        slip_window(REAR, math.radians(4.0), math.radians(1.0))
