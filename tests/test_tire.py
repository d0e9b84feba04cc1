"""Fiala tire reference (gcmpc_fmu.tire): closed forms vs independent numerics, Table II oracles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from gcmpc_fmu.tire import (
    fiala_force,
    fiala_peak,
    fiala_stiffness,
    saturation_slip,
    static_normal_loads,
)
from gcmpc_fmu.vehicle import VehicleParams

P = VehicleParams()
Fz_front, Fz_rear = static_normal_loads(P.m, P.a, P.b, P.g)
# (C, mu, R_mu, Fz): Table II axles and off-nominal corners of the uncertainty box
CASES = [
    (P.Cf, P.mu, P.Rmu_f, Fz_front),
    (P.Cr, P.mu, P.Rmu_r, Fz_rear),
    (0.8 * P.Cf, 1.1, 0.88, Fz_front),
    (1.2 * P.Cr, 0.9, 0.72, Fz_rear),
    (60000.0, 0.5, 1.0, 4000.0),
    (150000.0, 1.2, 0.3, 7000.0),
]


@pytest.mark.parametrize(("C", "mu", "R", "Fz"), CASES)
def test_peak_closed_form_matches_numerical_maximum(C, mu, R, Fz):
    alpha_sl = float(saturation_slip(C, mu, Fz))
    res = minimize_scalar(lambda a: float(fiala_force(a, C, mu, R, Fz)), bounds=(0.0, alpha_sl),
                          method="bounded", options={"xatol": 1e-12})
    alpha_peak, F_peak = fiala_peak(C, mu, R, Fz)
    assert alpha_peak == pytest.approx(res.x, rel=1e-5)
    assert F_peak == pytest.approx(res.fun, rel=1e-10)
    # the force at the closed-form slip is the closed-form peak (the printed "+" cubic is a typo)
    assert float(fiala_force(alpha_peak, C, mu, R, Fz)) == pytest.approx(F_peak, rel=1e-12)


@pytest.mark.parametrize(("C", "mu", "R", "Fz"), CASES)
def test_saturated_branch_and_continuity(C, mu, R, Fz):
    alpha_sl = float(saturation_slip(C, mu, Fz))
    beyond = np.linspace(alpha_sl * (1 + 1e-9), 1.4, 50)
    np.testing.assert_allclose(fiala_force(beyond, C, mu, R, Fz), -mu * R * Fz, rtol=1e-14)
    np.testing.assert_allclose(fiala_force(-beyond, C, mu, R, Fz), mu * R * Fz, rtol=1e-14)
    # both branches meet at the switch slip: the unsaturated polynomial gives -mu R Fz there
    below = float(fiala_force(alpha_sl * (1 - 1e-12), C, mu, R, Fz))
    above = float(fiala_force(alpha_sl * (1 + 1e-12), C, mu, R, Fz))
    assert below == pytest.approx(above, rel=1e-9)
    assert float(fiala_force(alpha_sl, C, mu, R, Fz)) == pytest.approx(-mu * R * Fz, rel=1e-12)


@pytest.mark.parametrize(("C", "mu", "R", "Fz"), CASES)
def test_local_stiffness_is_minus_the_slope(C, mu, R, Fz):
    alpha_sl = float(saturation_slip(C, mu, Fz))
    alpha = np.linspace(-0.98 * alpha_sl, 0.98 * alpha_sl, 101)
    h = 1e-6
    fd = -(fiala_force(alpha + h, C, mu, R, Fz) - fiala_force(alpha - h, C, mu, R, Fz)) / (2 * h)
    np.testing.assert_allclose(fiala_stiffness(alpha, C, mu, R, Fz), fd, rtol=1e-6, atol=1e-4 * C)
    assert float(fiala_stiffness(0.0, C, mu, R, Fz)) == pytest.approx(C, rel=1e-14)
    assert float(fiala_stiffness(1.1 * alpha_sl, C, mu, R, Fz)) == 0.0


def test_force_is_odd_and_linear_at_small_slip():
    alpha = np.linspace(-0.3, 0.3, 61)
    F = fiala_force(alpha, P.Cf, P.mu, P.Rmu_f, Fz_front)
    np.testing.assert_allclose(F, -fiala_force(-alpha, P.Cf, P.mu, P.Rmu_f, Fz_front), rtol=1e-14)
    small = 1e-7
    assert float(fiala_force(small, P.Cf, P.mu, P.Rmu_f, Fz_front)) == pytest.approx(-P.Cf * small,
                                                                                rel=1e-5)


def test_table_ii_oracles():
    assert Fz_front == pytest.approx(6845.0, abs=0.5)
    assert Fz_rear == pytest.approx(5231.0, abs=0.5)
    assert P.Fz_f == pytest.approx(Fz_front, rel=1e-15)
    assert P.Fz_r == pytest.approx(Fz_rear, rel=1e-15)
    a_r, F_r = fiala_peak(P.Cr, P.mu, P.Rmu_r, Fz_rear)
    a_f, _ = fiala_peak(P.Cf, P.mu, P.Rmu_f, Fz_front)
    assert np.degrees(a_r) == pytest.approx(4.93, abs=0.005)
    assert np.degrees(a_f) == pytest.approx(8.34, abs=0.005)
    assert -F_r / (P.mu * Fz_rear) == pytest.approx(0.816, abs=0.001)
    # robust peak slip (min over C in [0.8, 1.2], mu and R_mu in [0.9, 1.1] of nominal):
    # atan(q mu Fz / C) is smallest at the largest C, smallest mu and smallest R_mu
    a_r_rob, _ = fiala_peak(1.2 * P.Cr, 0.9 * P.mu, 0.9 * P.Rmu_r, Fz_rear)
    a_f_rob, _ = fiala_peak(1.2 * P.Cf, 0.9 * P.mu, 0.9 * P.Rmu_f, Fz_front)
    assert np.degrees(a_r_rob) == pytest.approx(3.32, abs=0.005)
    assert np.degrees(a_f_rob) == pytest.approx(5.64, abs=0.005)
    grid = [fiala_peak(c * P.Cr, m * P.mu, r * P.Rmu_r, Fz_rear)[0]
            for c in np.linspace(0.8, 1.2, 9) for m in (0.9, 1.0, 1.1) for r in (0.9, 1.0, 1.1)]
    assert min(grid) == pytest.approx(a_r_rob, rel=1e-12)
