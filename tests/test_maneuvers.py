"""Maneuver drivers: profiles against their definitions, the R140 reference angle, the ISO 3888-2
course and driver on the plant FMU, the new tire variations, scenario files round-tripping."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.campaign.spec import scenario_toml
from testbench.maneuvers import (
    DoubleLaneChangeDriver,
    LaneChangeCourse,
    RampSteerDriver,
    SineWithDwellDriver,
    StepSteerDriver,
    measure_reference_angle,
    sis_reference_angle,
)
from testbench.results import read_timeseries
from testbench.scenario import load_scenario
from testbench.tire_variation import TireVariation, half_widths, hold_for_correlation_time

times = np.arange(0.0, 5.0, 0.001)


R = 15.0  # handwheel / road-wheel ratio of the drivers below


def _profile(driver: object) -> tuple[np.ndarray, np.ndarray]:
    """The road-wheel request [deg] and its rate [deg/s]: the handwheel over the ratio."""
    out = np.array([driver.handwheel(float(t), {}) for t in times])  # type: ignore[attr-defined]
    return np.degrees(out[:, 0]) / R, np.degrees(out[:, 1]) / R


def test_sine_with_dwell_timing_and_amplitude() -> None:
    d = SineWithDwellDriver(reference_angle_deg=1.4, amplitude_factor=6.5, start=1.0,
                            steering_ratio=R)
    a, rate = _profile(d)
    A = 6.5 * 1.4
    f = 0.7
    # zero before the start and after completion of steer (start + 1/f + dwell)
    assert np.all(a[times < 1.0] == 0.0)
    assert d.end_of_steer == pytest.approx(1.0 + 1 / f + 0.5)
    assert np.all(np.abs(a[times >= d.end_of_steer + 1e-9]) == 0.0)
    # first peak +A at a quarter period, second peak -A at three quarters
    assert a.max() == pytest.approx(A, abs=1e-3)
    assert times[np.argmax(a)] == pytest.approx(1.0 + 0.25 / f, abs=1e-3)
    assert a.min() == pytest.approx(-A, abs=1e-9)
    held = np.isclose(a, -A, atol=1e-9)
    t_held = times[held]
    assert t_held[0] == pytest.approx(1.0 + 0.75 / f, abs=2e-3)
    assert t_held[-1] - t_held[0] == pytest.approx(0.5, abs=2e-3)
    inner = (times > t_held[0] + 0.002) & (times < t_held[-1] - 0.002)
    assert np.all(rate[inner] == 0.0) and np.allclose(a[inner], -A)
    # continuous everywhere (no jump larger than the rate bound times the sample spacing)
    assert np.max(np.abs(np.diff(a))) <= A * 2 * math.pi * f * 1e-3 * 1.01
    # the reported rate is the derivative (central differences away from the kinks)
    fd = np.gradient(a, times)
    smooth = (np.abs(times - 1.0) > 0.01) & (np.abs(times - d.end_of_steer) > 0.01)
    assert np.allclose(rate[smooth], fd[smooth], atol=0.05 * A)
    # mirrored run
    b, _ = _profile(SineWithDwellDriver(reference_angle_deg=1.4, direction="right",
                                        steering_ratio=R))
    assert np.allclose(b, -a)
    # the cap is on the handwheel: 300 deg (the regulation's cap), i.e. 300 / R at the road wheel
    capped = SineWithDwellDriver(reference_angle_deg=100.0, amplitude_factor=6.5, steering_ratio=R)
    assert capped.amplitude_deg == pytest.approx(300.0 / R)
    assert math.degrees(capped.handwheel(capped.start + 0.25 / 0.7)[0]) == pytest.approx(300.0)
    with pytest.raises(ValueError, match="direction"):
        SineWithDwellDriver(direction="up", steering_ratio=R)


def test_step_and_ramp_rates() -> None:
    a, rate = _profile(StepSteerDriver(angle_deg=-3.0, rate_deg_s=40.0, start=0.5,
                                       steering_ratio=R))
    rising = (times > 0.5) & (times < 0.5 + 3.0 / 40.0)
    assert np.allclose(np.gradient(a, times)[rising][2:-2], -40.0)
    assert np.allclose(rate[rising], -40.0, rtol=1e-12, atol=0)
    assert np.allclose(a[times >= 0.5 + 3.0 / 40.0], -3.0, rtol=0, atol=1e-12)
    assert np.all(a[times < 0.5] == 0.0)
    a, rate = _profile(RampSteerDriver(rate_deg_s=2.0, start=1.0, max_deg=5.0,
                                       steering_ratio=R))
    ramp = (times > 1.0) & (times < 3.5)
    assert np.allclose(a[ramp], 2.0 * (times[ramp] - 1.0))
    assert np.allclose(rate[ramp], 2.0, rtol=1e-12, atol=0)
    assert np.allclose(a[times >= 3.5], 5.0, rtol=0, atol=1e-12)
    assert np.all(rate[times >= 3.5] == 0.0)


def test_reference_angle_default_is_the_steady_state_value() -> None:
    sc = load_scenario("sine_with_dwell")
    A = sis_reference_angle()
    assert sc.driver_spec["reference_angle_deg"] == pytest.approx(A, abs=0.005)
    assert sc.vx0 == pytest.approx(80 / 3.6) and sc.ax == 0.0  # 80 km/h, coasting
    # the linear understeer-gradient value is below it (the Fiala tire softens)
    from gcmpc_fmu.vehicle import VehicleParams

    p, vx = VehicleParams(), 80 / 3.6
    K = p.m * (p.b / p.Cf - p.a / p.Cr) / p.L
    lin = math.degrees(0.3 * 9.80665 * (p.L + K * vx**2) / vx**2)
    assert 0.9 * A < lin < A


def test_reference_angle_measured_on_the_fmu(plant_fmus: dict[str, Path], tmp_path: Path) -> None:
    """The slowly increasing steer on the plant FMU gives A close to the steady-state value; the
    quasi-steady lag shrinks linearly with the rate, so extrapolating to rate 0 gets closer."""
    base = load_scenario("ramp_steer")
    meas = {}
    for rate in (0.5, 0.25):
        sc = base.with_overrides(driver_spec={**base.driver_spec, "rate_deg_s": rate},
                                 duration=round(0.5 + 2.5 / rate, 2))
        res = run_bench(sc, tmp_path / str(rate), plant_fmus["fmi2"], controller="none")
        assert res.ok, res.summary["error"]
        ts = read_timeseries(tmp_path / str(rate) / "timeseries.csv")
        meas[rate] = math.degrees(measure_reference_angle(ts["delta_driver"], ts["ay"]))
    A = sis_reference_angle()
    assert meas[0.25] == pytest.approx(A, rel=0.05)
    assert abs(2 * meas[0.25] - meas[0.5] - A) < abs(meas[0.25] - A)


def test_lane_change_course_dimensions() -> None:
    c = LaneChangeCourse(vehicle_width=1.7, x0=15.0)
    s = c.section_bounds()
    assert s[0][0] == 15.0 and s[-1][1] == pytest.approx(15.0 + 61.0)
    assert [b - a for a, b in s] == [12.0, 13.5, 11.0, 12.5, 12.0]
    (a1, b1, r1, l1), (a3, b3, r3, l3), (a5, b5, r5, l5) = c.lanes()
    assert l1 - r1 == pytest.approx(1.1 * 1.7 + 0.25)
    assert l3 - r3 == pytest.approx(1.7 + 1.0)
    assert l5 - r5 == pytest.approx(3.0)  # 1.3 W + 0.25 = 2.46 < 3 m minimum
    assert r3 - l1 == pytest.approx(1.0) and r5 == r1
    assert LaneChangeCourse(vehicle_width=2.2).widths[2] == pytest.approx(1.3 * 2.2 + 0.25)
    # the centre line is the lane centres inside the lanes
    assert np.allclose(c.centre_line(np.array([a1, b1])), (r1 + l1) / 2)
    assert np.allclose(c.centre_line(np.array([a3, b3])), (r3 + l3) / 2)
    assert np.allclose(c.centre_line(np.array([a5, b5 + 20])), (r5 + l5) / 2)
    # clearance: a centred straight pass of a narrow car is inside; offset by a lane is not
    X = np.linspace(0, 90, 400)
    assert c.clearance(X, c.centre_line(X), np.zeros_like(X), length=0.0).min() > 0
    assert c.clearance(X, np.zeros_like(X), np.zeros_like(X)).min() < 0


def test_lane_change_driver_keeps_the_vehicle_in_the_lanes(plant_fmus: dict[str, Path],
                                                           tmp_path: Path) -> None:
    sc = load_scenario("double_lane_change")
    res = run_bench(sc, tmp_path, plant_fmus["fmi2"], controller="none")
    assert res.ok, res.summary["error"]
    ts = read_timeseries(tmp_path / "timeseries.csv")
    drv = sc.driver(15.0)
    assert isinstance(drv, DoubleLaneChangeDriver)
    course = drv.course
    assert ts["X"][-1] > course.section_bounds()[-1][1]  # drove through the whole course
    clearance = course.clearance(ts["X"], ts["Y"], ts["psi"], length=4.2)
    assert np.isfinite(clearance).any()
    assert clearance.min() > 0.0  # no corner of the 4.2 m x 1.7 m footprint outside a lane
    # it did change lanes: the CG reached the side lane
    assert ts["Y"].max() > course.lanes()[1][2]


def test_switching_variation_visits_vertices_with_its_dwell() -> None:
    box = UncertaintyBox()
    tv = TireVariation(box, 4.0, "switching", hold=0.5, seed=3)
    w = dict(zip(["Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale", "Rmu_f_scale",
                  "Rmu_r_scale"], half_widths(box), strict=True))
    rows = [tv.scales(t) for t in np.arange(0.0, 4.0, 0.02)]
    for r in rows:
        for k, v in r.items():
            assert abs(abs(v - 1.0) - w[k]) < 1e-12  # always a vertex
    for k0 in range(8):  # constant inside each dwell interval
        seg = [tv.scales(t) for t in np.arange(k0 * 0.5, k0 * 0.5 + 0.5, 0.02)]
        assert all(s == seg[0] for s in seg)
    changes = sum(rows[i] != rows[i - 1] for i in range(1, len(rows)))
    assert 1 <= changes <= 7


def test_uniform_correlation_time() -> None:
    """Integral time scale of the interpolated uniform process = 3 hold / 4 (estimated from
    the empirical autocorrelation over many seeds)."""
    tc = 0.3
    hold = hold_for_correlation_time(tc)
    dt, n = 0.01, 2000
    lags = int(3 * hold / dt)
    acf = np.zeros(lags)
    for seed in range(40):
        tv = TireVariation(UncertaintyBox(), n * dt, "uniform", hold=hold, seed=seed)
        x = np.array([tv.scales(k * dt)["Cf_scale"] for k in range(n)]) - 1.0
        acf += np.array([np.mean(x[: n - j] * x[j:]) for j in range(lags)])
    rho = acf / acf[0]
    assert np.trapezoid(rho, dx=dt) == pytest.approx(tc, rel=0.1)
    with pytest.raises(ValueError, match="correlation time"):
        hold_for_correlation_time(0.0)


@pytest.mark.parametrize("name", ["sine_with_dwell", "step_steer", "ramp_steer",
                                  "double_lane_change", "slalom"])
def test_scenario_files_round_trip(name: str, tmp_path: Path) -> None:
    sc = load_scenario(name).with_overrides(vx0=12.5, tire_variation="switching", tire_hold=0.3,
                                            plant_parameters={"mu": 0.7})
    p = tmp_path / "s.toml"
    p.write_text(scenario_toml(sc))
    back = load_scenario(p)
    assert back.with_overrides(source=sc.source) == sc
