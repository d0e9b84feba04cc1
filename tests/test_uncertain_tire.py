"""Uncertain tire envelopes: paper/notes oracles, soundness by sampling W, inverse round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from gcmpc_fmu.tire import FialaTire, fiala_force, fiala_stiffness
from gcmpc_fmu.uncertain_tire import (
    ZERO_BOX,
    UncertaintyBox,
    axle_envelopes,
    build_envelope,
)
from gcmpc_fmu.vehicle import VehicleParams

P = VehicleParams()
FRONT, REAR = axle_envelopes(P)


def test_oracles_table2_20_percent() -> None:
    assert P.Fz_f == pytest.approx(6845.0, abs=1.0)
    assert P.Fz_r == pytest.approx(5231.0, abs=1.0)
    assert math.degrees(REAR.alpha_peak_nominal) == pytest.approx(4.93, abs=0.005)
    assert math.degrees(REAR.alpha_peak_robust) == pytest.approx(3.32, abs=0.005)
    assert math.degrees(FRONT.alpha_peak_nominal) == pytest.approx(8.34, abs=0.005)
    assert math.degrees(FRONT.alpha_peak_robust) == pytest.approx(5.64, abs=0.005)
    assert FRONT.e_b == pytest.approx(0.20, abs=0.005)


def test_small_slip_stiffness_bounds_are_box_ends() -> None:
    # At alpha = 0 the local stiffness is C itself, so sup/inf are (1 +- s_C) C_n exactly.
    for env in (FRONT, REAR):
        assert float(env.C_bar(0.0)) == pytest.approx(env.tire.C, rel=1e-12)
        assert float(env.dC(0.0)) == pytest.approx(0.2 * env.tire.C, rel=1e-12)


@pytest.mark.parametrize("env", [FRONT, REAR], ids=["front", "rear"])
def test_sampled_forces_and_stiffness_inside_envelopes(env) -> None:
    rng = np.random.default_rng(1)
    n = 50_000
    t = env.tire
    C = t.C * rng.uniform(0.8, 1.2, n)
    mu = t.mu * rng.uniform(0.9, 1.1, n)
    R = t.R_mu * rng.uniform(0.9, 1.1, n)
    a = rng.uniform(-math.radians(19.9), math.radians(19.9), n)
    F = fiala_force(a, C, mu, R, t.Fz)
    K = fiala_stiffness(a, C, mu, R, t.Fz)
    tolF = 0.1  # N: the C grid (41 points) and the 0.01 deg interpolation, measured < 0.04 N
    assert np.all(env.sup(a) + tolF >= F)
    assert np.all(env.inf(a) - tolF <= F)
    # F = F_bar + g dF with |g| <= 1 (up to the same tolerance)
    g = (F - env.F_bar(a)) / np.maximum(env.dF(a), 1e-9)
    assert np.all(np.abs(g) <= 1.0 + tolF / np.maximum(env.dF(a), 1e-9))
    Kb, dK = env.C_bar(a), env.dC(a)
    assert np.all(np.abs(K - Kb) <= dK + 1e-6 * t.C)


def test_envelope_needs_the_c_grid_not_only_vertices() -> None:
    # At a slip past the stiff tire's saturation |F| is unimodal in C: the vertex-only envelope
    # misses the interior maximum, the grid does not (checked against a bounded 1-D optimizer).
    t = REAR.tire
    alpha = math.radians(5.0)
    mu, R = t.mu * 1.1, t.R_mu * 0.9
    res = minimize_scalar(lambda c: float(fiala_force(alpha, c, mu, R, t.Fz)),
                          bounds=(0.8 * t.C, 1.2 * t.C), method="bounded",
                          options={"xatol": 1e-3})
    best = float(res.fun)
    vertices = min(float(fiala_force(alpha, c, mu, R, t.Fz)) for c in (0.8 * t.C, 1.2 * t.C))
    assert best < vertices - 50.0  # the interior optimum is > 50 N beyond the vertices
    assert float(REAR.inf(alpha)) <= best + 0.1


def test_odd_even_symmetry() -> None:
    a = np.radians(np.linspace(0.0, 15.0, 77))
    for env in (FRONT, REAR):
        np.testing.assert_allclose(env.F_bar(-a), -env.F_bar(a), atol=1e-9)
        np.testing.assert_allclose(env.dF(-a), env.dF(a), atol=1e-9)
        np.testing.assert_allclose(env.C_bar(-a), env.C_bar(a), atol=1e-9)


def test_inverse_round_trip_and_clip() -> None:
    F = np.linspace(-FRONT.F_bar_max, FRONT.F_bar_max, 501)
    alpha = FRONT.inverse_F_bar(F)
    assert np.all(np.abs(alpha) <= FRONT.alpha_inv_max + 1e-12)
    np.testing.assert_allclose(FRONT.F_bar(alpha), F, atol=0.05)
    assert np.all(np.diff(alpha) < 0)  # force opposes slip
    assert float(FRONT.inverse_F_bar(10 * FRONT.F_bar_max)) == pytest.approx(-FRONT.alpha_inv_max)


def test_e_b_bounds_the_relative_front_error() -> None:
    a = np.radians(np.linspace(0.05, math.degrees(FRONT.alpha_inv_max), 300))
    assert np.all(FRONT.dF(a) <= FRONT.e_b * np.abs(FRONT.F_bar(a)) + 1e-9)


def test_zero_box_is_the_nominal_tire() -> None:
    f0 = build_envelope(FRONT.tire, ZERO_BOX)
    a = np.radians(np.linspace(-19.0, 19.0, 301))
    np.testing.assert_allclose(f0.F_bar(a), FRONT.tire.force(a), atol=0.02)
    assert np.all(f0.dF(a) == 0.0)
    assert f0.e_b == 0.0
    assert f0.alpha_peak_robust == pytest.approx(f0.alpha_peak_nominal)


def test_thirty_percent_box_is_wider() -> None:
    wide = build_envelope(FRONT.tire, UncertaintyBox(C=0.3))
    assert wide.alpha_peak_robust < FRONT.alpha_peak_robust
    assert wide.e_b == pytest.approx(0.3, abs=0.01)


@pytest.mark.parametrize("kw", [{"C": 1.2}, {"mu": -0.1}, {"R_mu": float("nan")}, {"n_C": 1}])
def test_bad_box_rejected(kw) -> None:
    with pytest.raises(ValueError, match="UncertaintyBox"):
        UncertaintyBox(**kw)


def test_bad_grid_and_ratio_rejected() -> None:
    with pytest.raises(ValueError, match="step"):
        build_envelope(FRONT.tire, step=0.0)
    with pytest.raises(ValueError, match="R_mu"):
        build_envelope(FialaTire(C=1e5, mu=1.0, R_mu=0.95, Fz=5000.0), UncertaintyBox(R_mu=0.1))
