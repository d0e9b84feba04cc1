"""DAS controllers on short closed loops with the Python reference plant (RK4, 20 ms steps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.controller import PassThrough, SteeringController, VehicleMeasurement
from gcmpc_fmu.controllers import available_controllers, make_controller
from gcmpc_fmu.uncertain_tire import ZERO_BOX
from gcmpc_fmu.vehicle import TireScales, VehicleParams

# A reduced grid around the test speed keeps the offline designs to a few seconds.
# a small schedule, and no compute budget: these tests check the control law, whose answer must
# not depend on the machine's load (the deadline rule is tested in test_das_deadline.py)
GRID = dict(vx_grid=(15.0, 20.0, 25.0), alpha_grid_deg=(-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0),
            deadline=None)
P = VehicleParams()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("gcmpc-cache")


@pytest.fixture(scope="module")
def gcmpc(cache):
    return make_controller("gcmpc", cache_dir=cache, **GRID)


def slalom(amp_deg: float, f: float = 0.5):
    a = math.radians(amp_deg)
    return lambda t: a * math.sin(2 * math.pi * f * t)


def test_registered_and_protocol(gcmpc) -> None:
    assert {"gcmpc", "nominal", "none"} <= set(available_controllers())
    assert isinstance(gcmpc, SteeringController)
    assert gcmpc.name == "gcmpc"


def test_zero_box_gcmpc_equals_nominal(cache) -> None:
    g0 = make_controller("gcmpc", cache_dir=cache, box=ZERO_BOX, **GRID)
    nom = make_controller("nominal", cache_dir=cache, **GRID)
    assert nom.name == "nominal"
    lg = run_closed_loop(g0, slalom(6.0), 2.0, 20.0)
    ln = run_closed_loop(nom, slalom(6.0), 2.0, 20.0)
    np.testing.assert_allclose(lg.delta, ln.delta, atol=math.radians(0.05))
    np.testing.assert_allclose(lg.r, ln.r, atol=2e-3)


def test_hard_slalom_keeps_the_envelope(gcmpc) -> None:
    """20 m/s, 10 deg road-wheel slalom at 0.5 Hz: the pass-through driver spins the car; the
    GCMPC keeps |r| <= r_max(vx) and |alpha_r| <= the robust peak slip, to 2 % of each bound
    (the state rows at the current step are not constrained: the bound acts from k = 1 on, and
    the plant is the nonlinear model, not the AFI). Checked on the nominal plant and on a
    low-grip corner of W (stiff rear, low friction)."""
    bound_alpha = gcmpc.schedule.rear.alpha_peak_robust
    free = run_closed_loop(PassThrough(), slalom(10.0), 4.0, 20.0)
    r_max_free = P.mu * (1 - 0.1) * P.g / free.x[:, 3]
    assert (np.abs(free.r) > r_max_free).any() or (np.abs(free.alpha_r) > bound_alpha).any()
    corner = TireScales(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)
    for scales in (TireScales(), corner):
        log = run_closed_loop(gcmpc, slalom(10.0), 4.0, 20.0, scales=scales)
        r_max = np.array([c.r_max for c in log.commands])
        assert np.all(np.abs(log.r) <= 1.02 * r_max)
        assert np.all(np.abs(log.alpha_r) <= 1.02 * bound_alpha)
        assert all(c.status in ("optimal", "soft") for c in log.commands), \
            [(c.status, c.reason) for c in log.commands if c.status not in ("optimal", "soft")]
        # the command deviates from the driver (it intervenes)
        assert np.max(np.abs(log.delta - log.delta_driver)) > math.radians(2.0)


def test_command_fields_and_front_inverse(gcmpc) -> None:
    gcmpc.reset()
    meas = VehicleMeasurement(t=0.0, vx=20.0, vy=0.1, r=0.15)
    cmd = gcmpc.step(meas, math.radians(3.0))
    for v in (cmd.delta, cmd.Fyf_des, cmd.r_max, cmd.alpha_r_max, cmd.Fyf_max, cmd.cost_bound):
        assert math.isfinite(v)
    assert cmd.r_max == pytest.approx(0.9 * P.g / 20.0)
    assert abs(cmd.Fyf_des) <= cmd.Fyf_max
    assert cmd.solve_time > 0
    # front_angle="mid-step" (default): the front slip at mid-step of the design model's
    # nominal prediction gives Fyf_des as the body force F_bar cos(delta)
    m = gcmpc.one_step_model()
    x1 = m["F"] @ m["x"] + m["G"] @ m["u"]
    beta_mid = math.atan((0.5 * (meas.vy + x1[3]) + P.a * 0.5 * (meas.r + x1[4])) / meas.vx)
    body = float(gcmpc.front.F_bar(beta_mid - cmd.delta)) * math.cos(cmd.delta)
    # (the prediction here uses the applied force; the controller's that of the plan, which
    # differs when the branch clamp or the rate guard moved the angle: 0.1 % of the force)
    assert body == pytest.approx(cmd.Fyf_des, rel=1e-3, abs=0.5)
    assert m["u"][0] * 1000.0 == pytest.approx(cmd.Fyf_des)


def test_front_angle_start_realizes_the_force_at_the_step_start(cache) -> None:
    ctl = make_controller("gcmpc", cache_dir=cache, front_angle="start", **GRID)
    meas = VehicleMeasurement(t=0.0, vx=20.0, vy=0.1, r=0.15)
    cmd = ctl.step(meas, math.radians(3.0))
    alpha_f = math.atan((meas.vy + P.a * meas.r) / meas.vx) - cmd.delta
    assert float(ctl.front.F_bar(alpha_f)) == pytest.approx(cmd.Fyf_des, abs=0.5)
    with pytest.raises(ValueError, match="front_angle"):
        make_controller("gcmpc", cache_dir=cache, front_angle="end", **GRID)


def test_reset_restores_initial_behaviour(gcmpc) -> None:
    meas = VehicleMeasurement(t=0.0, vx=20.0, vy=0.0, r=0.0)
    gcmpc.reset()
    first = gcmpc.step(meas, 0.05)
    for _ in range(5):
        gcmpc.step(meas, 0.05)
    later = gcmpc.step(meas, 0.05)
    gcmpc.reset()
    again = gcmpc.step(meas, 0.05)
    assert again.delta == pytest.approx(first.delta, abs=1e-9)
    assert later.delta != pytest.approx(first.delta, abs=1e-6)  # the reference state moved


def test_low_speed_passes_the_driver_through(gcmpc) -> None:
    gcmpc.reset()  # no previous command: only the rack's range (the rate guard: its own test)
    cmd = gcmpc.step(VehicleMeasurement(t=0.0, vx=1.0, vy=0.0, r=0.0), 0.2)
    assert cmd.delta == 0.2 and cmd.status == "passthrough-low-speed"


def test_bad_input_and_config(gcmpc) -> None:
    cmd = gcmpc.step(VehicleMeasurement(t=0.0, vx=20.0, vy=float("nan"), r=0.0), 0.0)
    assert cmd.status == "fallback" and cmd.reason == "invalid-measurement"
    with pytest.raises(ValueError, match="vx_min"):
        make_controller("gcmpc", vx_min=-1.0, **GRID)
    with pytest.raises(ValueError, match="backend"):
        make_controller("gcmpc", backend="lp", **GRID)
    with pytest.raises(ValueError, match="unknown gcmpc setting"):
        make_controller("gcmpc", path="qp", **GRID)


def test_blending_is_continuous_across_a_cell_boundary(cache) -> None:
    """Sweeping the rear slip across the 0/1 deg boundary (0.5 deg) at a fixed state: the nearest
    controller jumps, the blended one moves by at most a small fraction of that jump per step."""
    near = make_controller("gcmpc", cache_dir=cache, **GRID)
    blend = make_controller("gcmpc", cache_dir=cache, blend_alpha_deg=0.25, **GRID)
    vx, r = 20.0, 0.0
    out = {"near": [], "blend": []}
    for a_deg in np.linspace(0.3, 0.7, 61):
        vy = vx * math.tan(math.radians(a_deg)) + P.b * r
        for name, c in (("near", near), ("blend", blend)):
            c.reset()
            out[name].append(c.step(VehicleMeasurement(0.0, vx, vy, r), 0.0).Fyf_des)
    jn = np.max(np.abs(np.diff(out["near"])))
    jb = np.max(np.abs(np.diff(out["blend"])))
    assert jn > 150.0  # the nearest-design switch is a visible jump [N]
    assert jb < 0.3 * jn


def test_command_rate_stays_under_the_limit_and_the_envelope_holds(gcmpc) -> None:
    """The 10 deg slalom at 20 m/s: without the rate limit the command moves faster than the
    rack's table allows; with it (default, 0.9 of the table) every step's change is within the
    controller's bound (so within the ECU monitor's), the last guard never has to act, and the
    envelope holds with the tolerances of the test above."""
    from gcmpc_fmu.steering_limits import rate_limit

    free = make_controller("gcmpc", rate_fraction=None, schedule=gcmpc.schedule, **GRID)
    lf = run_closed_loop(free, slalom(10.0), 3.0, 20.0)
    lim = np.array([rate_limit(v) for v in lf.x[1:, 3]]) * 0.02
    assert np.any(np.abs(np.diff(lf.delta)) > lim)  # the unlimited command is too fast
    bound_alpha = gcmpc.schedule.rear.alpha_peak_robust
    corner = TireScales(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)
    for scales in (TireScales(), corner):
        log = run_closed_loop(gcmpc, slalom(10.0), 3.0, 20.0, scales=scales)
        vx = log.x[:, 3]
        # the bound of step k uses the speed measured at step k
        step = np.array([gcmpc.rate_step(v) for v in vx[1:]])
        dd = np.abs(np.diff(log.delta))
        assert np.all(dd <= step + 1e-12)
        assert np.all(dd <= 0.9 * np.array([rate_limit(v) for v in vx[1:]]) * 0.02 + 1e-12)
        assert gcmpc.rate_stats["steps"] == len(log.delta) - 1
        assert gcmpc.rate_stats["guard"] == 0, gcmpc.rate_stats
        r_max = np.array([c.r_max for c in log.commands])
        assert np.all(np.abs(log.r) <= 1.02 * r_max)
        assert np.all(np.abs(log.alpha_r) <= 1.02 * bound_alpha)
        assert all(c.status in ("optimal", "soft") for c in log.commands), \
            [(c.status, c.reason) for c in log.commands if c.status not in ("optimal", "soft")]
        assert np.max(np.abs(log.delta - log.delta_driver)) > math.radians(2.0)


def test_force_interval_maps_into_the_angle_rate(gcmpc) -> None:
    """Independent check of the force bound: every force within du_max of the reference force
    gives, through the same inverse the controller uses, an angle within h of the previous
    one; and the bound is not trivially small (it reaches the interval's nearer end)."""
    rng = np.random.default_rng(3)
    s_F = gcmpc.spec.force_scale
    a_inv = gcmpc.front.alpha_inv_max
    checked = 0
    for _ in range(300):
        beta_f = rng.uniform(-0.08, 0.08)
        gcmpc._delta_prev = beta_f - rng.uniform(-1.1, 1.1) * a_inv
        h = rng.uniform(0.002, 0.02)
        # the previous force: mostly near the force of the held angle (the state drifts a
        # little per step), sometimes anywhere
        a0 = beta_f - gcmpc._delta_prev
        near = float(gcmpc.front.F_bar(np.clip(a0 + rng.uniform(-1.2, 1.2) * h, -a_inv, a_inv)))
        u_prev = np.array([(near if rng.uniform() < 0.7 else
                            rng.uniform(-1.0, 1.0) * gcmpc.front.F_bar_max) / s_F])
        u_ref, du = gcmpc._force_bound(beta_f, h, s_F, u_prev)
        if abs(a0) - h > a_inv:  # no commandable slip within the rate: the nearest branch end
            assert du[0] == 0.0
            assert u_ref[0] * s_F == pytest.approx(-math.copysign(gcmpc.front.F_bar_max, a0))
            continue
        for u in np.linspace(u_ref[0] - du[0], u_ref[0] + du[0], 21):
            F = float(np.clip(u * s_F, -gcmpc.front.F_bar_max, gcmpc.front.F_bar_max))
            delta = beta_f - float(gcmpc.front.inverse_F_bar(F))
            assert abs(delta - gcmpc._delta_prev) <= h + 1e-9
        if du[0] > 0:
            checked += 1
            # not needlessly small: one end of the symmetric interval is an end of the exact
            # interval (the angle moves by h there) unless both are past the branch
            ends = [u_ref[0] - du[0], u_ref[0] + du[0]]
            d_end = [abs(beta_f - float(gcmpc.front.inverse_F_bar(e * s_F))
                         - gcmpc._delta_prev) for e in ends]
            assert max(d_end) >= h - 1e-6 or math.isinf(du[0])
    assert checked > 100
    gcmpc.reset()
    assert gcmpc._delta_prev is None and gcmpc.rate_stats["steps"] == 0


def test_reset_makes_a_used_controller_behave_as_a_new_one(cache):
    """Warm starts are forgotten on reset: a controller reused across runs (as the campaign
    workers do) reproduces a fresh controller's run exactly."""
    # no deadline: a step's answer must not depend on how loaded the machine is here
    for path in ("daqp", "clarabel"):
        fresh = make_controller("gcmpc", cache_dir=cache, backend=path, **GRID)
        a = run_closed_loop(fresh, slalom(8.0), 2.0, 18.0)
        used = make_controller("gcmpc", cache_dir=cache, backend=path, **GRID)
        run_closed_loop(used, slalom(10.0, 0.7), 3.0, 22.0)  # some other history first
        b = run_closed_loop(used, slalom(8.0), 2.0, 18.0)  # run_closed_loop resets it
        da = np.array([c.delta for c in a.commands])
        db = np.array([c.delta for c in b.commands])
        assert np.array_equal(da, db), path


def test_scalar_tables_equal_the_envelope_and_rate_tables(gcmpc) -> None:
    """The controller's per-float tables give exactly the values of the front envelope's
    F_bar, its inverse and the rate table (np.interp), inside, at and beyond the ends."""
    from gcmpc_fmu import steering_limits

    fr = gcmpc.front
    rng = np.random.default_rng(3)
    print("seed 3")
    a = np.concatenate([rng.uniform(-0.4, 0.4, 300), fr.alpha[::400], [0.0, -0.0, 1.0, -1.0]])
    for x in a:
        assert gcmpc._F_bar(float(x)) == float(fr.F_bar(x))
    for F in np.concatenate([rng.uniform(-8000, 8000, 300), [0.0, fr.F_bar_max, 1e9]]):
        mag = gcmpc._F_inv(min(abs(float(F)), fr.F_bar_max))
        alpha = -mag if F > 0 else (mag if F < 0 else 0.0)
        assert alpha == float(fr.inverse_F_bar(F))
    st = gcmpc.settings
    for vx in np.concatenate([rng.uniform(-50, 60, 200), [0.0, 10.0, 40.0, math.inf]]):
        lim = steering_limits.rate_limit(vx, st.rate_vx, st.rate_max)
        h = st.rate_fraction * lim * gcmpc.spec.Ts
        assert gcmpc.rate_step(float(vx)) == h


def test_terminal_du_max_needs_a_terminal_set_and_a_number() -> None:
    """DasSettings refuses what the library refuses (GCMPCSettings): a rate-aware set without a
    terminal set, by name; and a non-numeric, negative or infinite rate, as ValueError."""
    from gcmpc_fmu.das import DasSettings
    from gcmpc_fmu.gcmpc import GCMPCError, GCMPCSettings

    with pytest.raises(GCMPCError, match="needs a terminal set"):
        GCMPCSettings(terminal_du_max=0.25)
    with pytest.raises(ValueError, match="terminal_du_max needs a terminal set"):
        DasSettings(terminal="none", terminal_du_max=0.25)
    for bad in ("0.25", [0.25], -0.1, math.inf, math.nan, True):
        with pytest.raises(ValueError, match="terminal_du_max must be"):
            DasSettings(terminal="invariant-box", terminal_du_max=bad)
    assert DasSettings(terminal="invariant-box", terminal_du_max=0.25).terminal_du_max == 0.25
    ok = DasSettings(terminal="invariant", terminal_du_max=np.float64(0.0))
    assert ok.terminal_du_max == 0.0
    assert DasSettings().terminal_du_max is None
