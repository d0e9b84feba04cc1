"""The speed cell channels of the AFI model (issue #11 item 1): the grid design's uncertainty
set covers the model at every speed of its cell."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gcmpc_fmu.afi import augmented_system
from gcmpc_fmu.schedule import DEFAULT_VX_GRID, vx_cells
from gcmpc_fmu.uncertain_tire import axle_envelopes
from gcmpc_fmu.vehicle import VehicleParams
from testbench.model_validity import prediction_ratio

P = VehicleParams()
FRONT, REAR = axle_envelopes(P)
SEED = 1211


def _true_derivative(vx, lin, e_b, s_F, x, u, dc, df, db):
    """d/dt [vy, r] of the uncertain AFI model at speed vx with the realization (dc, df, db),
    written from the physics (not from the matrices): rear force
    Fr_bar + df dFr - (Cz_bar + dc dCz)(z - z_hat), z = (vy - b r)/vx, front force
    u s_F (1 + db e_b)."""
    vy, r = x[3], x[4]
    z = (vy - P.b * r) / vx
    Fyr = lin.Fr_bar + df * lin.dFr - (lin.Cz_bar + dc * lin.dCz) * (z - lin.z_hat)
    Fyf = u[0] * s_F * (1.0 + db * e_b)
    return np.array([(Fyf + Fyr) / P.m - vx * r, (P.a * Fyf - P.b * Fyr) / P.Iz])


def test_cells_tile_the_grid():
    cells = vx_cells(DEFAULT_VX_GRID)
    assert len(cells) == len(DEFAULT_VX_GRID)
    for (lo, hi), v in zip(cells, DEFAULT_VX_GRID, strict=True):
        assert lo < v < hi
    for (_, hi), (lo, _) in itertools.pairwise(cells):
        assert hi == pytest.approx(lo)


@pytest.mark.parametrize("alpha_deg", [-2.0, 0.0, 3.0])
def test_cell_model_covers_every_speed_of_the_cell(alpha_deg):
    """Continuous time (exact, no discretization order involved): for speeds across the cell and
    every vertex of the tire box, the model's derivative lies in the grid model's set
    {A x + B u + Hc d : |d_i| <= |(Ex x + Eu u)_i|} (ratio <= 1); without the cell channels
    the far ends of the cell are outside."""
    print(f"seed={SEED}")
    rng = np.random.default_rng(SEED)
    worst_cell, worst_plain = 0.0, 0.0
    cells = vx_cells(DEFAULT_VX_GRID)
    for i in (0, 2, 5, len(cells) - 1):  # the low end, slalom speeds, the high end
        vg, cell = DEFAULT_VX_GRID[i], cells[i]
        ah = math.radians(alpha_deg)
        sc = augmented_system(P, FRONT, REAR, vg, ah, vx_cell=cell)
        s0 = augmented_system(P, FRONT, REAR, vg, ah)
        assert sc.H.shape[1] == 5 and s0.H.shape[1] == 3
        for _ in range(4):
            vx = rng.uniform(*cell)
            x = np.r_[rng.normal(0, 0.1, 3), rng.normal(0, 0.05 * vg), rng.normal(0, 0.3), 1.0]
            u = rng.normal(0, 2.0, 1)
            for dc, df, db in itertools.product((-1.0, 1.0), repeat=3):
                xd = _true_derivative(vx, sc.rear, sc.e_b, sc.force_scale, x, u, dc, df, db)
                rc = prediction_ratio(sc.A, sc.B, sc.Hc, sc.Ex, sc.Eu, x, u, xd, (3, 4))
                assert rc <= 1 + 1e-7, (vg, vx, rc)
                worst_cell = max(worst_cell, rc)
                r0 = prediction_ratio(s0.A, s0.B, s0.Hc, s0.Ex, s0.Eu, x, u, xd, (3, 4))
                worst_plain = max(worst_plain, r0)
    print(f"max ratio with the cell channels {worst_cell:.3f}, without {worst_plain:.3g}")
    assert worst_plain > 1.0  # the test would see a model that ignores the speed cell


def test_the_grid_speed_model_is_unchanged_at_the_grid_speed():
    """The nominal matrices (A, B, F, G) and the first three channels do not change."""
    s0 = augmented_system(P, FRONT, REAR, 15.0, 0.01)
    sc = augmented_system(P, FRONT, REAR, 15.0, 0.01, vx_cell=(13.75, 17.5))
    np.testing.assert_array_equal(s0.A, sc.A)
    np.testing.assert_allclose(s0.F, sc.F, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s0.G, sc.G, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s0.H, sc.H[:, :3], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(s0.Ex, sc.Ex[:3])
    with pytest.raises(ValueError, match="vx_cell"):
        augmented_system(P, FRONT, REAR, 15.0, 0.0, vx_cell=(16.0, 17.0))
