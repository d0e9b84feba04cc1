"""The design's bounds against the EXACT worst case, where it can be enumerated (issue #11 item 6).

With one uncertainty channel (q = 1) and one additive channel (p = 1), D_k and d_k are scalars
in [-1, 1]. The true state x_k of the horizon policy is affine in each (D_j, d_j) given the
others (x_{j+1} = (F + H D_j Ex) x_j + (G + H D_j Eu) u_j + W d_j), so every row value at step k
is multi-affine in (D_0, d_0, ..., D_{k-1}, d_{k-1}) and its maximum over the box is attained at
one of the 4^k vertex sequences: enumerating them IS the brute-force worst case, exactly.
Against it:

* the margins coef[k] @ phi + const[k] bound the worst case at every step (soundness), and at
  k = 1 (one disturbance, nothing to over-approximate) they equal it (tightness: a larger,
  still sound margin is a wrong margin too);
* the bound ||w_1|| <= phi_1 + rho(1, 0) phi_0 of the error growth is attained;
* the cost bound's theta < 1 correction at step 1 equals the largest offset the true state
  adds, ||Lbar_1'(1 - theta) K_1 e_1||;
* systems whose uncertainty enters through the state only (Eu = 0) or the input only (Ex = 0)
  get their margins (they are uncertain);
* the automatic error gain is the grid's best and does not depend on a row's units;
* the design's eps minimizes tr(P_0) and eps_max is the edge of the valid range.

Every case prints its seed; draws come from ``numpy.random.default_rng(seed)`` only. A case
whose system has no feasible initial state with nonzero disturbance bounds (the bounds would
hold trivially) is not skipped or refused: ``_draw`` takes the next system of the fixed
sequence seed, (seed, 1), (seed, 2), ... (printed) until one is non-vacuous, so every seed
tests something.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest
from _gcmpc_helpers import controllable_pair

from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
from gcmpc_fmu.gcmpc.riccati import riccati_recursion

N = 5


def _system(seed: int | tuple[int, int], ratio: float, additive: float, zero: str = "") -> tuple:
    """A controllable 3-state, 1-input system with one uncertainty channel of ``ratio`` x ||F||
    (``zero`` = "Ex" or "Eu": that part is zero) and an additive channel of ``additive``."""
    rng = np.random.default_rng(seed)
    n, m = 3, 1
    F, G = controllable_pair(rng, n, m, 0.2)
    H = rng.standard_normal((n, 1))
    H /= np.linalg.norm(H)
    Ex = rng.standard_normal((1, n))
    Ex *= ratio * np.linalg.norm(F, 2) / np.linalg.norm(Ex)
    Eu = rng.standard_normal((1, m))
    Eu *= ratio * np.linalg.norm(G, 2) / np.linalg.norm(Eu)
    if zero == "Ex":
        Ex = np.zeros_like(Ex)
    elif zero == "Eu":
        Eu = np.zeros_like(Eu)
    W = additive * rng.standard_normal((n, 1)) if additive else None
    sysm = UncertainSystem(F, G, H, Ex, Eu, W)
    Mx = np.vstack([np.eye(n), -np.eye(n), np.zeros((2 * m, n)), 0.5 * np.eye(1, n)])
    Mu = np.vstack([np.zeros((2 * n, m)), np.eye(m), -np.eye(m), 0.5 * np.ones((1, m))])
    o = np.r_[np.full(2 * n, 3.0), np.full(2 * m, 3.0), 3.0]
    return sysm, np.eye(n), 0.5 * np.eye(m), Mx, Mu, o, rng


def _with_mpc(case: tuple, **kw) -> tuple:
    """A ``_system`` / ``_full_block`` tuple (sysm, Q, R, Mx, Mu, o, rng) with its controller
    inserted before rng: (sysm, Q, R, Mx, Mu, o, mpc, rng)."""
    sysm, Q, R, Mx, Mu, o, rng = case
    return sysm, Q, R, Mx, Mu, o, GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, **kw), rng


def _run(mpc: GCMPC, sol, x0: np.ndarray, Ds, ds):
    """The horizon policy of ``sol`` on the true system for the scalar sequences Ds, ds: the
    row values (k, nr), the offsets the true states see u_k + K_k x_k (k, m) and
    ||Ex x_k + Eu u_k|| per step."""
    d = mpc.design
    s = d.system
    x, z = x0.copy(), x0.copy()
    rows, offs, ys = [], [], []
    for k in range(len(Ds) + 1):
        u = -d.K[k] @ z + sol.v[k] - d.Kt[k] @ (x - z)
        rows.append(d.Mx @ x + d.Mu @ u)
        offs.append(u + d.K[k] @ x)
        ys.append(float(np.linalg.norm(s.Ex @ x + s.Eu @ u)))
        if k == len(Ds):
            break
        D = np.array([[Ds[k]]])
        x_next = (s.F + s.H @ D @ s.Ex) @ x + (s.G + s.H @ D @ s.Eu) @ u
        if s.W.size:
            x_next = x_next + s.W[:, 0] * ds[k]
        z = (s.F - s.G @ d.K[k]) @ z + s.G @ sol.v[k]
        x = x_next
    return np.array(rows), np.array(offs), np.array(ys)


def _worst(mpc: GCMPC, sol, x0: np.ndarray, k: int) -> np.ndarray:
    """The exact worst case over every admissible (D, d) sequence of each row's error term
    (true row - nominal row) at step k: the maximum over the vertex sequences."""
    has_w = mpc.design.system.W.size > 0
    nominal = _run(mpc, sol, x0, [0.0] * k, [0.0] * k)[0][k]
    worst = np.full(nominal.size, -np.inf)
    d_choices = (-1.0, 1.0) if has_w else (0.0,)
    for Ds in itertools.product((-1.0, 1.0), repeat=k):
        for ds in itertools.product(d_choices, repeat=k):
            worst = np.maximum(worst, _run(mpc, sol, x0, Ds, ds)[0][k] - nominal)
    return worst


def _solved(mpc: GCMPC, rng) -> tuple[np.ndarray, object] | None:
    """A feasible initial state whose disturbance bounds phi_0..phi_{N-2} are all nonzero
    (else the margins are zero and every bound holds trivially) and its solution, or None."""
    for i in range(30):
        x0 = 0.85 ** i * rng.uniform(-1.0, 1.0, mpc.design.system.n)
        sol = mpc.solve(x0)
        if sol.status == "optimal" and np.all(sol.phi[:N - 1] > 1e-6):
            return x0, sol
    return None


DRAWS = 20  # systems tried per seed before a case fails as vacuous


def _draw(seed: int, make: Callable[[int | tuple[int, int]], tuple]) -> tuple:
    """The first system of the fixed sequence ``make(seed)``, ``make((seed, 1))``, ... with a
    non-vacuous solved case; ``make`` returns (..., mpc, rng) (``_system``-style tuple plus the
    controller). Returns make's tuple, x0, sol. Prints the draw it took."""
    for i in range(DRAWS):
        sub = seed if i == 0 else (seed, i)
        case = make(sub)
        found = _solved(case[-2], case[-1])
        if found is not None:
            print(f"seed={seed} draw={i} (default_rng({sub}))")
            return (*case, *found)
        print(f"seed={seed} draw={i} (default_rng({sub})): vacuous, next draw")
    raise AssertionError(f"seed={seed}: none of {DRAWS} draws has a feasible initial state "
                         "with nonzero disturbance bounds")


CASES = [(201, 0.4, 0.0, 0.3), (202, 0.3, 0.05, "auto"), (203, 0.25, 0.1, 1.0),
         (204, 0.4, 0.05, 0.6)]


@pytest.mark.parametrize(("seed", "ratio", "additive", "theta"), CASES)
def test_margins_against_the_enumerated_worst_case(seed, ratio, additive, theta):
    """Every step: margin >= exact worst case of every row; step 1: margin == exact worst case."""
    print(f"seed={seed} ratio={ratio} additive={additive} theta={theta}")
    *_, mpc, _, x0, sol = _draw(
        seed, lambda sub: _with_mpc(_system(sub, ratio, additive), error_gain=theta))
    d = mpc.design
    tight = []
    for k in range(1, N):
        margin = d.margins.tightening(sol.phi)[k]
        worst = _worst(mpc, sol, x0, k)
        assert np.all(worst <= margin * (1 + 1e-9) + 1e-12), (k, worst, margin)
        if k == 1:
            np.testing.assert_allclose(worst, margin, rtol=1e-9, atol=1e-12)
        tight.append(float(np.min(worst / margin)))
    print(f"theta={d.theta:.2f} min worst/margin per step k=1..{N - 1}: "
          + " ".join(f"{t:.3f}" for t in tight))


# seeds whose FIRST system is vacuous (only phi = 0 solves: the bounds would hold trivially);
# the case then runs on the next non-vacuous draw of the fixed sequence
VACUOUS_FIRST = [(301, 0.4, 0.0, 0.3), (303, 0.25, 0.1, 1.0)]


@pytest.mark.parametrize(("seed", "ratio", "additive", "theta"), VACUOUS_FIRST)
def test_a_seed_with_a_vacuous_first_system_still_tests_the_bounds(seed, ratio, additive, theta,
                                                                   capsys):
    """The seed's own system has no feasible initial state with nonzero disturbance bounds;
    ``_draw`` takes the next draw, the same one every time (fixed sequence), with nonzero
    margins, and the margins-vs-enumerated-worst-case test runs on it and passes."""
    first = _with_mpc(_system(seed, ratio, additive), error_gain=theta)
    assert _solved(first[-2], first[-1]) is None  # draw 0 is vacuous
    picks = []
    for _ in range(2):
        *_, mpc, _rng, x0, sol = _draw(
            seed, lambda sub: _with_mpc(_system(sub, ratio, additive), error_gain=theta))
        assert np.all(sol.phi[:N - 1] > 1e-6)
        assert np.max(mpc.design.margins.tightening(sol.phi)[1]) > 1e-6
        picks.append((mpc.design.system.F.copy(), x0.copy()))
    np.testing.assert_array_equal(picks[0][0], picks[1][0])
    np.testing.assert_array_equal(picks[0][1], picks[1][1])
    test_margins_against_the_enumerated_worst_case(seed, ratio, additive, theta)
    out = capsys.readouterr().out
    print(out)
    assert f"seed={seed} draw=0 (default_rng({seed})): vacuous" in out


@pytest.mark.parametrize(("seed", "ratio", "additive", "theta"), CASES)
def test_error_growth_and_cost_correction_are_attained_at_step_1(seed, ratio, additive, theta):
    """||w_1|| = |D_1| ||Ex x_1 + Eu u_1|| reaches phi_1 + rho(1, 0) phi_0 (+ the additive
    channel's c_1) for some D_0 (and d_0), and the offset the true state adds at step 1,
    ||Lbar_1'(vt_1 - v_1)||, reaches cost_coef[1] @ phi: the bounds are attained, not loose."""
    print(f"seed={seed} ratio={ratio} additive={additive} theta={theta}")
    *_, mpc, _, x0, sol = _draw(
        seed, lambda sub: _with_mpc(_system(sub, ratio, additive), error_gain=theta))
    d = mpc.design
    md = d.margins
    wc = md.w_const if md.w_const is not None else np.zeros(N)
    y_best = off_best = -np.inf
    d_choices = (-1.0, 1.0) if additive else (0.0,)
    for D0 in (-1.0, 1.0):
        for d0 in d_choices:
            _, offs, ys = _run(mpc, sol, x0, [D0], [d0])
            y_best = max(y_best, ys[1])
            off_best = max(off_best, float(np.linalg.norm(d.Lbar[1].T @ (offs[1] - sol.v[1]))))
    bound_y = sol.phi[1] + md.rho[1, 0] * sol.phi[0] + wc[1]
    assert md.rho[1, 0] > 0
    assert y_best == pytest.approx(bound_y, rel=1e-9, abs=1e-12)
    # the cost correction acts on the H channel's error (its bound is for d = 0)
    off_h = max(float(np.linalg.norm(d.Lbar[1].T @ (_run(mpc, sol, x0, [D0], [0.0])[1][1]
                                                    - sol.v[1]))) for D0 in (-1.0, 1.0))
    assert off_h == pytest.approx(float(md.cost_coef[1] @ sol.phi), rel=1e-9, abs=1e-12)
    if d.theta < 1.0:
        assert off_h > 1e-9
    assert off_best >= off_h - 1e-12
    # the bound of ||w_k|| at step 2 (error growth through Cphi) bounds the enumeration
    top = max(_run(mpc, sol, x0, list(Ds), list(ds))[2][2]
              for Ds in itertools.product((-1.0, 1.0), repeat=2)
              for ds in itertools.product(d_choices, repeat=2))
    assert top <= float(md.Cphi[2] @ (sol.phi + wc)) * (1 + 1e-9) + 1e-12
    print(f"theta={d.theta:.2f} ||y_1|| max {y_best:.4g}, offset max {off_h:.4g}, "
          f"||y_2|| max {top:.4g} <= {float(md.Cphi[2] @ (sol.phi + wc)):.4g}")


@pytest.mark.parametrize("zero", ["Eu", "Ex"])
def test_uncertainty_through_state_or_input_alone_gets_margins(zero):
    """D entering through the state only (Eu = 0) or the input only (Ex = 0) is uncertainty:
    the margins are positive and equal the enumerated worst case at step 1."""
    seed = 205
    print(f"seed={seed} zero={zero}")
    *_, mpc, _, x0, sol = _draw(
        seed, lambda sub: _with_mpc(_system(sub, 0.4, 0.0, zero=zero), error_gain=0.5))
    margin = mpc.design.margins.tightening(sol.phi)
    assert np.max(margin[1]) > 1e-6
    np.testing.assert_allclose(_worst(mpc, sol, x0, 1), margin[1], rtol=1e-9, atol=1e-12)
    assert np.all(_worst(mpc, sol, x0, 3) <= margin[3] * (1 + 1e-9) + 1e-12)


def _score(mpc: GCMPC) -> float:
    """Sum of the row-normalized tightening coefficients (with the constant part)."""
    d = mpc.design
    rown = np.linalg.norm(np.hstack([d.Mx, d.Mu]), axis=1)
    md = d.margins
    return float(np.sum(md.coef / rown[None, :, None]) + np.sum(md.const_or_zero()
                                                               / rown[None, :]))


@pytest.mark.parametrize("additive", [0.0, 0.05])
def test_automatic_error_gain_is_the_best_on_its_grid_and_unit_free(additive):
    """error_gain="auto" gives total row-normalized margins no larger than any theta of its
    grid 0.05..1, and the same theta when a row and its bound are rescaled (the choice does not
    depend on the units of a row)."""
    seed = 206
    print(f"seed={seed} additive={additive}")
    sysm, Q, R, Mx, Mu, o, _ = _system(seed, 0.3, additive)
    auto = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
    scores = {th: _score(GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=th))
              for th in np.linspace(0.05, 1.0, 20)}
    best = min(scores, key=scores.get)
    print(f"auto theta {auto.design.theta:.2f}, grid best {best:.2f}, "
          f"score {_score(auto):.4g} vs theta=1 {scores[1.0]:.4g}")
    # the cost bound's correction is (1 - theta) K e (theta <= 1: docs/gcmpc.md section 2)
    assert 0.0 < auto.design.theta <= 1.0
    assert _score(auto) <= min(scores.values()) * (1 + 1e-9)
    assert max(scores.values()) > min(scores.values()) * (1 + 1e-6)  # the choice matters
    scale = np.ones(o.size)
    scale[0], scale[-1] = 1e3, 1e-2
    rescaled = GCMPC(sysm, Q, R, horizon=N, Mx=scale[:, None] * Mx, Mu=scale[:, None] * Mu,
                     o=scale * o)
    assert rescaled.design.theta == pytest.approx(auto.design.theta, abs=1e-12)


@pytest.mark.parametrize(("seed", "how"), [(207, "fraction of eps_max"),
                                         (208, "interior minimum"), (209, "interior minimum"),
                                         (212, "interior minimum")])
def test_eps_minimizes_the_trace_and_eps_max_is_the_edge_of_the_valid_range(seed, how):
    """The design's eps minimizes tr(P_0) over a grid of (0, eps_max) (within the refinement
    tolerance; an interior minimum is a local minimum too), the recursion is valid just below
    eps_max and invalid just above it."""
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, _ = _system(seed, 0.3, 0.0)
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
    d = mpc.design
    S = d.S
    assert 0 < d.eps < d.eps_max
    assert d.eps_how == how

    def trace(eps: float) -> float:
        res = riccati_recursion(sysm, Q, R, S, N, 1.0 / eps)
        return np.inf if res is None else float(np.trace(res.P[0]))

    assert np.isfinite(trace(d.eps_max * (1 - 1e-6)))
    assert not np.isfinite(trace(d.eps_max * (1 + 1e-4)))
    t_design = float(np.trace(d.P[0]))
    assert t_design == pytest.approx(trace(d.eps), rel=1e-12)
    # "fraction of eps_max": the trace decreases up to eps_max, where Rbar blows up; the
    # design takes 0.95 eps_max (docs/gcmpc.md), the best of the eps up to there
    top = 0.95 if d.eps_how == "fraction of eps_max" else 1.0 - 1e-9
    if top == 0.95:
        assert d.eps == pytest.approx(0.95 * d.eps_max, rel=1e-12)
        assert trace(0.99 * d.eps_max) < t_design
    grid = d.eps_max * np.r_[np.logspace(-6, np.log10(top), 200)]
    t_grid = np.array([trace(e) for e in grid])
    print(f"eps {d.eps:.4g} ({d.eps_how}), eps_max {d.eps_max:.4g}, tr P0 {t_design:.6g}, "
          f"grid min {t_grid.min():.6g}")
    assert t_design <= t_grid.min() * (1 + 1e-6)
    if how == "interior minimum":
        for f in (1 - 1e-3, 1 + 1e-3, 0.9, 1.1):
            assert trace(f * d.eps) >= t_design * (1 - 1e-9), f


def test_a_margin_record_without_the_additive_constant_is_the_zero_constant():
    """A design pickled before the additive channel has ``margins.const`` = None: its
    tightening is coef @ phi with shape (N, nr), and the online problem built from it solves
    exactly as the record with the zero constant."""
    import dataclasses
    import pickle

    seed = 208
    print(f"seed={seed}")
    _, _, _, Mx, _, _, mpc, _, x0, sol = _draw(
        seed, lambda sub: _with_mpc(_system(sub, 0.3, 0.0)))
    d = mpc.design
    old = pickle.loads(pickle.dumps(d))
    old.margins = dataclasses.replace(old.margins, const=None, w_const=None)
    tight = old.margins.tightening(sol.phi)
    assert tight.shape == (N, Mx.shape[0])
    np.testing.assert_allclose(tight, d.margins.coef @ sol.phi, rtol=0, atol=0)
    sol_old = GCMPC.from_design(old).solve(x0)
    assert sol_old.status == sol.status
    np.testing.assert_allclose(sol_old.u, sol.u, rtol=1e-9, atol=1e-12)
    assert sol_old.cost_bound == pytest.approx(sol.cost_bound, rel=1e-9)


def _full_block(seed: int | tuple[int, int]) -> tuple:
    """A 3-state, 1-input system with two uncertainty channels (30 % of ||F||) and a two-column
    additive channel, box rows and one mixed row (with m = q the offsets could cancel the
    uncertainty's argument y_k, phi = 0: nothing to test)."""
    rng = np.random.default_rng(seed)
    n, m, q = 3, 1, 2
    F = np.eye(n) + 0.2 * rng.standard_normal((n, n))
    G = rng.standard_normal((n, m))
    H = rng.standard_normal((n, q))
    H /= np.linalg.norm(H, 2)
    Ex = rng.standard_normal((q, n))
    Ex *= 0.3 * np.linalg.norm(F, 2) / np.linalg.norm(Ex, 2)
    Eu = rng.standard_normal((q, m))
    Eu *= 0.3 * np.linalg.norm(G, 2) / np.linalg.norm(Eu, 2)
    W = 0.05 * rng.standard_normal((n, 2))
    sysm = UncertainSystem(F, G, H, Ex, Eu, W)
    Mx = np.vstack([np.eye(n), -np.eye(n), np.zeros((2 * m, n)), 0.5 * np.eye(1, n)])
    Mu = np.vstack([np.zeros((2 * n, m)), np.eye(m), -np.eye(m), 0.5 * np.eye(1, m)])
    o = np.r_[np.full(2 * n, 3.0), np.full(2 * m, 3.0), 3.0]
    return sysm, np.eye(n), 0.5 * np.eye(m), Mx, Mu, o, rng


def _step1(mpc: GCMPC, sol, x0: np.ndarray, D0: np.ndarray, d0: np.ndarray):
    """The true x_1, u_1 of the horizon policy after one step with (D0, d0)."""
    d, s = mpc.design, mpc.design.system
    u0 = -d.K[0] @ x0 + sol.v[0]
    x1 = (s.F + s.H @ D0 @ s.Ex) @ x0 + (s.G + s.H @ D0 @ s.Eu) @ u0 + s.W @ d0
    z1 = (s.F - s.G @ d.K[0]) @ x0 + s.G @ sol.v[0]
    u1 = -d.K[1] @ z1 + sol.v[1] - d.Kt[1] @ (x1 - z1)
    return x1, u1


@pytest.mark.parametrize("theta", [0.3, "auto"])
def test_step_1_gains_are_exact_for_full_blocks(theta):
    """With q = 2 channels and a two-column W, one step of the horizon policy
    from x0 realizes, for the maximizing rank-one D_0 (and unit d_0): the margin of every row at
    k = 1 (coef[1] @ phi, plus const[1] for d), the error-growth gain (the error part of
    Ex x_1 + Eu u_1 reaches rho(1, 0) phi_0; the additive part c_1), and the offset correction
    of the cost bound (||Lbar_1'(1 - theta) K_1 e_1|| reaches cost_coef[1] @ phi). No sampled
    D_0 exceeds them."""
    seed = 209
    print(f"seed={seed} theta={theta}")
    sysm, _, _, Mx, Mu, _, mpc, rng, x0, sol = _draw(
        seed, lambda sub: _with_mpc(_full_block(sub), error_gain=theta))
    d, s, md = mpc.design, sysm, mpc.design.margins
    u0 = -d.K[0] @ x0 + sol.v[0]
    y0 = s.Ex @ x0 + s.Eu @ u0
    phi0 = float(np.linalg.norm(y0))
    assert phi0 == pytest.approx(sol.phi[0], rel=1e-9)
    zq, zp = np.zeros((2, 2)), np.zeros(2)  # D_0 = 0, d_0 = 0
    x1n, u1n = _step1(mpc, sol, x0, zq, zp)

    def top_D(B: np.ndarray) -> np.ndarray:
        """The rank-one ||D|| = 1 maximizing ||B D y0||: B's top right singular vector times
        y0' / ||y0||."""
        _, _, vt = np.linalg.svd(np.atleast_2d(B))
        return np.outer(vt[0], y0) / phi0

    def top_d(B: np.ndarray) -> np.ndarray:
        _, _, vt = np.linalg.svd(np.atleast_2d(B))
        return vt[0]

    # rows at k = 1: the H part and the W part separately, each attained
    c_rows = Mx - Mu @ d.Kt[1]
    for i in range(Mx.shape[0]):
        D = top_D(c_rows[i] @ s.H)
        x1, u1 = _step1(mpc, sol, x0, D, zp)
        got = abs(float(Mx[i] @ (x1 - x1n) + Mu[i] @ (u1 - u1n)))
        assert got == pytest.approx(float(md.coef[1, i] @ sol.phi), rel=1e-9, abs=1e-12)
        dd = top_d(c_rows[i] @ s.W)
        x1, u1 = _step1(mpc, sol, x0, zq, dd)
        got_w = abs(float(Mx[i] @ (x1 - x1n) + Mu[i] @ (u1 - u1n)))
        # at k = 1 the constant is the W part alone (no earlier w to grow through)
        assert got_w == pytest.approx(float(md.const[1, i]), rel=1e-9, abs=1e-12)
    # error growth: the error part of y_1 = Ex x_1 + Eu u_1
    B = s.Ex - s.Eu @ d.Kt[1]
    x1, u1 = _step1(mpc, sol, x0, top_D(B @ s.H), zp)
    err = float(np.linalg.norm(s.Ex @ (x1 - x1n) + s.Eu @ (u1 - u1n)))  # = B e_1
    assert err == pytest.approx(md.rho[1, 0] * phi0, rel=1e-9, abs=1e-12)
    x1, u1 = _step1(mpc, sol, x0, zq, top_d(B @ s.W))
    err_w = float(np.linalg.norm(s.Ex @ (x1 - x1n) + s.Eu @ (u1 - u1n)))
    assert err_w == pytest.approx(float(md.w_const[1]), rel=1e-9, abs=1e-12)
    # the cost bound's offset correction
    Bc = d.Lbar[1].T @ d.K[1] @ s.H
    x1, u1 = _step1(mpc, sol, x0, top_D(Bc), zp)
    off = float(np.linalg.norm(d.Lbar[1].T @ ((u1 + d.K[1] @ x1) - sol.v[1])))
    assert off == pytest.approx(float(md.cost_coef[1] @ sol.phi), rel=1e-9, abs=1e-12)
    for _ in range(200):  # nothing sampled goes beyond
        D = rng.standard_normal((2, 2))
        D /= np.linalg.norm(D, 2)
        x1, u1 = _step1(mpc, sol, x0, D, zp)
        y_err = float(np.linalg.norm(s.Ex @ (x1 - x1n) + s.Eu @ (u1 - u1n)))
        assert y_err <= md.rho[1, 0] * phi0 * (1 + 1e-9)
        rows = np.abs(Mx @ (x1 - x1n) + Mu @ (u1 - u1n))
        assert np.all(rows <= md.coef[1] @ sol.phi * (1 + 1e-9) + 1e-12)
    print(f"theta={d.theta:.2f} rho(1,0) {md.rho[1, 0]:.4g}, c_1 {md.w_const[1]:.4g}, "
          f"cost_coef[1]@phi {float(md.cost_coef[1] @ sol.phi):.4g}")


def test_scalar_system_with_an_additive_channel_gets_its_constant():
    """n = m = q = p = 1 (W has one entry): the tightening is the enumerated worst case at
    k = 1 and bounds it at every step."""
    seed = 210
    print(f"seed={seed}")
    sysm = UncertainSystem([[1.05]], [[0.4]], [[1.0]], [[0.2]], [[0.05]], [[0.03]])
    Mx, Mu = np.array([[1.0], [-1.0], [0.0], [0.0]]), np.array([[0.0], [0.0], [1.0], [-1.0]])
    o = np.array([2.0, 2.0, 1.0, 1.0])
    mpc = GCMPC(sysm, np.eye(1), np.eye(1), horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    x0 = np.array([1.2])
    sol = mpc.solve(x0)
    assert sol.status == "optimal"
    tight = mpc.design.margins.tightening(sol.phi)
    assert np.all(mpc.design.margins.const[1:] > 0)
    np.testing.assert_allclose(_worst(mpc, sol, x0, 1), tight[1], rtol=1e-9, atol=1e-12)
    for k in range(2, N):
        assert np.all(_worst(mpc, sol, x0, k) <= tight[k] * (1 + 1e-9) + 1e-12)


def test_a_zero_row_and_no_multiplicative_uncertainty_change_nothing():
    """A constraint row 0 x + 0 u <= 1 changes neither the chosen theta nor the other rows'
    margins; ``margin_data`` of a system whose uncertainty never enters (Ex = Eu = 0, H != 0)
    gives no tightening at all."""
    from gcmpc_fmu.gcmpc.margins import margin_data

    seed = 211
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, _ = _system(seed, 0.3, 0.05)
    base = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o)
    Mx0 = np.vstack([Mx, np.zeros((1, Mx.shape[1]))])
    Mu0 = np.vstack([Mu, np.zeros((1, Mu.shape[1]))])
    zero = GCMPC(sysm, Q, R, horizon=N, Mx=Mx0, Mu=Mu0, o=np.r_[o, 1.0])
    assert zero.design.theta == base.design.theta
    np.testing.assert_allclose(zero.design.margins.coef[:, :-1], base.design.margins.coef,
                               rtol=1e-12, atol=0)
    assert np.all(zero.design.margins.coef[:, -1] == 0)
    d = base.design
    md = margin_data(sysm.F, sysm.G, sysm.H, np.zeros_like(sysm.Ex), np.zeros_like(sysm.Eu),
                     d.K, d.Lbar, Mx, Mu, 0.5)
    assert np.all(md.coef == 0) and np.all(md.cost_coef == 0) and np.all(md.rho == 0)
