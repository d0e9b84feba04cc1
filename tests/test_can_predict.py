"""The ECU's motion predictor: the model is the vehicle's, the spread grows with the age."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcmpc_fmu.can.predict import MotionPredictor
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams, tire_forces

P = VehicleParams()
BOX = UncertaintyBox()


@pytest.mark.parametrize("state", [(20.0, 0.3, 0.25, 0.03), (12.0, -1.0, -0.6, -0.12),
                                   (30.0, 0.0, 0.05, 0.2)])
def test_derivative_is_the_vehicle_models(state) -> None:
    vx, vy, r, delta = state
    m = MotionPredictor(P, BOX, 0.02)
    m.measured(vx, vy, r)
    d = m.derivative(m.states, delta)
    for i, s in enumerate(m.scales):
        _, _, fyf, fyr = tire_forces(vx, vy, r, delta, P, s)
        want = [(fyf * np.cos(delta) + fyr) / P.m - vx * r,
                (P.a * fyf * np.cos(delta) - P.b * fyr) / P.Iz]
        assert d[i] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_spread_is_zero_at_a_sample_and_grows_with_the_age() -> None:
    m = MotionPredictor(P, BOX, 0.02)
    m.measured(20.0, 0.2, 0.3)
    assert np.all(m.err == 0)
    assert m.estimate() == (20.0, 0.2, 0.3)
    spreads = []
    for _ in range(8):
        m.predict(0.04)
        spreads.append(m.err.copy())
    assert all(np.all(b >= a - 1e-12) for a, b in itertools.pairwise(spreads))
    assert spreads[-1][1] > 0
    assert m.estimate()[2] == m.x[1]


def test_the_nominal_prediction_follows_the_nominal_car() -> None:
    """Predicted from an exact sample, the nominal row matches a fine Euler integration."""
    m = MotionPredictor(P, BOX, 0.02)
    m.measured(20.0, 0.0, 0.0)
    x = np.array([0.0, 0.0])
    for _ in range(5):
        m.predict(0.05)
        for _ in range(200):  # 0.1 ms Euler steps
            _, _, fyf, fyr = tire_forces(20.0, x[0], x[1], 0.05, P)
            dx = np.array([(fyf * np.cos(0.05) + fyr) / P.m - 20.0 * x[1],
                           (P.a * fyf * np.cos(0.05) - P.b * fyr) / P.Iz])
            x = x + 1e-4 * dx
    assert m.x == pytest.approx(x, rel=2e-3, abs=1e-4)
