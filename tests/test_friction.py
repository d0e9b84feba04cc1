"""The online friction estimator (gcmpc_fmu.friction) on synthetic single-track data with known
friction: the true value stays inside the bound, and the bound converges once the tires work
near their peak. Seeds printed; no draw decides a pass."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcmpc_fmu.closed_loop import rk4_step
from gcmpc_fmu.friction import FrictionEstimator
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import TireScales, VehicleParams, outputs

H = 0.02
# force-error bound of these sensors: ay noise 0.05 m/s^2 (60 N per axle), yaw-rate noise over h
E_ABS, E_REL = 100.0, 0.03


def _drive(mu_scale, seed: int, T: float = 8.0, vx0: float = 12.0, amp_deg: float = 9.0,
           actuator: bool = True, vy_noise: float = 0.005, dither_deg: float = 0.0):
    """Synthetic measurements (vx, vy, r, ay, delta) of the single-track model with the given
    friction scale (a function of t), tires inside the Table II box, bounded sensor noise.
    ``actuator``: the measured angle lags the command (else the command is held over the
    step, the angle at t_k the one held over [t_{k-1}, t_k)); ``dither_deg``: a command that
    alternates by that much every step (a controller moving its command step to step)."""
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    p = replace(VehicleParams(), actuator_enabled=actuator)
    s0 = dict(Cf=1.0 + 0.2 * rng.uniform(-1, 1), Cr=1.0 + 0.2 * rng.uniform(-1, 1),
              Rmu_f=1.0 + 0.1 * rng.uniform(-1, 1), Rmu_r=1.0 + 0.1 * rng.uniform(-1, 1))
    x = np.array([0, 0, 0, vx0, 0, 0, 0], dtype=float)
    rows = []
    delta_held = 0.0
    for k in range(round(T / H)):
        t = k * H
        k_mu = mu_scale(t)
        s = TireScales(mu_f=k_mu, mu_r=k_mu, **s0)
        # steering amplitude ramps up to saturation within the first half
        delta = math.radians(amp_deg) * min(1.0, t / (0.5 * T)) * math.sin(2 * math.pi * 0.5 * t)
        delta += math.radians(dither_deg) * (-1) ** k
        # at t_k, before the new command acts (without an actuator, as a plant FMU reports it:
        # the angle and forces of the command held over [t_{k-1}, t_k))
        y = outputs(x, delta if actuator else delta_held, 0.0, p, s)
        delta_held = delta
        rows.append((t, y["vx"], y["vy"] + rng.uniform(-vy_noise, vy_noise),
                     y["r"] + rng.uniform(-2e-4, 2e-4), y["ay"] + rng.uniform(-0.05, 0.05),
                     y["delta"] + rng.uniform(-1e-4, 1e-4), p.mu * k_mu))
        # hold the speed: the traction demand cancels the front tire's drag
        ax = y["Fyf"] * math.sin(delta) / p.m + 0.5 * (vx0 - y["vx"])
        x = rk4_step(x, delta, ax, p, s, H)
    return VehicleParams(), rows


@pytest.mark.parametrize("mu", [0.5, 0.8, 1.0])
def test_true_friction_inside_the_bound_and_converges(mu: float) -> None:
    p, rows = _drive(lambda t: mu, seed=int(10 * mu), amp_deg=6.0 + 8.0 * mu)
    # a lagging actuator: the angle and ay are continuous, vy is noisy: the ay samples
    est = FrictionEstimator(p, UncertaintyBox(), H, e_abs=E_ABS, e_rel=E_REL,
                            held_delta=False, ay_from_vy=False)
    inside, widths = [], []
    for t, vx, vy, r, ay, delta, mu_true in rows:
        est.update(vx, vy, r, ay, delta)
        for b in (est.front, est.rear):
            inside.append(b.lo - 1e-9 <= mu_true <= b.hi + 1e-9)
        widths.append((t, est.bound[1] - est.bound[0], est.estimate))
    assert all(inside), f"true mu {mu} left the bound on {inside.count(False)} axle-steps"
    # converged: over the last 2 s (two steering peaks) the bound narrows to < 0.2 around mu
    _, w_end, e_end = min((w for w in widths if w[0] > widths[-1][0] - 2.0), key=lambda w: w[1])
    assert w_end < 0.2, f"bound width {w_end:.3f} at best in the last 2 s (mu {mu})"
    assert abs(e_end - mu) < 0.08, f"estimate {e_end:.3f} vs true {mu}"


def test_friction_step_is_tracked_with_a_reset() -> None:
    """Dry to wet (x 0.6) at 6 s: a step is faster than the admitted drift, so the bound may
    miss the new value until the drift has covered the step (0.4 / drift s) or the data
    contradict the bound (a reset); from then on the true value is inside."""
    p, rows = _drive(lambda t: 1.0 if t < 6.0 else 0.6, seed=3, T=12.0)
    est = FrictionEstimator(p, UncertaintyBox(), H, e_abs=E_ABS, e_rel=E_REL,
                            held_delta=False, ay_from_vy=False)
    after = []
    for t, vx, vy, r, ay, delta, mu_true in rows:
        est.update(vx, vy, r, ay, delta)
        if t > 6.0 + 0.4 / est.drift:
            after.append((est.bound, mu_true))
    assert all(lo - 1e-9 <= m <= hi + 1e-9 for (lo, hi), m in after)
    lo, hi = after[-1][0]
    assert hi - lo < 0.2 and abs(0.5 * (lo + hi) - 0.6) < 0.1


def test_no_update_at_low_speed_or_bad_input() -> None:
    est = FrictionEstimator(VehicleParams(), UncertaintyBox(), H)
    prior = est.bound
    est.update(1.0, 0.0, 0.0, 0.0, 0.0)
    est.update(1.0, 0.1, 0.3, 3.0, 0.1)  # below vx_min: skipped
    est.update(10.0, math.nan, 0.0, 0.0, 0.0)
    est.update(10.0, 0.0, 0.0, 0.0, 0.0)
    assert est.bound == prior
    with pytest.raises(ValueError):
        FrictionEstimator(VehicleParams(), UncertaintyBox(), 0.0)


def test_held_steering_defaults() -> None:
    """A command held over the step (no actuator, the bench's SingleTrack): the force jumps at
    t_{k-1}, so the ay samples at the step's ends miss the step's mean force; the defaults use
    the angle at t_k (the one held) and the mean ay from d vy / dt. The true value stays inside
    on every step; the ay samples with the angles' midpoint do not."""
    mu = 0.8
    p, rows = _drive(lambda t: mu, seed=5, amp_deg=12.0, actuator=False, vy_noise=1e-4,
                     dither_deg=0.5)
    runs = {"defaults": FrictionEstimator(p, UncertaintyBox(), H),
            "ay samples": FrictionEstimator(p, UncertaintyBox(), H, held_delta=False,
                                            ay_from_vy=False)}
    out = {}
    for name, est in runs.items():
        inside = []
        for _t, vx, vy, r, ay, delta, mu_true in rows:
            est.update(vx, vy, r, ay, delta)
            inside += [b.lo - 1e-9 <= mu_true <= b.hi + 1e-9 for b in (est.front, est.rear)]
        out[name] = inside.count(False)
    print(out)
    assert out["defaults"] == 0 and out["ay samples"] > 0


@pytest.mark.parametrize("box", [UncertaintyBox(), UncertaintyBox(C=0.5, mu=0.1, R_mu=0.17),
                                 UncertaintyBox(C=0.0, mu=0.0, R_mu=0.25)])
def test_scalar_search_equals_the_grid(box: UncertaintyBox) -> None:
    """The scalar binary searches of ``consistent`` give the same intervals as the whole-grid
    evaluation ``consistent_grid`` (the definition) on random slips and forces (every scale,
    both signs, past the peak and sliding), and the estimator's bounds are the same on every
    step of recorded drives (friction 0.5, 0.8, 1.0 and a wet patch; with and without the
    actuator): equal floats, not only within 1e-12."""
    seed = 21
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    est = FrictionEstimator(VehicleParams(), box, H)
    for _ in range(20000):
        scale = rng.choice([1.0, 0.1, 0.01, 1e-4])
        a_f, a_r = rng.uniform(-0.35, 0.35, 2) * scale
        F_f, F_r = rng.uniform(-10000.0, 10000.0, 2) * rng.choice([1.0, 0.1])
        assert est.consistent(a_f, F_f, a_r, F_r) == est.consistent_grid(a_f, F_f, a_r, F_r)
    drives = [_drive(lambda t, m=m: m, seed=s, amp_deg=12.0, actuator=act)
              for s, (m, act) in enumerate(((0.5, True), (0.8, False), (1.0, True)))]
    drives.append(_drive(lambda t: 0.6 if 3.0 <= t < 5.0 else 1.0, seed=7, amp_deg=12.0))
    steps = 0
    for p, rows in drives:
        new, ref = FrictionEstimator(p, box, H), FrictionEstimator(p, box, H)
        ref.consistent = ref.consistent_grid  # type: ignore[method-assign]
        for _t, vx, vy, r, ay, delta, _mu in rows:
            new.update(vx, vy, r, ay, delta)
            ref.update(vx, vy, r, ay, delta)
            assert (new.front, new.rear) == (ref.front, ref.rear)
            steps += 1
    assert steps > 1000
