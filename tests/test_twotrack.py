"""TwoTrack plant: load transfer sums, Magic Formula forces against an independent Python
evaluation, the Fiala fit of the nominal tires, and the small-slip yaw gain against SingleTrack."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description

from gcmpc_fmu.tire import fiala_force, fiala_peak
from gcmpc_fmu.vehicle import VehicleParams

WHEELS = ("fl", "fr", "rl", "rr")


def _starts(fmu):
    md = read_model_description(str(fmu))
    return {v.name: float(v.start) for v in md.modelVariables
            if v.causality == "parameter" and v.type in ("Real", "Float64")}


def _magic(alpha, B, C, D, E):
    x = B * alpha
    return -D * math.sin(C * math.atan(x - E * (x - math.atan(x))))


def _python_wheel_force(p, wheel, alpha, Fz, scales):
    """Independent evaluation of the documented tire law (docs/plants.md)."""
    ax = "f" if wheel[0] == "f" else "r"
    L = p["a"] + p["b"]
    Fz0 = 0.5 * p["m"] * p["g"] * (p["b"] if ax == "f" else p["a"]) / L
    dfz = (Fz - Fz0) / Fz0
    mu = p["mu"] * scales[f"mu_{ax}_scale"]
    C0 = p[f"pC_{ax}"]
    s = math.sin(math.pi / 2 * C0) * scales[f"Rmu_{ax}_scale"]
    C = 1.0 if s >= 1 else 2 - 2 / math.pi * math.asin(s)
    D = p[f"pD_{ax}"] * mu * Fz * (1 + p[f"pDz_{ax}"] * dfz)
    B = p[f"pB_{ax}"] * (1 + p[f"pBz_{ax}"] * dfz) * scales[f"C{ax}_scale"] * C0 / (mu * C)
    return _magic(alpha, B, C, D, p[f"pE_{ax}"])


def _cornering(make_plant, fmu, start, steer, seconds, inputs=None):
    plant = make_plant(fmu, start={"vx0": 15.0, **start})
    plant.set(delta_cmd=steer, **(inputs or {}))
    for _ in range(round(seconds / 0.02)):
        plant.step(0.02)
    return plant


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_load_transfer_sums_and_split(twotrack_fmus, make_plant, fmi):
    fmu = twotrack_fmus[fmi]
    p = _starts(fmu)
    plant = _cornering(make_plant, fmu, {"roll_stiffness_front": 0.6, "h_cg": 0.55,
                                         "track_f": 1.52, "track_r": 1.48},
                       0.04, 2.0, {"ax_cmd": 1.5})
    names = [f"Fz_{w}" for w in WHEELS] + ["ax", "ay", "Fzf", "Fzr"]
    fl, fr, rl, rr, ax, ay, Fzf, Fzr = plant.get(*names)
    m, g, b, L = p["m"], p["g"], p["b"], p["a"] + p["b"]
    assert ay > 3.0 and ax > 0.5  # a real cornering + accelerating state
    assert fl + fr + rl + rr == pytest.approx(m * g, rel=1e-12)
    assert Fzf == pytest.approx(fl + fr, rel=1e-12) and Fzr == pytest.approx(rl + rr, rel=1e-12)
    # longitudinal transfer m ax h / L off the front axle
    assert Fzf == pytest.approx(m * g * b / L - m * ax * 0.55 / L, rel=1e-9)
    # lateral transfer m ay h / track per axle, split by the roll-stiffness share
    assert (fr - fl) / 2 == pytest.approx(0.6 * m * ay * 0.55 / 1.52, rel=1e-9)
    assert (rr - rl) / 2 == pytest.approx(0.4 * m * ay * 0.55 / 1.48, rel=1e-9)
    assert fr > fl  # ay > 0 (left turn): the right (outer) wheels carry more


def test_magic_formula_forces_match_python(twotrack_fmus, make_plant):
    fmu = twotrack_fmus["fmi2"]
    p = _starts(fmu)
    scales = {"Cf_scale": 1.15, "Cr_scale": 0.9, "mu_f_scale": 0.85, "mu_r_scale": 1.05,
              "Rmu_f_scale": 0.97, "Rmu_r_scale": 0.9}
    plant = _cornering(make_plant, fmu, {}, 0.1, 1.0, scales)
    alphas = plant.get(*(f"alpha_{w}" for w in WHEELS))
    loads = plant.get(*(f"Fz_{w}" for w in WHEELS))
    forces = plant.get(*(f"Fy_{w}" for w in WHEELS))
    assert max(abs(a) for a in alphas) > math.radians(3)  # well into the nonlinear range
    for w, alpha, Fz, Fy in zip(WHEELS, alphas, loads, forces, strict=True):
        assert Fy == pytest.approx(_python_wheel_force(p, w, alpha, Fz, scales), rel=1e-10), w
    alpha_f, alpha_r, Fyf, Fyr = plant.get("alpha_f", "alpha_r", "Fyf", "Fyr")
    assert alpha_f == pytest.approx((alphas[0] + alphas[1]) / 2, rel=1e-12)
    assert alpha_r == pytest.approx((alphas[2] + alphas[3]) / 2, rel=1e-12)
    assert Fyf == pytest.approx(forces[0] + forces[1], rel=1e-12)
    assert Fyr == pytest.approx(forces[2] + forces[3], rel=1e-12)


def test_nominal_magic_formula_is_fitted_to_the_table_ii_fiala_axles(twotrack_fmus):
    """Same cornering stiffness per axle, same peak force and the same peak slip (0.1 deg)."""
    p = _starts(twotrack_fmus["fmi2"])
    v = VehicleParams()
    nominal = dict.fromkeys(["Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale",
                             "Rmu_f_scale", "Rmu_r_scale"], 1.0)
    for ax, C_axle, Fz_axle in (("f", v.Cf, v.Fz_f), ("r", v.Cr, v.Fz_r)):
        wheel = "fl" if ax == "f" else "rl"
        da = 1e-7
        stiffness = -(2 * _python_wheel_force(p, wheel, da, Fz_axle / 2, nominal)) / da
        assert stiffness == pytest.approx(C_axle, rel=1e-4)
        alpha = np.radians(np.linspace(0.01, 15, 15000))
        F = np.array([-2 * _python_wheel_force(p, wheel, a, Fz_axle / 2, nominal) for a in alpha])
        a_peak, F_peak = fiala_peak(C_axle, v.mu, v.Rmu_f if ax == "f" else v.Rmu_r, Fz_axle)
        assert F.max() == pytest.approx(abs(F_peak), rel=1e-4)
        assert alpha[F.argmax()] == pytest.approx(a_peak, abs=math.radians(0.1))
        # sliding: F(inf) / F_peak = sin(C pi/2) = R_mu / |F_peak/(mu Fz)|
        assert math.sin(p[f"pC_{ax}"] * math.pi / 2) * abs(F_peak) == pytest.approx(
            0.8 * Fz_axle, rel=1e-5)
        # at small slip the two tire laws agree (0.1 deg: within 3 %; at 1-3 deg the Magic
        # Formula is up to ~15 % of the peak above the Fiala curve, see docs/plants.md)
        a1 = math.radians(0.1)
        fiala = abs(fiala_force(a1, C_axle, v.mu, 0.8, Fz_axle))
        assert -2 * _python_wheel_force(p, wheel, a1, Fz_axle / 2, nominal) == pytest.approx(
            fiala, rel=0.03)


def test_small_slip_yaw_gain_matches_single_track(twotrack_fmus, plant_fmus, make_plant):
    """No load transfer (h_cg = 0), small steer: the steady yaw gain r/delta of the four-wheel car
    is within 2 % of the single-track's (and of the linear bicycle formula)."""
    steer = 0.004
    two = _cornering(make_plant, twotrack_fmus["fmi2"], {"h_cg": 0.0}, steer, 6.0)
    one = _cornering(make_plant, plant_fmus["fmi2"], {}, steer, 6.0)
    (r2, vx2), (r1, vx1) = two.get("r", "vx"), one.get("r", "vx")
    v = VehicleParams()
    L = v.a + v.b
    K_us = v.m / L * (v.b / v.Cf - v.a / v.Cr)  # understeer gradient [rad s^2/m]
    for r, vx in ((r1, vx1), (r2, vx2)):
        linear = vx / (L + K_us * vx**2) * steer
        assert r == pytest.approx(linear, rel=0.02)
    assert r2 / steer == pytest.approx(r1 / steer, rel=0.02)
