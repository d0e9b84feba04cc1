"""The cost bound is ATTAINED, correction term included (review notes section 2, item 6).

``tests/test_guarantee_bounds.py`` checks J <= ``sol.cost_bound`` against a cost-maximizing
adversary, but on its systems the theta < 1 correction (``margins.cost_coef``) is a small part of
the bound and the bound is not attained, so a correction 10 % too small still passes. Here is a
family of systems on which the whole bound is attained in closed form, so any undersizing of the
bound (of the correction, of the error growth Cphi it carries, or of x0'P0 x0) is exceeded by a
realizable disturbance sequence.

The family: one state, one input, one uncertainty channel whose argument is a multiple of the
nominal successor, Ex = c F, Eu = c G (c > 0, H = 1), so that for every (x, u)

    x+ = F x + G u + D (Ex x + Eu u) = (1 + D c) (F x + G u),  |D| <= 1.

Why the bound is attained (docs/gcmpc.md section 2; a_k = F x_k + G u_k, y_k = c a_k):

* Step inequality. With y = c a, the exact worst case of p x+^2 is p (1 + c)^2 a^2 (D = +1), and
  the S-procedure bound p a^2 lambda / (lambda - p) + lambda c^2 a^2 equals it for the lambda
  that minimizes it; that lambda does not depend on (x, u). So the robust Riccati recursion at
  the tuned eps (the design's eps minimizes tr P_0; S is given as the exact worst-case fixed
  point, so P_k = S for all k and one eps fits every step) is the exact worst-case recursion,
  and x'Q x + u'R u + p_{k+1} x+^2 = x'P_k x + Rbar_k (u + K_k x)^2 holds with EQUALITY at
  D = +1 for every (x, u).
* The offsets. Summed, J(D = +1) = x0'P_0 x0 + sum_k Rbar_k vt_k^2 with vt_k = u_k + K_k x_k =
  v_k + (1 - theta) K_k e_k. With F, G, x0 > 0 the scalar LQR-type gain has 0 < K_k < F / G,
  so F - G K_k > 0 and F - G theta K_k > 0: z_k > 0, v_k >= 0 (asserted: only the lower input
  bound binds, at k = 0), e_k > 0 under D = +1, and every term of the bound's triangle
  inequalities has the same sign: ||w_k|| = |y_k| reaches phibar_k (rho, Cphi attained) and
  |vt_k| = |v_k| + (1 - theta) |K_k| |e_k| reaches ||Lbar_k'v_k|| + cost_coef[k] @ phi.

So J(D = +1) = cost_bound up to round-off and the golden-section tolerance of eps, while the
correction is 38-99 % of the bound on CASES. With one channel J is convex in each D_j (x and u are
affine in it), so its maximum over the box is at one of the 2^N vertex sequences: the test
enumerates them all (the exact worst case) on the TRUE system and asserts max J <= cost_bound
(soundness) and max J >= cost_bound (1 - 1e-8) (attained). A correction scaled by s < 1 lowers
the bound by (1 - s^2) sum_k (cost_coef[k] @ phi)^2 at v = 0, far beyond 1e-8 of it.

A case is the first draw of its seed's generator that meets the argument's hypotheses (the solve
optimal without slack, eps the interior minimum, the offsets' sign pattern, the correction at
least MIN_SHARE of the bound: ``_first_case``); on CASES the first draw is. Before that rule
the seeds were fixed, and shifted seeds failed on draws outside the hypotheses (a correction of
0.4-5 % of the bound, a soft solve, a negative offset) although soundness and equality held.
With ``cost_coef`` scaled by 0.999, 0.95, 0.9 or
0.75, or without Cphi in it, all 40 cases fail (x 0.9: max J is 8-23 % above the bound);
scaled by 1.1 every block case fails the equality (the box variants then take the smaller,
correct box bound).

Every case prints its seed; the draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import scipy.linalg as sla

from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
from gcmpc_fmu.gcmpc.margins import margin_data

MIN_SHARE = 0.2  # the least part of the bound the correction must be in a case
MAX_DRAWS = 20  # draws of one seed's generator tried for a case
ATTAINED_REL = 1e-8  # the gap measured on CASES: <= 6e-11 of the bound (eps tol., round-off)

# seed, horizon N, error gain theta, input bound binding at k = 0 (v != 0) or not (v = 0)
CASES = [(301, 5, 0.05, False), (302, 5, 0.0, True), (303, 6, 0.3, True),
         (304, 6, 0.0, False), (305, 7, 0.05, True), (306, 8, 0.3, False),
         (307, 8, 0.05, True), (308, 4, 0.0, True)]


def _draw_case(rng: np.random.Generator, N: int, theta, binding: bool, margins: str):
    """One system of the family, its controller, x0 and the solution. Units: none (a scalar
    test system); x0 > 0, so the input (u = -K x < 0) can only meet its lower bound.
    ``margins``: "theta" the design's (Kt = theta K); "box" replaced by the per-channel tube's
    (``margin_data(channels="box")``, as the vehicle's schedule does; with one channel the box
    is the ball, so the bound is the same and must be attained the same way); "given" /
    "given-box": those of a GIVEN error gain sequence Kt_k = theta_k K_k, theta_k drawn in
    [0, 0.1] per step (``margin_data(Kt=...)``, as the vehicle's "tube" gain; the cost
    correction then uses K_k - Kt_k, and the docstring's sign argument holds as it is)."""
    f, g = rng.uniform(1.1, 1.4), rng.uniform(0.3, 1.5)  # open-loop unstable: e grows
    c = rng.uniform(0.3, 0.5)  # the uncertainty: |x+ - (F x + G u)| <= c |F x + G u|
    r = 10.0 ** rng.uniform(-1.0, 1.0)
    x0 = np.array([rng.uniform(0.5, 2.0)])
    sysm = UncertainSystem([[f]], [[g]], [[1.0]], [[c * f]], [[c * g]])
    Mx = np.array([[1.0], [-1.0], [0.0], [0.0]])
    Mu = np.array([[0.0], [0.0], [1.0], [-1.0]])
    o = np.array([100.0, 100.0, 100.0, 100.0])  # |x| <= 100, |u| <= 100: not binding
    # S: the exact worst-case fixed point, the DARE of ((1 + c) F, (1 + c) G) (docstring)
    S = sla.solve_discrete_are(np.array([[(1 + c) * f]]), np.array([[(1 + c) * g]]),
                               np.eye(1), r * np.eye(1))
    mpc = GCMPC(sysm, np.eye(1), r * np.eye(1), horizon=N, Mx=Mx, Mu=Mu, o=o, S=S,
                error_gain=theta)
    if binding:  # |u| <= 0.8 K_0 x0: the nominal feedback's first input is cut (v_0 > 0)
        o = o.copy()
        o[2:] = 0.8 * float(mpc.design.K[0, 0, 0] * x0[0])
        mpc = GCMPC(sysm, np.eye(1), r * np.eye(1), horizon=N, Mx=Mx, Mu=Mu, o=o, S=S,
                    error_gain=theta)
    if margins != "theta":
        d = mpc.design
        Kt = None
        if margins.startswith("given"):
            Kt = rng.uniform(0.0, 0.1, size=N)[:, None, None] * d.K
        # with a given gain theta is only recorded: 1.0, as the vehicle's tube gain passes it
        md = margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, d.Mx, d.Mu,
                         d.theta if Kt is None else 1.0, Kt=Kt,
                         channels="box" if margins.endswith("box") else "block")
        mpc = GCMPC.from_design(dataclasses.replace(d, margins=md))
        if Kt is not None:
            np.testing.assert_array_equal(mpc.design.Kt, Kt)
    sol = mpc.solve(x0)
    return mpc, x0, sol, f"f={f:.4g} g={g:.4g} c={c:.4g} r={r:.4g} x0={x0[0]:.4g}"


def _share(mpc: GCMPC, sol, x0: np.ndarray) -> float:
    """The correction's part of the bound: cost_bound less the bound of the same offsets
    without it (x0'P_0 x0 + sum_k ||Lbar_k'v_k||^2), over cost_bound."""
    d = mpc.design
    bound0 = float(x0 @ d.P[0] @ x0 + sum(float(np.linalg.norm(d.Lbar[k].T @ sol.v[k])) ** 2
                                          for k in range(len(sol.v))))
    return (sol.cost_bound - bound0) / sol.cost_bound


def _hypotheses(mpc: GCMPC, sol, x0: np.ndarray, offsets_ok: bool) -> str:
    """'' when the draw is a case of the module's argument, else which hypothesis fails: the
    solve optimal without slack (else no bound is claimed), eps the interior minimum, the
    offsets' sign pattern (``offsets_ok``, the caller's) and a correction of at least
    MIN_SHARE of the bound (else the case has little power against an undersized one)."""
    if not (sol.status == "optimal" and sol.slack == 0.0):
        return f"status {sol.status}, slack {sol.slack}"
    if mpc.design.eps_how != "interior minimum":
        return f"eps {mpc.design.eps_how}"
    if not offsets_ok:
        return f"offsets {sol.v.tolist()}"
    share = _share(mpc, sol, x0)
    return "" if share >= MIN_SHARE else f"correction {share:.3g} of the bound"


def _sign_pattern(v: np.ndarray, binding: bool) -> bool:
    """One input: v >= 0, v_0 > 0 where the input bound binds, v = 0 where it does not."""
    return bool(np.all(v >= -1e-9) and (v[0] > 1e-3 if binding else np.max(np.abs(v)) <= 1e-9))


def _first_case(seed: int, draw, label: str):
    """The first draw ``draw(rng)`` -> (mpc, sol, x0, offsets_ok, text, extra) of
    ``default_rng(seed)`` that is a case of the argument (on CASES the first is), at most
    MAX_DRAWS: which draws are cases depends on the code under test only through the
    hypotheses, so no seed decides the verdict. Returns (mpc, sol, x0, extra, rng)."""
    rng = np.random.default_rng(seed)
    why = []
    for k in range(MAX_DRAWS):
        mpc, sol, x0, offsets_ok, text, extra = draw(rng)
        miss = _hypotheses(mpc, sol, x0, offsets_ok)
        if not miss:
            print(f"seed={seed} draw {k} {label}: {text} (default_rng({seed}))")
            return mpc, sol, x0, extra, rng
        why.append(miss)
    raise AssertionError(f"seed {seed}: no draw of {MAX_DRAWS} is a case of the argument: {why}")


def _case(seed: int, N: int, theta, binding: bool, margins: str = "theta"):
    """The first case of ``seed`` (``_first_case``) of the one-input family."""
    def draw(rng):
        mpc, x0, sol, text = _draw_case(rng, N, theta, binding, margins)
        return mpc, sol, x0, _sign_pattern(sol.v[:, 0], binding), text, None

    mpc, sol, x0, _, _ = _first_case(
        seed, draw, f"N={N} theta={theta} binding={binding} margins={margins}")
    return mpc, x0, sol


def _true_cost(mpc: GCMPC, sol, x0: np.ndarray, Ds) -> float:
    """J = sum_k x_k'Q x_k + u_k'R u_k + x_N'S x_N of the horizon policy
    u_k = -K_k z_k + v_k - Kt_k (x_k - z_k) on the TRUE system x+ = (F + H D_k Ex) x
    + (G + H D_k Eu) u for the scalar sequence Ds."""
    d = mpc.design
    s = d.system
    x, z, J = x0.copy(), x0.copy(), 0.0
    for k, Dk in enumerate(Ds):
        u = -d.K[k] @ z + sol.v[k] - d.Kt[k] @ (x - z)
        J += float(x @ d.Q @ x + u @ d.R @ u)
        D = np.array([[Dk]])
        x = (s.F + s.H @ D @ s.Ex) @ x + (s.G + s.H @ D @ s.Eu) @ u
        z = (s.F - s.G @ d.K[k]) @ z + s.G @ sol.v[k]
    return J + float(x @ d.S @ x)


@pytest.mark.parametrize("margins", ["theta", "box", "given", "given-box"])
@pytest.mark.parametrize(("seed", "N", "theta", "binding"), CASES)
def test_cost_bound_is_attained_with_its_correction(seed, N, theta, binding, margins):
    """The exact worst case of the realized cost (all 2^N vertex sequences) equals
    ``sol.cost_bound`` within 1e-8 of it, and the theta < 1 correction is at least 20 % of the
    bound: an undersized correction (or bound) is exceeded, an oversized one is not attained."""
    mpc, x0, sol = _case(seed, N, theta, binding, margins)
    d = mpc.design
    assert sol.status == "optimal" and sol.slack == 0.0, sol
    assert d.eps_how == "interior minimum", d.eps_how  # the tuned multiplier (docstring)
    if margins.startswith("given"):  # theta only recorded (1.0); the gains below K
        assert np.all(d.Kt[:, 0, 0] <= 0.1 * d.K[:, 0, 0])
    else:
        assert 0.0 <= d.theta < 1.0
    v = sol.v[:, 0]
    assert np.all(v >= -1e-9), v  # the sign pattern of the docstring
    if binding:
        assert v[0] > 1e-3, v
    else:
        assert np.max(np.abs(v)) <= 1e-9, v
    share = _share(mpc, sol, x0)  # how much of the bound the correction is
    costs = {Ds: _true_cost(mpc, sol, x0, Ds) for Ds in itertools.product((-1.0, 1.0), repeat=N)}
    worst = max(costs, key=costs.get)
    j_max = costs[worst]
    print(f"theta={d.theta:.2f} (margins {margins}) eps {d.eps:.6g} ({d.eps_how}), v_0 {v[0]:.4g}: "
          f"max J {j_max:.10g} over {len(costs)} vertex sequences, "
          f"cost_bound {sol.cost_bound:.10g} "
          f"(gap {(sol.cost_bound - j_max) / sol.cost_bound:.2e} of it), correction "
          f"{100 * share:.1f} % of the bound")
    assert j_max <= sol.cost_bound * (1 + 1e-9)  # sound
    assert j_max >= sol.cost_bound * (1 - ATTAINED_REL)  # attained
    assert worst == (1.0,) * N  # D = +1 throughout: the sequence of the docstring
    assert share >= MIN_SHARE  # the correction is a large part of the bound
    # the same through the public bound of given offsets
    assert mpc.cost_bound_of(x0, sol.v, None) == pytest.approx(sol.cost_bound, rel=1e-12)


def _true_cost_matrix(mpc: GCMPC, sol, x0: np.ndarray, Ds) -> float:
    """``_true_cost`` for a sequence of (q, q) matrices D_k."""
    d = mpc.design
    s = d.system
    x, z, J = x0.copy(), x0.copy(), 0.0
    for k, D in enumerate(Ds):
        u = -d.K[k] @ z + sol.v[k] - d.Kt[k] @ (x - z)
        J += float(x @ d.Q @ x + u @ d.R @ u)
        x = (s.F + s.H @ D @ s.Ex) @ x + (s.G + s.H @ D @ s.Eu) @ u
        z = (s.F - s.G @ d.K[k]) @ z + s.G @ sol.v[k]
    return J + float(x @ d.S @ x)


def _draw_two(rng: np.random.Generator, N: int, theta, binding: bool, margins: str):
    """One draw of the two-input family (the test below), solved."""
    f, g = rng.uniform(1.1, 1.4), rng.uniform(0.3, 1.5)
    c = rng.uniform(0.3, 0.5)
    r = 10.0 ** rng.uniform(-1.0, 1.0)
    x01 = rng.uniform(0.5, 2.0)
    a, b = rng.uniform(0.0, np.pi, size=2)
    rot = [np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]) for t in (a, b)]
    U = rot[0] @ np.diag([1.0, rng.uniform(2.0, 3.0)]) @ rot[1]  # condition number 2-3
    text = (f"f={f:.4g} g={g:.4g} c={c:.4g} r={r:.4g} x01={x01:.4g} "
            f"U={U.round(3).tolist()}")
    I2 = np.eye(2)
    F, G = f * I2, g * U
    sysm = UncertainSystem(F, G, I2, c * F, c * G)
    s_ex = float(sla.solve_discrete_are(np.array([[(1 + c) * f]]), np.array([[(1 + c) * g]]),
                                        np.eye(1), r * np.eye(1))[0, 0])
    Mx = np.vstack([I2, -I2, np.zeros((2, 2)), np.zeros((2, 2))])
    Mu = np.vstack([np.zeros((2, 2)), np.zeros((2, 2)), U, -U])  # the physical inputs' box
    o = np.full(8, 100.0)
    x0 = x01 * np.ones(2)

    def build(o):
        return GCMPC(sysm, I2, r * U.T @ U, horizon=N, Mx=Mx, Mu=Mu, o=o, S=s_ex * I2,
                     error_gain=theta)

    mpc = build(o)
    if binding:  # the physical input bound at 0.8 of the nominal feedback's first input
        o[4:] = 0.8 * float((U @ mpc.design.K[0] @ x0)[0])
        mpc = build(o)
    d = mpc.design
    if margins == "given":
        Kt = rng.uniform(0.0, 0.1, size=N)[:, None, None] * d.K
        md = margin_data(sysm.F, sysm.G, sysm.H, sysm.Ex, sysm.Eu, d.K, d.Lbar, d.Mx, d.Mu,
                         1.0, Kt=Kt)
        mpc = GCMPC.from_design(dataclasses.replace(d, margins=md))
        d = mpc.design
    sol = mpc.solve(x0)
    v_phys = sol.v @ U.T  # the physical offsets U v~_k: both equal and >= 0 (the sign pattern)
    ok = bool(np.allclose(v_phys[:, 0], v_phys[:, 1], rtol=1e-6, atol=1e-9)
              and np.all(v_phys >= -1e-9))
    return mpc, sol, x0, ok, text, U


@pytest.mark.parametrize("margins", ["theta", "given"])
@pytest.mark.parametrize(("seed", "N", "theta", "binding"), CASES[:4])
def test_cost_bound_is_attained_with_two_inputs_in_skewed_units(seed, N, theta, binding,
                                                                 margins):
    """Two copies of a scalar system of the family, x0 = x01 (1, 1), a full-block D (q = 2,
    ||D||_2 <= 1), seen through skewed input units u = U u~ (U random, not orthogonal: the
    design's K~ = U^-1 K, R~ = U'R U and its Cholesky factor Lbar are then full matrices, so
    a transposed Lbar or K in the correction changes it; the physical problem, its input box
    and the bound do not depend on U). Everything stays parallel to (1, 1), so the argument of
    the module docstring holds as it is, with D = I (||I||_2 = 1) as the worst case: J(I) =
    cost_bound, and no random diagonal vertex sequence and no sampled D exceeds it."""
    mpc, sol, x0, U, rng = _first_case(
        seed, lambda rng: _draw_two(rng, N, theta, binding, margins),
        f"two inputs N={N} theta={theta} binding={binding} margins={margins}")
    d = mpc.design
    I2 = np.eye(2)
    assert not np.allclose(d.Lbar[0], d.Lbar[0].T)  # a full, non-symmetric factor
    assert sol.status == "optimal" and sol.slack == 0.0, sol
    assert d.eps_how == "interior minimum", d.eps_how
    v_phys = sol.v @ U.T  # the physical offsets U v~_k: both equal and >= 0 (the sign pattern)
    np.testing.assert_allclose(v_phys[:, 0], v_phys[:, 1], rtol=1e-6, atol=1e-9)
    assert np.all(v_phys >= -1e-9), v_phys
    share = _share(mpc, sol, x0)
    j_eye = _true_cost_matrix(mpc, sol, x0, [I2] * N)
    verts = [_true_cost_matrix(mpc, sol, x0, [np.diag(rng.choice((-1.0, 1.0), size=2))
                                              for _ in range(N)]) for _ in range(64)]
    samples = []
    for _ in range(64):  # random directions on the sphere ||D||_2 = 1
        Ds = [rng.standard_normal((2, 2)) for _ in range(N)]
        samples.append(_true_cost_matrix(mpc, sol, x0, [D / np.linalg.norm(D, 2) for D in Ds]))
    print(f"theta={d.theta:.2f} J(D = I) {j_eye:.10g}, cost_bound {sol.cost_bound:.10g} (gap "
          f"{(sol.cost_bound - j_eye) / sol.cost_bound:.2e}), max over {len(verts)} random vertex "
          f"and {len(samples)} random sequences {max(verts + samples):.10g}, correction "
          f"{100 * share:.1f} % of the bound")
    assert j_eye <= sol.cost_bound * (1 + 1e-9)
    assert j_eye >= sol.cost_bound * (1 - ATTAINED_REL)
    assert max(verts + samples) <= j_eye * (1 + 1e-9)
    assert share >= MIN_SHARE
