"""Regulation criteria against independent computations on synthetic trajectories with known
answers (tolerances below the change one sample of timing error makes), the FMVSS 126
amplitude rule, the ISO 3888-2 course, and a few short real runs on the SingleTrack FMU."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from gcmpc_fmu.vehicle import VehicleParams
from testbench.regulation.criteria import (
    G,
    amplitude_series,
    reference_angle_from_sis,
    sine_with_dwell_metrics,
    step_response_metrics,
)
from testbench.regulation.iso3888 import Iso3888Course, plan_path
from testbench.scenario import load_scenario

H = 0.02  # s, the bench's step
F, DWELL = 0.7, 0.5
START = 3.0 - 1.0 / F - DWELL  # s: completion of steer falls on the grid point t = 3.0 s
T_PEAK, PEAK = 2.5, 0.6  # s, rad/s: the yaw-rate peak after the reversal (a grid point)
TAIL = 0.5  # yaw rate at COS as a fraction of the peak; it decays linearly to 0 in 2.5 s
KAPPA, VX = 0.5, 20.0  # rad/s^2, m/s: psi = s KAPPA (t - BOS)^2 after BOS, constant speed


def _synthetic(direction: str, amplitude: float, offset_deg: float = 2.0
               ) -> dict[str, np.ndarray | float]:
    """A sine-with-dwell record with known BOS, COS, peak, ratios and displacement.

    The handwheel record is held, as the bench's: the profile sampled every H and applied over
    the step. BOS is the first sample at which the applied angle has reached 5 deg (the
    profile's own crossing, ``bos_profile``, lies between two samples), COS the first sample at
    which it is back at zero (a grid point here); the car responds from BOS."""
    s = 1.0 if direction == "left" else -1.0
    t = np.round(np.arange(0.0, 5.0 + H / 2, H), 10)
    w = 2 * math.pi * F
    tau = t - START
    hw = np.where(tau < 0.75 / F, amplitude * np.sin(w * tau), -amplitude)
    last = tau >= 0.75 / F + DWELL
    hw = np.where(last, amplitude * np.sin(w * (tau - DWELL)), hw)
    hw = s * np.where((tau < 0) | (tau > 1 / F + DWELL + 1e-9), 0.0, hw)
    bos_profile = START + math.asin(5.0 / amplitude) / w
    bos = float(t[np.nonzero(t >= bos_profile - 1e-12)[0][0]])  # the held angle is >= 5 deg
    cos_t = START + 1 / F + DWELL
    # yaw rate: a first lobe towards the first steer, the peak of the reversal at T_PEAK, then
    # from COS a linear tail TAIL * peak -> 0 over 2.5 s
    r = s * 0.3 * np.exp(-(((t - (START + 0.4)) / 0.1) ** 2))
    r -= s * PEAK * np.exp(-(((t - T_PEAK) / 0.15) ** 2))
    tail = (t >= cos_t) & (t <= cos_t + 2.5)
    r = np.where(tail, -s * PEAK * TAIL * (1 - (t - cos_t) / 2.5), r)
    psi = np.where(t > bos, s * KAPPA * (t - bos) ** 2, 0.0)
    vx = np.full_like(t, VX)
    vy = np.zeros_like(t)
    ay = np.where(t > bos, VX * s * 2 * KAPPA * (t - bos), 0.0)  # body ay = vx dpsi/dt (vy = 0)
    return {"t": t, "hw": np.radians(hw + offset_deg), "r": r, "psi": psi, "vx": vx, "vy": vy,
            "ay": ay, "bos": bos, "bos_profile": bos_profile, "cos": cos_t}


@pytest.mark.parametrize("direction", ["left", "right"])
def test_sine_with_dwell_criteria_match_an_independent_computation(direction: str) -> None:
    amp, A = 100.0, 20.0
    d = _synthetic(direction, amp)
    res = sine_with_dwell_metrics(d["t"], d["hw"], d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction=direction, amplitude_deg=amp, reference_angle_deg=A)
    s = 1.0 if direction == "left" else -1.0
    # BOS and COS as defined (5 deg towards the first steer; return to zero), offsets zeroed,
    # both read on the held record: the first sample at which the applied angle meets them
    assert res.bos_s == pytest.approx(d["bos"], abs=1e-9)
    assert res.cos_s == pytest.approx(d["cos"], abs=1e-9)
    assert res.zeroing_end_s < d["bos"] and res.zeroing_rate_held and res.error is None
    assert res.peak_yaw_rate_time_s == pytest.approx(T_PEAK, abs=1e-9)
    assert res.peak_yaw_rate == pytest.approx(-s * PEAK, rel=1e-6)
    # ratios at COS + 1.0 s and + 1.75 s on the linear tail: exact values
    exp1, exp175 = TAIL * (1 - 1.0 / 2.5), TAIL * (1 - 1.75 / 2.5)
    assert res.yaw_ratio_1s == pytest.approx(exp1, abs=1e-6)
    assert res.yaw_ratio_1_75s == pytest.approx(exp175, abs=1e-6)
    # one sample of timing error would move the ratio by TAIL / 2.5 * H = 0.004 (> 1e-6)
    assert abs(TAIL * (1 - (1.0 + H) / 2.5) - exp1) > 1e3 * 1e-6
    # displacement: integral of vx sin(psi - psi_BOS) over 1.07 s (quadrature), towards the
    # first steer; one sample of timing error would change it by ~vx sin(psi) H = 0.2 m
    exact, _ = quad(lambda u: VX * math.sin(KAPPA * u * u), 0.0, 1.07)
    assert res.lateral_displacement_m == pytest.approx(exact, abs=2e-3)
    assert abs(VX * math.sin(KAPPA * 1.07**2) * H) > 50 * 2e-3
    # S5.2.3.1's double integral of ay: vx KAPPA T^3 / 3 for this trajectory
    assert res.lateral_displacement_ay_m == pytest.approx(VX * KAPPA * 1.07**3 / 3, abs=2e-3)
    assert res.counts and res.amplitude_factor == pytest.approx(5.0)
    assert res.stable is True and res.passed is True  # 0.30 <= 0.35, 0.15 <= 0.20, 4.7 m
    block = res.as_summary()
    for key in ("standard", "yaw_ratio_1s", "yaw_ratio_1_75s", "lateral_displacement_m",
                "counts", "pass"):
        assert key in block
    assert block["standard"] == "FMVSS126"


def test_sine_with_dwell_limits_decide_the_verdict() -> None:
    A = 20.0
    d = _synthetic("left", 100.0)
    # a tail of 0.7 of the peak: 0.42 at 1.0 s > 0.35 -> unstable
    r = np.array(d["r"])
    tail = (d["t"] >= d["cos"]) & (d["t"] <= d["cos"] + 2.5)
    r[tail] *= 0.7 / TAIL
    res = sine_with_dwell_metrics(d["t"], d["hw"], r, d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=A)
    assert res.yaw_ratio_1s == pytest.approx(0.7 * 0.6, abs=1e-6) and not res.passed
    # a car that does not turn: displacement 0 fails on a counted run, is ignored below 5 A
    still = np.zeros_like(d["psi"])
    for amp, counts in ((100.0, True), (80.0, False)):
        e = _synthetic("left", amp)
        res = sine_with_dwell_metrics(e["t"], e["hw"], e["r"], e["vx"], e["vy"], still,
                                      e["ay"], direction="left", amplitude_deg=amp,
                                      reference_angle_deg=A)
        assert res.counts is counts and res.stable
        assert res.lateral_displacement_m == pytest.approx(0.0, abs=1e-12)
        assert res.passed is (not counts)
        assert res.responsive is (False if counts else None)


def test_bos_and_cos_read_the_held_record_the_same_way() -> None:
    """F6: the profile crosses 5 deg between two samples; the applied (held) angle reaches it
    at the next sample, which is BOS, as COS is the sample at which it is back at zero (the
    profile's zero, 2.9286 s on the bench's runs, lies before it)."""
    d = _synthetic("left", 100.0)
    assert d["bos"] - d["bos_profile"] > 1e-3  # between grid points
    res = sine_with_dwell_metrics(d["t"], d["hw"], d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=20.0)
    grid = np.asarray(d["t"])
    for instant in (res.bos_s, res.cos_s):
        assert np.min(np.abs(grid - instant)) < 1e-12  # both on a sample of the held record
    hw = np.degrees(np.asarray(d["hw"])) - 2.0
    k = int(np.argmin(np.abs(grid - res.bos_s)))
    assert hw[k] >= 5.0 > hw[k - 1]  # the first sample at 5 deg
    # on the bench's own profile (steer from 1.00 s, 5 A of A = 23.1 deg): BOS at the sample
    # where the applied angle steps to 10.1 deg, COS at the sample where it is zero again
    from testbench.maneuvers import SineWithDwellDriver

    drv = SineWithDwellDriver(reference_angle_deg=23.1 / 15.0, amplitude_factor=5.0,
                              steering_ratio=15.0)
    h = np.array([drv.handwheel(x)[0] for x in grid])
    res = sine_with_dwell_metrics(grid, h, d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=5 * 23.1,
                                  reference_angle_deg=23.1)
    assert res.bos_s == pytest.approx(1.02, abs=1e-9)
    assert res.cos_s == pytest.approx(2.94, abs=1e-9)


@pytest.mark.parametrize("amplitude", [20.0, 24.0, 26.0, 30.0])
def test_small_amplitudes_are_judged(amplitude: float) -> None:
    """F1: below ~31 deg the 0.1 s averaged rate stays above 75 deg/s for less than 200 ms; the
    zeroing range still ends before the steer (at the onset of the first excursion), not at
    the reversal, and the stable record passes (24 deg = 1.5 A of A = 16 deg, the 10:1 car)."""
    d = _synthetic("left", amplitude)
    res = sine_with_dwell_metrics(d["t"], d["hw"], d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=amplitude,
                                  reference_angle_deg=16.0)
    assert res.zeroing_end_s <= d["bos"]
    assert res.bos_s == pytest.approx(d["bos"], abs=1e-9)
    assert res.cos_s == pytest.approx(3.0, abs=1e-9)
    assert res.yaw_ratio_1s == pytest.approx(TAIL * (1 - 1.0 / 2.5), abs=1e-6)
    assert res.error is None and res.stable is True and res.passed is True


def test_a_run_that_cannot_be_measured_is_invalid_not_failed() -> None:
    """F1: no steering above 75 deg/s before the steer has moved 5 deg (a slow steer), or no
    completion of steer in the record: BOS / COS not found, the run is invalid (``pass`` None,
    an error saying what was not found, no margins), never a FAIL of S5.2.1 / S5.2.2."""
    d = _synthetic("left", 100.0)
    t = np.asarray(d["t"])
    slow = np.radians(np.clip(t - 1.0, 0.0, None) * 20.0)  # a 20 deg/s ramp: no zeroing end
    res = sine_with_dwell_metrics(t, slow, d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=20.0)
    assert res.passed is None and res.stable is None and not res.valid
    assert "zeroing range" in res.error and res.margins() == {}
    assert res.as_summary()["pass"] is None and res.as_summary()["error"] == res.error
    cut = t <= 2.5  # the record ends in the dwell: no COS
    res = sine_with_dwell_metrics(*(np.asarray(d[k])[cut] for k in ("t", "hw", "r", "vx", "vy",
                                                                     "psi", "ay")),
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=20.0)
    assert res.passed is None and "COS" in res.error
    # 16 deg at 0.7 Hz: the steering rate peaks at 70 deg/s, never 75
    e = _synthetic("left", 16.0)
    res = sine_with_dwell_metrics(e["t"], e["hw"], e["r"], e["vx"], e["vy"], e["psi"], e["ay"],
                                  direction="left", amplitude_deg=16.0, reference_angle_deg=16.0)
    assert res.passed is None and "zeroing range" in res.error


def test_regulation_margins() -> None:
    """F4: the margins of the criteria: 1 - ratio / limit, displacement / required - 1 on a
    counted run (>= 0 exactly when the criterion is met)."""
    d = _synthetic("left", 100.0)
    res = sine_with_dwell_metrics(d["t"], d["hw"], d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=20.0)
    m = res.as_summary()["margins"]
    assert m["yaw_ratio_1s"] == pytest.approx(1 - res.yaw_ratio_1s / 0.35)
    assert m["yaw_ratio_1_75s"] == pytest.approx(1 - res.yaw_ratio_1_75s / 0.20)
    assert m["lateral_displacement"] == pytest.approx(res.lateral_displacement_m / 1.83 - 1)
    low = sine_with_dwell_metrics(d["t"], d["hw"], d["r"], d["vx"], d["vy"], d["psi"], d["ay"],
                                  direction="left", amplitude_deg=100.0, reference_angle_deg=25.0)
    assert not low.counts and "lateral_displacement" not in low.margins()


def test_amplitude_series_follows_s7_9() -> None:
    a = amplitude_series(23.1)
    assert a[0] == pytest.approx(1.5 * 23.1) and a[-1] == 270.0
    assert np.allclose(np.diff(a[:-1]), 0.5 * 23.1) and a[-2] < 270.0 < a[-2] + 0.5 * 23.1
    assert amplitude_series(45.0)[-1] == pytest.approx(6.5 * 45.0)  # 292.5: > 270, <= 300
    capped = amplitude_series(50.0)  # 6.5 A = 325 > 300: final run 300
    assert capped[-1] == 300.0 and max(capped) == 300.0
    assert amplitude_series(40.0)[-2:] == [pytest.approx(260.0), 270.0]


def test_the_campaign_sine_with_dwell_reaches_the_regulations_series() -> None:
    """F5: 270 deg is the floor of the final run, 300 deg the cap: the driver's default cap and
    the campaign scenario's are 300 deg (the final run for A = 45 deg, 292.5 deg, is not cut),
    and the falsification searches the whole series of the scenario's car (1.5 A to 270 deg)."""
    import tomllib

    from testbench.maneuvers import SineWithDwellDriver

    cap = max(amplitude_series(50.0))  # 300
    assert load_scenario("sine_with_dwell").driver_spec["max_deg"] == cap
    assert SineWithDwellDriver(steering_ratio=15.0).max_deg == cap
    drv = SineWithDwellDriver(reference_angle_deg=45.0 / 15.0, amplitude_factor=6.5,
                              steering_ratio=15.0)
    assert abs(drv.amplitude_deg) * 15.0 == pytest.approx(amplitude_series(45.0)[-1])  # 292.5
    repo = Path(__file__).resolve().parents[1]
    f = tomllib.loads((repo / "campaigns" / "falsify-sine-with-dwell.toml").read_text())
    assert f["maneuvers"][0]["scenario"] == "sine_with_dwell"
    A = load_scenario("sine_with_dwell").driver_spec["reference_angle_deg"] * 15.0  # 21.0
    lo, hi = f["search"]["driver"]["amplitude_factor"]
    series = amplitude_series(A)
    assert lo * A == pytest.approx(series[0]) and hi * A == pytest.approx(series[-1], abs=1e-6)


def test_reference_angle_is_the_regression_at_0_3_g() -> None:
    ay = np.linspace(0.0, 0.55 * G, 400)
    hw = np.radians(7.0 * ay + 0.6 * np.maximum(ay - 0.45 * G, 0.0) ** 2)  # nonlinear above band
    assert reference_angle_from_sis(hw, ay) == pytest.approx(round(7.0 * 0.3 * G, 1))
    assert reference_angle_from_sis(-hw, -ay) == pytest.approx(round(7.0 * 0.3 * G, 1))
    with pytest.raises(ValueError, match="did not sweep"):
        reference_angle_from_sis(hw[:20], ay[:20])


def test_step_response_metrics_of_a_second_order_response() -> None:
    h, t0, rise = 0.001, 0.5, 0.05
    t = np.arange(0.0, 6.0, h)
    hw = np.clip((t - t0) / rise, 0.0, 1.0) * 0.5
    t50 = t0 + rise / 2
    zeta, wn, gain = 0.5, 8.0, 0.2
    wd = wn * math.sqrt(1 - zeta**2)

    def x(u: float) -> float:
        if u <= 0:
            return 0.0
        return gain * (1 - math.exp(-zeta * wn * u) * (math.cos(wd * u)
                                                       + zeta / math.sqrt(1 - zeta**2)
                                                       * math.sin(wd * u)))

    r = np.array([x(u) for u in t - t50])
    m = step_response_metrics(t, hw, r)
    assert m.steady_state == pytest.approx(gain, rel=1e-6)
    assert m.overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
                                        abs=1e-4)
    assert m.peak_response_time_s == pytest.approx(math.pi / wd, abs=2 * h)
    t90 = brentq(lambda u: x(u) - 0.9 * gain, 1e-6, math.pi / wd)
    assert m.response_time_s == pytest.approx(t90, abs=1e-4)
    # the mirrored (right) step gives the same times and a negative steady state
    mm = step_response_metrics(t, -hw, -r)
    assert mm.steady_state == pytest.approx(-gain) and mm.overshoot == pytest.approx(m.overshoot)


def test_iso3888_course_and_cone_check() -> None:
    c = Iso3888Course(vehicle_width=1.70, vehicle_length=4.2, x0=10.0)
    (l1, l3, l5) = c.lanes()
    assert c.length == pytest.approx(61.0)
    assert l1[3] - l1[2] == pytest.approx(1.1 * 1.7 + 0.25)
    assert l3[3] - l3[2] == pytest.approx(1.7 + 1.0)
    assert l5[3] - l5[2] == pytest.approx(3.0)  # 1.3 W + 0.25 = 2.46 < 3 m minimum
    assert l3[2] - l1[3] == pytest.approx(1.0)  # the lateral offset
    assert l5[2] == pytest.approx(l1[2])
    assert (l1[0], l3[0], l5[0]) == pytest.approx((10.0, 35.5, 59.0))
    # centred in lane 1: clearance (w1 - W) / 2 on both sides; 0.3 m off-centre touches
    X = np.array([16.0, 16.0, 16.0])
    clear = c.clearance(X, np.array([0.0, 0.3, -0.3]), np.zeros(3))
    assert clear[0] == pytest.approx((1.1 * 1.7 + 0.25 - 1.7) / 2)
    assert clear[1] < 0 and clear[2] < 0
    # yawed at the centre: the front-left corner is at 2.1 sin(psi) + 0.85 cos(psi)
    w1 = 1.1 * 1.7 + 0.25
    for deg in (5.0, 8.0):
        corner = 2.1 * math.sin(math.radians(deg)) + 0.85 * math.cos(math.radians(deg))
        got = c.clearance(X[:1], np.zeros(1), np.radians([deg]))[0]
        assert got == pytest.approx(w1 / 2 - corner, abs=1e-9)
    assert c.clearance(X[:1], np.zeros(1), np.radians([8.0]))[0] < 0
    # the planned path keeps the footprint inside the lanes (small-angle plan, exact check)
    p = plan_path(c, 50 / 3.6)
    y, psi, _ = p.at(p.x)
    assert np.min(c.clearance(p.x, y, psi)) > 0.0


@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
def test_regulation_scenarios_give_the_regulations_handwheel_inputs(model: str) -> None:
    """The bundled scenarios' road-wheel [driver] tables, driven at the steering ratio of the
    bundled plant's vehicle, turn the handwheel as the regulations define it (and as the
    procedures set it from their handwheel definitions)."""
    from testbench.plant_interface import bundled_interface
    from testbench.regulation import procedures as proc

    ratio = bundled_interface(model).vehicle_params().steering_ratio
    assert ratio == VehicleParams().steering_ratio == 15.0
    for name in ("fmvss126_sis", "fmvss126_sine_with_dwell", "iso7401_step_steer", "iso3888_2"):
        sc = load_scenario(name)
        assert "steering_ratio" not in sc.driver_spec  # the vehicle owns the ratio
        assert sc.driver(ratio).steering_ratio == ratio
    sis = load_scenario("fmvss126_sis").driver(ratio)
    angle, rate = sis.handwheel(2.5, {})
    assert math.degrees(rate) == pytest.approx(proc.SIS_RATE_HW_DEG_S, rel=1e-12)
    assert math.degrees(angle) == pytest.approx(proc.SIS_RATE_HW_DEG_S * 2.0, rel=1e-12)
    assert sis.max_deg * ratio == pytest.approx(proc.SIS_MAX_HW_DEG)
    swd = load_scenario("fmvss126_sine_with_dwell").driver(ratio)
    # A = 1.40 deg road wheel = 21.0 deg handwheel, the bench's sine_with_dwell A
    assert swd.reference_angle_deg * ratio == pytest.approx(21.0)
    assert swd.reference_angle_deg == load_scenario("sine_with_dwell").driver_spec[
        "reference_angle_deg"]
    peak = swd.start + 0.25 / swd.frequency_hz
    assert math.degrees(swd.handwheel(peak, {})[0]) == pytest.approx(6.5 * 21.0, rel=1e-9)
    assert swd.max_deg == max(amplitude_series(50.0))  # the S7.9.4 cap, handwheel
    step = load_scenario("iso7401_step_steer").driver(ratio)
    assert math.degrees(step.handwheel(step.start + 0.01, {})[1]) == pytest.approx(
        proc.ISO7401_RATE_HW_DEG_S, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Short real runs on the SingleTrack FMU
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def single_track(plant_fmus: dict[str, Path]):  # type: ignore[no-untyped-def]
    from testbench.regulation.procedures import Controllers, PlantUnderTest

    return PlantUnderTest.load(plant_fmus["fmi2"]), Controllers()


def test_reference_angle_on_the_plant(single_track, tmp_path: Path) -> None:  # type: ignore
    from testbench.maneuvers import sis_reference_angle
    from testbench.regulation.procedures import measure_reference_angle

    put, ctl = single_track
    ref = measure_reference_angle(put, tmp_path, ctl)
    steady = sis_reference_angle(params=ref.vehicle) * ref.vehicle.steering_ratio
    # the ramp's lag only adds angle: within 15 % above the steady-state turn, both directions
    assert steady <= ref.A_deg <= 1.15 * steady
    assert ref.per_direction["left"] == ref.per_direction["right"]
    assert ref.max_ay["left"] > 0.5 * G  # the run swept past 0.5 g as S7.6 asks
    block = json.loads((tmp_path / "sis-left" / "summary.json").read_text())["regulation"]
    assert block["A_deg"] == ref.per_direction["left"]
    # the recorded handwheel turned at the regulation's 13.5 deg/s (handwheel degrees), the
    # road-wheel request at that over the vehicle's ratio
    from testbench.regulation.procedures import SIS_RATE_HW_DEG_S
    from testbench.results import read_timeseries

    ts = read_timeseries(tmp_path / "sis-left" / "timeseries.csv")
    ramp = (ts["t"] > 1.0) & (ts["t"] < 3.0)
    assert np.allclose(np.degrees(np.gradient(ts["handwheel"], ts["t"]))[ramp],
                       SIS_RATE_HW_DEG_S, rtol=1e-6)
    assert np.allclose(ts["delta_driver"] * ref.vehicle.steering_ratio, ts["handwheel"],
                       rtol=1e-12, atol=1e-15)


def test_gcmpc_passes_the_largest_run_and_the_unassisted_car_spins(single_track,  # type: ignore
                                                                    tmp_path: Path) -> None:
    from testbench.regulation.procedures import sine_with_dwell_run

    put, ctl = single_track
    A = 23.1
    g = sine_with_dwell_run(put, ctl, "gcmpc", A, 270.0, "right", tmp_path / "g")
    assert g["counts"] and g["pass"], g
    assert g["lateral_displacement_m"] >= 1.83 and g["yaw_ratio_1s"] <= 0.35
    n = sine_with_dwell_run(put, ctl, "none", A, 6.5 * A, "left", tmp_path / "n")
    assert n["counts"] and not n["pass"] and n["yaw_ratio_1s"] > 0.35, n
    from testbench.results import read_timeseries

    hw = read_timeseries(tmp_path / "g" / "timeseries.csv")["handwheel"]
    assert float(np.max(np.abs(np.degrees(hw)))) == pytest.approx(270.0, rel=1e-9)
    on_disk = json.loads((tmp_path / "g" / "summary.json").read_text())["regulation"]
    assert on_disk["pass"] is True and on_disk["standard"] == "FMVSS126"


def test_a_quick_steering_ratio_series_first_run_is_judged(plant_fmus: dict[str, Path],
                                                          tmp_path: Path) -> None:
    """F1 on the plant: the bundled SingleTrack with a 10:1 steer-by-wire ratio (its interface
    with only ``steering_ratio`` changed): A = 16.0 deg, the series' first run is 24 deg. Its
    zeroing range ends before the steer and the run is judged (it passes: the car is stable
    at 1.5 A), instead of an unmeasured FAIL."""
    from testbench.plant_interface import PlantInterface
    from testbench.regulation.procedures import (
        Controllers,
        PlantUnderTest,
        measure_reference_angle,
        sine_with_dwell_run,
    )

    repo = Path(__file__).resolve().parents[1]
    src = (repo / "testbench" / "interfaces" / "SingleTrack.toml").read_text()
    txt = src.replace("steering_ratio = 15.0", "steering_ratio = 10.0", 1)
    assert txt != src
    (tmp_path / "SingleTrack-10.toml").write_text(txt)
    put = PlantUnderTest.load(plant_fmus["fmi2"],
                              PlantInterface.load(tmp_path / "SingleTrack-10.toml"))
    ctl = Controllers()
    ref = measure_reference_angle(put, tmp_path / "sis", ctl)
    assert ref.vehicle.steering_ratio == 10.0 and ref.A_deg == pytest.approx(16.0, abs=0.5)
    first = amplitude_series(ref.A_deg)[0]
    for c in ("none", "gcmpc"):
        b = sine_with_dwell_run(put, ctl, c, ref.A_deg, first, "left", tmp_path / c)
        assert b.get("error") is None, b
        assert b["zeroing_end_s"] <= b["bos_s"] < 1.1 and b["cos_s"] == pytest.approx(2.94)
        assert b["stable"] is True and b["pass"] is True


def test_regulation_runs_score_the_regulation_margins(single_track,  # type: ignore
                                                      tmp_path: Path) -> None:
    """F4: a judged run's robustness entry has the regulation criteria as ``regulation/<name>``
    margins, and its ``min`` takes them in: the unassisted car spinning at 6.5 A fails S5.2.1.
    The same judging of a campaign run of the ``sine_with_dwell`` scenario (``judge_run``)."""
    from testbench.regulation.judge import judge_run
    from testbench.regulation.procedures import sine_with_dwell_run

    put, ctl = single_track
    A = 23.1
    b = sine_with_dwell_run(put, ctl, "none", A, 6.5 * A, "left", tmp_path / "n")
    summary = json.loads((tmp_path / "n" / "summary.json").read_text())
    rob = summary["robustness"]
    assert rob["regulation/yaw_ratio_1s"] == pytest.approx(1 - b["yaw_ratio_1s"] / 0.35)
    assert rob["regulation/yaw_ratio_1s"] < 0 and rob["regulation/yaw_ratio_1_75s"] < 0
    assert rob["regulation/lateral_displacement"] > 0  # it does turn (then spins)
    assert "yaw_rate/robust" in rob and rob["min"] == min(
        v for k, v in rob.items() if k not in ("min", "argmin") and v is not None)
    # campaign-style runs (build_setup + run_scenario, as a campaign or a falsification builds
    # them) of the bundled scenarios: A = 1.40 deg road wheel = 21.0 deg handwheel, 6.5 A
    from testbench.master import run_scenario
    from testbench.results import Columns, read_timeseries
    from testbench.run_setup import build_setup

    for name in ("fmvss126_sine_with_dwell", "sine_with_dwell"):
        setup = build_setup(load_scenario(name), put.fmu, "none", interface=put.interface)
        run_scenario(setup, tmp_path / name)
        ts = read_timeseries(tmp_path / name / "timeseries.csv")
        block = judge_run(setup, ts)
        assert block is not None and block["A_deg"] == pytest.approx(21.0)
        # the same from the master's column view of the rows (what a hook there would pass)
        rows = [{k: v[i] for k, v in ts.items()} for i in range(len(ts["t"]))]
        again = judge_run(setup, Columns(rows))
        assert again is not None and again["margins"] == block["margins"]
        assert block["amplitude_deg"] == pytest.approx(6.5 * 21.0)
        if name == "fmvss126_sine_with_dwell":  # 4.9 s: judged, the spinning car fails
            assert block["pass"] is False and block["margins"]["yaw_ratio_1s"] < 0
        else:  # 4.7 s ends before COS + 1.75 s (4.69 s; last sample 4.68 s): not judged
            assert block["pass"] is None and block["margins"] == {}
            assert "COS + 1.75 s" in block["error"]
    assert judge_run(build_setup(load_scenario("step_steer"), put.fmu, "none",
                                 interface=put.interface), {}) is None


def test_suite_file_and_verdict_table(tmp_path: Path) -> None:
    from testbench.regulation.report import fmvss126_verdicts, render_markdown
    from testbench.regulation.suite import SuiteError, load_suite, suite_from_dict

    repo = Path(__file__).resolve().parents[1]
    spec = load_suite(repo / "campaigns" / "regulation.toml")
    assert spec.plants == ("SingleTrack", "TwoTrack")
    assert spec.controllers == ("gcmpc", "nominal", "none")
    assert spec.speeds_kmh[0] == 40.0 and spec.speeds_kmh[-1] == 80.0
    short = load_suite(repo / "campaigns" / "regulation-horizon7.toml")  # docs/controller_fmu.md
    assert short.procedures == ("fmvss126",) and short.controller_config == {
        "gcmpc": {"horizon": 7}}
    with pytest.raises(SuiteError, match="procedures"):
        suite_from_dict({"regulation": {"procedures": ["fmvss999"]}})
    with pytest.raises(SuiteError, match="unknown field"):
        suite_from_dict({"regulation": {"plant": "x"}})

    A = 20.0
    series = amplitude_series(A)  # 30, 40, ..., 270 deg: 25 runs per direction

    def row(ctrl: str, amp: float, ok: bool | None, direction: str = "left"
            ) -> dict[str, object]:
        return {"plant": "P", "controller": ctrl, "direction": direction, "amplitude_deg": amp,
                "amplitude_factor": amp / A, "yaw_ratio_1s": 0.1 if ok is not False else 0.9,
                "yaw_ratio_1_75s": 0.05, "lateral_displacement_m": 2.0,
                "counts": amp / A >= 5.0, "pass": ok,
                "run_dir": str(tmp_path / f"{ctrl}-{direction}-{amp}")}

    def full(ctrl: str, fail_at: float | None = None) -> list[dict[str, object]]:
        return [row(ctrl, a, a != fail_at, d) for d in ("left", "right") for a in series]

    fmu = str(tmp_path / "P-fmi2-me.fmu")
    results = {"suite": {"plants": ["P"], "controllers": ["a", "b"]},
               "plants": {"P": {"A_deg": A, "fmu": fmu}},
               "fmvss126": full("b", fail_at=100.0) + full("a"), "errors": []}
    v = {x["controller"]: x for x in fmvss126_verdicts(results)}
    assert [x["controller"] for x in fmvss126_verdicts(results)] == ["a", "b"]
    assert v["a"]["pass"] is True and v["a"]["verdict"] == "pass" and v["a"]["missing"] == []
    assert v["a"]["counted"] == 2 * 18 and v["a"]["first_failure"] is None
    assert v["b"]["pass"] is False and v["b"]["verdict"] == "FAIL"
    assert v["b"]["failed"] == 2 and v["b"]["counted_failed"] == 2
    assert v["b"]["max_yaw_ratio_1s"] == pytest.approx(0.9)
    assert "b-left-100.0" in v["b"]["first_failure_replay"]
    md = render_markdown(results, {}, tmp_path)
    assert "| P | 20.0 | b | 50 | 2 | 0 | 36 | 2 |" in md and "| FAIL |" in md

    # F2: only a complete test passes. One direction's job raised (run_suite then has no rows
    # of it, and an error entry)
    def verdict_of(rows: list[dict[str, object]], errors: list[dict[str, object]] | None = None
                   ) -> dict[str, object]:
        res = {**results, "fmvss126": rows, "errors": errors or []}
        return next(x for x in fmvss126_verdicts(res) if x["controller"] == "a")

    left_only = [r for r in full("a") if r["direction"] == "left"]
    err = {"job": {"procedure": "fmvss126", "plant": fmu, "controller": "a",
                   "direction": "right"}, "error": "RuntimeError: solver crashed"}
    x = verdict_of(left_only, [err])
    assert x["pass"] is None and x["verdict"] == "incomplete"
    assert "the right-first series" in x["missing"] and any("solver crashed" in m
                                                             for m in x["missing"])
    assert verdict_of(left_only)["verdict"] == "incomplete"  # no error entry: still incomplete
    # an error entry alone makes a group (every job of it raised)
    assert verdict_of([], [err])["missing"][:2] == ["the left-first series",
                                                    "the right-first series"]
    # a truncated series: nothing at >= 5 A judged
    short = [r for r in full("a") if r["amplitude_factor"] < 3]
    x = verdict_of(short)
    assert x["verdict"] == "incomplete" and "a counted run (>= 5 A)" in x["missing"]
    assert any(m.startswith("left-first runs at 60.0, 70.0") for m in x["missing"])
    # an invalid run (not judged) leaves the test incomplete, a failure is a FAIL regardless
    inv = full("a")
    inv[3] = row("a", series[3], None)
    assert verdict_of(inv)["verdict"] == "incomplete" and verdict_of(inv)["invalid"] == 1
    md = render_markdown({**results, "fmvss126": inv}, {}, tmp_path)
    assert "Invalid runs (not judged" in md and "| incomplete |" in md
    assert verdict_of([*left_only[:-1], row("a", 270.0, False)])["verdict"] == "FAIL"
