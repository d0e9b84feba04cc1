"""SingleTrack FMU physics against the Python reference and the linear bicycle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gcmpc_fmu.vehicle import TireScales, VehicleParams, derivatives, outputs

FMI = ["fmi2", "fmi3"]
P = VehicleParams()


@pytest.mark.parametrize("fmi", FMI)
def test_c_forces_equal_python_reference_over_a_dense_slip_sweep(plant_fmus, make_plant, fmi):
    """Initial states vy0 (and r0) sweep both axles through the linear, peak and saturated range."""
    scales = {"Cf_scale": 1.2, "Cr_scale": 0.8, "mu_f_scale": 0.9, "mu_r_scale": 1.1,
              "Rmu_f_scale": 1.1, "Rmu_r_scale": 0.9}
    s = TireScales(Cf=1.2, Cr=0.8, mu_f=0.9, mu_r=1.1, Rmu_f=1.1, Rmu_r=0.9)
    delta = 0.02
    plant = make_plant(plant_fmus[fmi], initialize=False)
    names = ("alpha_f", "alpha_r", "Fyf", "Fyr", "ay", "beta")
    worst = 0.0
    n_sat = 0
    for vy0 in np.linspace(-12.0, 12.0, 241):
        for r0 in (-0.4, 0.0, 0.7):
            plant.slave.reset()
            plant.set(vx0=20.0, vy0=float(vy0), r0=r0, delta_cmd=delta, **scales)
            plant.initialize()
            got = dict(zip(names, plant.get(*names), strict=True))
            ref = outputs(np.array([0, 0, 0, 20.0, vy0, r0, 0.0]), delta, 0.0, P, s)
            for n in names:
                scale = max(abs(ref[n]), 1e-3 if n in ("Fyf", "Fyr") else 1e-12)
                worst = max(worst, abs(got[n] - ref[n]) / scale)
            n_sat += abs(ref["alpha_r"]) > math.atan(3 * P.mu * 1.1 * P.Fz_r / (0.8 * P.Cr))
    assert worst < 1e-9
    assert n_sat > 100  # the sweep did reach the saturated branch


def _fmu_run(plant, times, delta_of_t):
    rows = [plant.get("X", "Y", "psi", "vx", "vy", "r")]
    for t in times[:-1]:
        plant.set(delta_cmd=delta_of_t(t))
        plant.step(times[1] - times[0])
        rows.append(plant.get("X", "Y", "psi", "vx", "vy", "r"))
    return np.array(rows)


@pytest.mark.parametrize("fmi", FMI)
def test_sine_steer_matches_solve_ivp_on_the_python_reference(plant_fmus, make_plant, fmi):
    """20 m/s, 2 deg / 0.5 Hz sine steer, held over each 20 ms step (zero-order hold)."""
    Ts, n = 0.02, 200
    times = np.arange(n + 1) * Ts

    def delta_of_t(t: float) -> float:
        return math.radians(2.0) * math.sin(2 * math.pi * 0.5 * t)

    plant = make_plant(plant_fmus[fmi], start={"vx0": 20.0})
    got = _fmu_run(plant, times, delta_of_t)
    x = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    ref = [x[:6].copy()]
    for t in times[:-1]:
        d = delta_of_t(t)
        sol = solve_ivp(lambda _t, y, d=d: derivatives(y, d, 0.0, P), (t, t + Ts), x,
                        method="DOP853", rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        ref.append(x[:6].copy())
    ref = np.array(ref)
    scale = np.max(np.abs(ref), axis=0)
    err = np.max(np.abs(got - ref), axis=0) / scale
    assert np.all(err < 1e-6), dict(zip(("X", "Y", "psi", "vx", "vy", "r"), err, strict=True))
    assert np.max(np.abs(ref[:, 5])) > 0.1  # a real manoeuvre: yaw rate above 0.1 rad/s


@pytest.mark.parametrize("fmi", FMI)
def test_communication_step_not_a_multiple_of_h_int_lands_exactly(plant_fmus, make_plant, fmi):
    """A 20.5 ms step = 20 substeps of 1 ms + one of 0.5 ms; compare with a 0.5 ms-grid run."""
    a = make_plant(plant_fmus[fmi], start={"vx0": 20.0, "delta_cmd": 0.03})
    b = make_plant(plant_fmus[fmi], start={"vx0": 20.0, "delta_cmd": 0.03, "h_int": 5e-4})
    a.step(0.0205)
    for _ in range(41):
        b.step(5e-4)
    names = ("X", "Y", "psi", "vx", "vy", "r")
    # b took 41 substeps of 0.5 ms; a took 20 of 1 ms and one of 0.5 ms: same end time, RK4 agrees
    np.testing.assert_allclose(a.get(*names), b.get(*names), rtol=1e-9, atol=1e-12)
    if fmi == "fmi2":
        from fmpy.fmi2 import fmi2LastSuccessfulTime
        assert a.slave.getRealStatus(fmi2LastSuccessfulTime) == 0.0205


@pytest.mark.parametrize("fmi", FMI)
def test_small_angle_steady_cornering_matches_linear_yaw_gain(plant_fmus, make_plant, fmi):
    """r/delta = vx / (L + K_us vx^2), K_us = m (b/Cf - a/Cr) / L, at the measured vx."""
    delta = math.radians(0.02)  # the Fiala curvature changes the gain by ~(2-R) C |alpha|/(3 mu Fz)
    plant = make_plant(plant_fmus[fmi], start={"vx0": 20.0, "delta_cmd": delta})
    for _ in range(250):
        plant.step(0.02)
    r1, vx = plant.get("r", "vx")
    plant.step(0.02)
    r2 = plant.get("r")[0]
    assert abs(r2 - r1) < 1e-6 * abs(r1)  # steady
    L = P.a + P.b
    K_us = P.m * (P.b / P.Cf - P.a / P.Cr) / L
    gain = vx / (L + K_us * vx**2)
    assert r2 / delta == pytest.approx(gain, rel=0.01)
    assert abs(vx - 20.0) < 1e-3  # the sin(delta) drag is tiny at this angle
