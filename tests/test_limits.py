"""The bench's true limits: the float form of the Fiala peak equals gcmpc_fmu.tire's."""

from __future__ import annotations

import numpy as np

from gcmpc_fmu.tire import fiala_peak
from gcmpc_fmu.vehicle import VehicleParams
from testbench.limits import _peak, true_limits

SEED = 20261215


def test_float_peak_equals_the_tire_module_bit_for_bit():
    print(f"seed={SEED}")
    rng = np.random.default_rng(SEED)
    for C, mu, R, Fz in zip(rng.uniform(2e4, 3e5, 20000), rng.uniform(0.1, 1.5, 20000),
                            rng.uniform(0.0, 1.0, 20000), rng.uniform(1e3, 2e4, 20000),
                            strict=True):
        a_ref, F_ref = fiala_peak(C, mu, R, Fz)
        a, F = _peak(float(C), float(mu), float(R), float(Fz))
        assert (a, F) == (float(a_ref), float(F_ref)), (C, mu, R, Fz)


def test_true_limits_follow_the_scales_in_force():
    """Lower friction lowers r_max and the peak slips; a stiffer rear tire peaks earlier."""
    p = VehicleParams()
    nom = true_limits(20.0, p, {})
    low = true_limits(20.0, p, {"mu_f_scale": 0.8, "mu_r_scale": 0.7})
    stiff = true_limits(20.0, p, {"Cr_scale": 1.2})
    assert low.r_max == p.mu * 0.7 * p.g / 20.0
    assert low.alpha_r_peak < nom.alpha_r_peak and low.alpha_f_peak < nom.alpha_f_peak
    assert low.Fyf_peak < nom.Fyf_peak
    assert stiff.alpha_r_peak < nom.alpha_r_peak and stiff.alpha_f_peak == nom.alpha_f_peak
