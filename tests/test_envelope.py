"""Envelope constraints and cost on hand-derived cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu.envelope import CostWeights, envelope_constraints, tracking_cost, yaw_rate_limit
from gcmpc_fmu.uncertain_tire import axle_envelopes
from gcmpc_fmu.vehicle import VehicleParams

P = VehicleParams()
FRONT, REAR = axle_envelopes(P)


def test_yaw_rate_forms() -> None:
    # Table II: (ab + b^2)/(a (a+b)) = (1.498 + 1.96)/(1.07 * 2.47) = 1.30841...
    factor = (1.07 * 1.40 + 1.40**2) / (1.07 * 2.47)
    assert yaw_rate_limit(P, 20.0, 0.9, "paper") == pytest.approx(factor * 0.9 * 9.81 / 20.0)
    assert yaw_rate_limit(P, 20.0, 0.9) == pytest.approx(0.9 * 9.81 / 20.0)
    assert factor == pytest.approx(1.31, abs=0.005)
    with pytest.raises(ValueError, match="form"):
        yaw_rate_limit(P, 20.0, 1.0, "beal")


def test_rows_on_hand_derived_states() -> None:
    vx = 20.0
    c = envelope_constraints(P, FRONT, REAR, vx)
    o = c.o_at(vx)
    np.testing.assert_allclose(o, np.ones(6))
    s_max = vx * math.tan(REAR.alpha_peak_robust)
    r_max = 0.9 * 9.81 / vx
    F_max = float(abs(FRONT.F_bar(FRONT.alpha_peak_robust)))
    assert F_max < 0.82 * P.mu * P.Fz_f  # the Fiala peak is below mu Fz
    # rear slip exactly at its limit (r = 0): row 0 active, row 1 at -1
    x = np.array([0, 0, 0, s_max, 0, 1.0])
    g = c.Mx @ x
    assert g[0] == pytest.approx(1.0) and g[1] == pytest.approx(-1.0)
    # vy - b r = 0 with r = r_max: yaw rows active, slip rows zero
    x = np.array([0, 0, 0, P.b * r_max, r_max, 1.0])
    g = c.Mx @ x
    np.testing.assert_allclose(g[:4], [0, 0, 1, -1], atol=1e-12)
    # input at the force limit (kN)
    g = c.Mu[:, 0] * (F_max / 1000.0)
    np.testing.assert_allclose(g, [0, 0, 0, 0, 1, -1], atol=1e-12)
    # at half the speed: slip bound halves, yaw bound doubles, force bound unchanged
    np.testing.assert_allclose(c.o_at(10.0), [0.5, 0.5, 2, 2, 1, 1])
    b = c.bounds(10.0)
    assert b.r_max == pytest.approx(0.9 * 9.81 / 10.0) and b.r_max_form == "sustainable"


def test_cost_is_the_tracking_error() -> None:
    w = CostWeights(W_vy=1.0, W_r=1e6, W_F=1e-10, W_dF=1e-7)
    c = tracking_cost(w, 1000.0)
    x = np.array([0.3, 0.1, 0.05, -0.2, 0.04, 1.0])
    want = (1.0 * 0.5**2 + 1e6 * 0.06**2) / c.cost_scale
    assert x @ c.Q @ x == pytest.approx(want)
    assert c.R[0, 0] * 2.0**2 == pytest.approx(1e-10 * 2000.0**2 / c.cost_scale)
    assert c.du_weight[0, 0] == pytest.approx(1e-7 * 1e6 / c.cost_scale)
    assert np.linalg.eigvalsh(c.Q).min() >= -1e-12
    with pytest.raises(ValueError, match="W_F"):
        CostWeights(W_F=0.0)


def test_slip_window_rows() -> None:
    vx = 20.0
    lo, hi = math.radians(-0.5), math.radians(1.5)
    c = envelope_constraints(P, FRONT, REAR, vx, window=(lo, hi))
    assert c.Mx.shape == (8, 6)
    o = c.o_at(vx)
    # (vy - b r) exactly at vx tan(hi): row 6 active; at vx tan(lo): row 7 active
    for z, row in ((math.tan(hi), 6), (math.tan(lo), 7)):
        x = np.array([0, 0, 0, vx * z + P.b * 0.1, 0.1, 1.0])
        assert (c.Mx @ x)[row] == pytest.approx(o[row])
    x = np.array([0, 0, 0, vx * math.tan(0.5 * (lo + hi)), 0.0, 1.0])
    assert np.all((c.Mx @ x)[6:] < o[6:])
    # a window entirely on the positive side gives a negative (normalized) lower-row bound
    c2 = envelope_constraints(P, FRONT, REAR, vx, window=(math.radians(1.0), math.radians(3.0)))
    assert c2.o_at(vx)[7] < 0
    with pytest.raises(ValueError, match="interval"):
        envelope_constraints(P, FRONT, REAR, vx, window=(0.02, 0.01))


@pytest.mark.parametrize("window", [None, (-0.02, 0.05), (0.01, 0.06)])
def test_bounds_over_a_speed_interval_are_the_smallest_inside_it(window) -> None:
    """o_at(vx, dv) is each row's smallest bound over [vx - dv, vx + dv] (the limits move with
    the speed while the model holds it): never above the bound at any speed of the interval,
    equal to it at the interval's end that binds, and o_at(vx) for dv = 0."""
    p = VehicleParams()
    front, rear = axle_envelopes(p)
    con = envelope_constraints(p, front, rear, 20.0, window=window)
    for vx, dv in ((20.0, 0.6), (30.0, 0.6), (8.0, 1.5)):
        o = con.o_at(vx, dv)
        grid = np.linspace(vx - dv, vx + dv, 201)
        inside = np.array([con.o_at(v) for v in grid])
        low = inside.min(axis=0)
        assert np.all(o <= low + 1e-12 * np.abs(low) + 1e-15)
        np.testing.assert_allclose(o, inside.min(axis=0), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(con.o_at(vx, 0.0), con.o_at(vx))
        # the yaw rows bind at the high end, the slip rows at the low end
        assert o[2] < con.o_at(vx)[2] and o[0] < con.o_at(vx)[0]
