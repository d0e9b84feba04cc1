"""The DAS step's hot loops with their table lookups inlined (issue #12) give exactly the floats
of the plain formulation they replace: the rate bound's end-force fixed point
(``GCMPCController._end_force``), the mid-step angle's fixed point (``_mid_angle``) and the
end-of-step slip (``_StepModel.beta_at``), each against a reference copy of the closure-based
code it replaced (the C twin mirrors that code: same iteration counts, same tests, same
arithmetic). Random inputs (seed printed) inside, at and beyond the tables' ends and the
monotone branch, NaN included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcmpc_fmu.controllers import make_controller

GRID = dict(vx_grid=(15.0, 20.0, 25.0), alpha_grid_deg=(-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0),
            deadline=None)
SEED = 7


@pytest.fixture(scope="module")
def ctrl(tmp_path_factory):
    return make_controller("gcmpc", cache_dir=tmp_path_factory.mktemp("gcmpc-cache"), **GRID)


def _same(a: float, b: float) -> bool:
    """The same float (NaN equal to NaN, 0.0 and -0.0 told apart)."""
    return repr(float(a)) == repr(float(b))


def _end_reference(ctrl, beta_of, delta_e: float, u0: float, mid: bool, s_F: float):
    """The fixed point as written before the inlining (a closure for beta, the table's
    __call__, min/max clamping)."""
    F_bar, a_inv = ctrl._F_bar, ctrl.front.alpha_inv_max
    k = (math.cos(delta_e) if mid else 1.0) / s_F
    a = beta_of(u0) - delta_e
    for _ in range(5 if mid else 1):
        f = F_bar(min(max(a, -a_inv), a_inv)) * k
        a_next = beta_of(f) - delta_e
        done = abs(a_next - a) < 1e-10
        a = a_next
        if done:
            break
    return f, a


def test_end_force_equals_the_closure_fixed_point(ctrl) -> None:
    rng = np.random.default_rng(SEED)
    print(f"seed {SEED}")
    s_F, a_inv = ctrl.spec.force_scale, ctrl.front.alpha_inv_max
    checked = 0
    for i in range(3000):
        vx = rng.uniform(3.0, 40.0)
        c0 = rng.uniform(-1.5, 1.5) * vx * 0.1
        c1 = rng.uniform(-0.2, 0.2)
        beta_c = rng.uniform(-0.1, 0.1)
        # slips inside the branch, at its ends, beyond it and beyond the table
        delta_e = beta_c - rng.choice([rng.uniform(-1.2, 1.2) * a_inv, a_inv, -a_inv,
                                       rng.uniform(-2.0, 2.0)])
        u0 = rng.uniform(-8.0, 8.0) if i % 7 else math.nan
        mid = bool(i % 3)
        for const in (False, True):
            got = ctrl._end_force(c0, None if const else c1, vx, beta_c, delta_e, u0, mid, s_F)
            ref = _end_reference(ctrl, (lambda u, b=beta_c: b) if const else
                                 (lambda u, c0=c0, c1=c1, vx=vx: math.atan((c0 + c1 * u) / vx)),
                                 delta_e, u0, mid, s_F)
            assert _same(got[0], ref[0]) and _same(got[1], ref[1]), (i, const, got, ref)
            checked += 1
    assert checked == 6000


def _mid_reference(ctrl, Fyf: float, beta_ref: float) -> float:
    delta = beta_ref - ctrl._inverse(Fyf)
    for _ in range(4):
        alpha_f = ctrl._inverse(Fyf / max(math.cos(delta), 0.5))
        d_next = beta_ref - alpha_f
        done = abs(d_next - delta) < 1e-10
        delta = d_next
        if done:
            break
    return delta


def test_mid_angle_equals_the_inverse_fixed_point(ctrl) -> None:
    rng = np.random.default_rng(SEED + 1)
    print(f"seed {SEED + 1}")
    F_max = ctrl.front.F_bar_max
    forces = np.concatenate([rng.uniform(-1.3, 1.3, 3000) * F_max,
                             [0.0, -0.0, F_max, -F_max, 1e9, -1e9, math.nan, math.inf],
                             ctrl._F_inv.xp[::50], -np.asarray(ctrl._F_inv.xp[::50])])
    for k, F in enumerate(forces):
        beta_ref = float(rng.uniform(-0.1, 0.1)) if k % 5 else float(rng.uniform(-1.5, 1.5))
        got, ref = ctrl._mid_angle(float(F), beta_ref), _mid_reference(ctrl, float(F), beta_ref)
        assert _same(got, ref), (F, beta_ref, got, ref)


def test_beta_at_equals_beta_mid(ctrl) -> None:
    """The end-of-step slip from the step model's products is ``_beta_mid``'s float."""
    rng = np.random.default_rng(SEED + 2)
    print(f"seed {SEED + 2}")
    gp = ctrl.schedule.select(20.0, 0.0)
    for _ in range(500):
        vx = float(rng.uniform(5.0, 30.0))
        x0 = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1),
                       rng.uniform(-2, 2), rng.uniform(-0.8, 0.8), 1.0])
        model = ctrl._step_model(gp, x0, vx, 0.0, math.inf, None, None, True)
        u = float(rng.uniform(-6, 6))
        for at in (0.5, 1.0):
            assert _same(model.beta_at(u, at, ctrl._p.a), ctrl._beta_mid(gp, x0, u, vx, at))
        c0, c1 = ctrl._mid_coefficients(gp, x0)
        assert _same(model.beta_of(u), math.atan((c0 + c1 * u) / vx))


def test_table_cached_slopes_equal_np_interp(ctrl) -> None:
    """``_Table`` with its slopes computed once: np.interp's floats inside, at the knots and
    beyond the ends."""
    rng = np.random.default_rng(SEED + 3)
    print(f"seed {SEED + 3}")
    fr = ctrl.front
    for tab, xp, fp in ((ctrl._F_bar, fr.alpha, 0.5 * (fr.F_sup + fr.F_inf)),
                        (ctrl._F_inv, fr._inv_force, fr._inv_alpha)):
        lo, hi = float(xp[0]), float(xp[-1])
        xs = np.concatenate([rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), 2000),
                             xp[::37], [lo, hi]])
        for x in xs:
            assert _same(tab(float(x)), np.interp(float(x), xp, fp)), x
