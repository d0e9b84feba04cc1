"""Terminal rows and the "block" terminal set against independent computations (issue #11
item 6, the mutation run of gcmpc/terminal.py).

* ``terminal_rows``: nom_x x0 + nom_v v is T z_N of a simulation; the margin coefficient of
  phi is gamma @ Cphi with gamma[i, j] = max over ||w_j|| <= 1 of T_i e_N when only w_j acts,
  measured by SIMULATING the true system's error e_{k+1} = (F - G Kt_k) e_k + H w_k + W d_k
  (the horizon policy u_k = -K_k z_k + v_k - Kt_k (x_k - z_k)) with unit impulses; the
  additive channel's constant is the same for W's impulses plus gamma @ Cphi @ w_const; with
  the uncertainty entering through the input only (Ex = 0) or the state only (Eu = 0) the
  margins are not zero.
* ``design_terminal_set(uncertainty="block")`` with an additive channel: at every vertex x of
  the polytope and for every facet h'x <= b, the exact worst case over ||D||_2 <= 1 and
  ||d||_2 <= 1 of h'x+ is h'Acl x + ||H'h|| ||E x|| + ||W'h|| (x -> ||E x|| is convex, so the
  vertices are where the maximum over the polytope is), and it is <= b: the set is robustly
  invariant for the full block, not only for the box; and the set lies inside the constraints.
* ``rpi_polytope`` where its LPs meet an unbounded constraint set (only some states
  constrained) or a mapped row that is zero (a state the loop resets): a set is found, and it
  is invariant for every vertex matrix (checked at the polytope's vertices) and inside, and
  every row of the returned sets is a facet (the redundant ones are removed).

Seeds are printed; draws come from ``numpy.random.default_rng(seed)`` only.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _gcmpc_helpers import error_impulses, random_problem
from scipy.optimize import linprog
from scipy.spatial import HalfspaceIntersection

from gcmpc_fmu.gcmpc import GCMPC, UncertainSystem
from gcmpc_fmu.gcmpc.terminal import (
    TerminalSetEmpty,
    TerminalSetError,
    affine_rows,
    box_vertices,
    constrained_states,
    design_terminal_set,
    rpi_polytope,
    terminal_rows,
)


def _system(seed: int, zero: str, additive: float, n: int = 3, m: int = 1, q: int = 2,
            h: float = 0.15):
    sysm, Q, R, Mx, Mu, o, rng = random_problem(seed, n, m, q=q, h=h)
    Ex, Eu = sysm.Ex.copy(), sysm.Eu.copy()
    if zero == "Ex":
        Ex[:] = 0.0
    elif zero == "Eu":
        Eu[:] = 0.0
    W = additive * rng.standard_normal((n, 2)) if additive else None
    return UncertainSystem(sysm.F, sysm.G, sysm.H, Ex, Eu, W), Q, R, Mx, Mu, o, rng


def _error_map(d, j: int, B: np.ndarray) -> np.ndarray:
    """e_N (n, cols) of the true system when only step j's disturbance acts, through B (H or
    W), one column per unit input: simulated, x and z stepped separately."""
    return error_impulses(d, j, B)[0][d.N]


@pytest.mark.parametrize(("seed", "zero", "additive"),
                         [(601, "", 0.05), (602, "Ex", 0.0), (603, "Eu", 0.03)])
def test_terminal_rows_equal_the_simulated_error_impulses(seed, zero, additive):
    print(f"seed={seed} zero={zero} additive={additive}")
    sysm, Q, R, Mx, Mu, o, rng = _system(seed, zero, additive)
    N = 4
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    d = mpc.design
    n, m = sysm.n, sysm.m
    T = rng.standard_normal((3, n))
    t = rng.uniform(0.5, 1.5, 3)
    rows = terminal_rows(d, T, t)
    np.testing.assert_array_equal(rows.t, t)
    # nominal: T z_N of the simulated nominal policy
    x0 = rng.uniform(-1.0, 1.0, n)
    v = rng.uniform(-1.0, 1.0, N * m)
    z = x0.copy()
    for k in range(N):
        z = (sysm.F - sysm.G @ d.K[k]) @ z + sysm.G @ v[k * m:(k + 1) * m]
    np.testing.assert_allclose(rows.nom_x @ x0 + rows.nom_v @ v, T @ z, rtol=1e-10, atol=1e-10)
    # margins: gamma from simulated impulses of H w_j
    gam = np.stack([np.linalg.norm(T @ _error_map(d, j, sysm.H), axis=1) for j in range(N)],
                   axis=1)
    assert np.all(gam[:, -1] > 0)  # w_{N-1} moves x_N
    md = d.margins
    np.testing.assert_allclose(rows.coef, gam @ md.Cphi, rtol=1e-9, atol=1e-12)
    assert np.all(rows.coef > 0)
    # the additive constant
    want = np.zeros(3)
    if additive:
        want += sum(np.linalg.norm(T @ _error_map(d, j, sysm.W), axis=1) for j in range(N))
        if md.w_const is not None:
            want += gam @ (md.Cphi @ md.w_const)
        assert np.all(want > 0)
    np.testing.assert_allclose(rows.const, want, rtol=1e-9, atol=1e-12)


def test_affine_rows_do_not_depend_on_the_order_of_their_terms():
    """``affine_rows`` sums its terms: an input term of an earlier step listed before a state
    term of a later one gives the rows of the other order (every disturbance step j of every
    term counts; a j >= k skip of one term must not end the sum)."""
    seed = 601
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, rng = _system(seed, "", 0.05)
    N = 4
    d = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5).design
    Tx, Tu = rng.standard_normal((3, sysm.n)), rng.standard_normal((3, sysm.m))
    t = np.ones(3)
    a = affine_rows(d, [("x", N, Tx), ("u", 1, Tu)], t)
    b = affine_rows(d, [("u", 1, Tu), ("x", N, Tx)], t)
    for f in ("nom_x", "nom_v", "coef", "const"):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-12, atol=1e-14)
    assert np.all(a.coef > 0) and np.all(a.const > 0)


def _vertices(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = np.zeros(A.shape[1] + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([A, np.linalg.norm(A, axis=1, keepdims=True)]), b_ub=b,
                  bounds=[(None, None)] * A.shape[1] + [(0, None)], method="highs")
    assert res.status == 0 and res.x[-1] > 0
    return HalfspaceIntersection(np.hstack([A, -b[:, None]]), res.x[:-1]).intersections


def _switching_growth(Acl: np.ndarray, H: np.ndarray, E: np.ndarray, products: int = 4096
                      ) -> float:
    """A lower bound of the joint spectral radius of the loop's vertex matrices
    Acl + H diag(+-1) E (admissible D, ||D||_2 = 1): max rho(P)^(1/k) over every product P of
    k of them, k up to where there are ``products`` of them. Above 1, a periodic switching of
    D makes the loop grow from every state off a proper subspace, so no robust invariant set
    inside bounded constraints has an interior."""
    q = H.shape[1]
    verts = [Acl + H @ np.diag(sg) @ E for sg in itertools.product((-1.0, 1.0), repeat=q)]
    prods, best, k = [np.eye(Acl.shape[0])], 0.0, 0
    while len(prods) * len(verts) <= products:
        k += 1
        prods = [V @ P for P in prods for V in verts]
        best = max(best, max(float(np.max(np.abs(np.linalg.eigvals(P)))) for P in prods)
                   ** (1.0 / k))
    return best


# seed 1612: the loop under the terminal gain is stable for every constant D (spectral radius
# <= 0.969) but grows under a period-12 switching (1.004 per step), so the maximal set has no
# interior and the pre-set iteration does not converge: the set must be refused, by name (the
# test assumed a set for every draw and failed on this one)
# seed 2613: HiGHS's warm-started simplex stopped with "Unknown" in the redundancy pass (the
# module raised "LP failed"); with the cold-start retry the iteration empties the set, and
# ``_additive_excess`` shows it is empty: an adversary from the origin leaves the constraints
# (slow: 49 iterations until empty, ~60 s at load 3-6)
@pytest.mark.parametrize(("seed", "q", "additive"),
                         [(613, 2, 0.02), (612, 1, 0.0), (1612, 1, 0.0),
                          pytest.param(2613, 2, 0.02, marks=pytest.mark.slow)])
def test_block_terminal_set_is_invariant_for_the_exact_block_worst_case(seed, q, additive):
    """The "block" set meets the exact full-block worst case at its vertices; where an
    independent certificate (``_switching_growth`` > 1) shows that no set with an interior
    exists, the module refuses by name instead."""
    print(f"seed={seed} q={q} additive={additive}")
    sysm, Q, R, Mx, Mu, o, _ = _system(seed, "", additive, n=2, m=1, q=q, h=0.05)
    mpc = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o, error_gain=0.5)
    d = mpc.design
    assert list(constrained_states(d)) == [0, 1]  # so the default law is K_{N-1} itself
    Kf = d.K[-1]
    Acl = sysm.F - sysm.G @ Kf
    E = sysm.Ex - sysm.Eu @ Kf
    growth = _switching_growth(Acl, sysm.H, E)
    print(f"switching growth >= {growth:.4f} per step")
    if growth > 1.0:  # no set with an interior exists: refused by name (a short iteration
        # budget: the default 60 iterations take ~10 s CPU to say the same)
        with pytest.raises(TerminalSetError, match="did not converge"):
            design_terminal_set(d, uncertainty="block", max_iter=10)
        return
    try:
        ts = design_terminal_set(d, uncertainty="block")
    except TerminalSetEmpty as err:
        excess = _additive_excess(Acl, sysm.H, E, sysm.W, Mx - Mu @ Kf, o)
        print(f"empty ({err}); an adversary from 0 exceeds a row by {excess:.3f} of its bound")
        assert excess > 0.0
        return
    assert ts.uncertainty == "block"
    A, b = ts.A, ts.b
    np.testing.assert_array_equal(ts.Kf, Kf)
    np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0, rtol=1e-12)
    V = _vertices(A, b)
    worst = -np.inf
    for x in V:
        for h, bh in zip(A, b, strict=True):
            top = (h @ Acl @ x + np.linalg.norm(sysm.H.T @ h) * np.linalg.norm(E @ x)
                   + (np.linalg.norm(sysm.W.T @ h) if sysm.W.size else 0.0))
            worst = max(worst, top - bh)
        # inside the constraints under u = -Kf x
        assert np.all((Mx - Mu @ Kf) @ x <= o + 1e-7)
    print(f"{A.shape[0]} facets, {V.shape[0]} vertices, worst h'x+ - b {worst:.3g}")
    assert worst <= 1e-7
    # its vertices (on the boundary, to round-off) are in it; a point 1e-6 beyond a facet is not
    assert all(ts.contains(x) for x in V)
    assert not ts.contains(V[0] + 1e-6 * A[int(np.argmax(A @ V[0] - b))])
    # not the trivial set: a ball of positive radius inside
    assert ts.check["chebyshev_radius"] > 1e-3
    assert _irredundant(A, b)


def _additive_excess(Acl: np.ndarray, H: np.ndarray, E: np.ndarray, W: np.ndarray,
                     Cx: np.ndarray, c: np.ndarray, steps: int = 200) -> float:
    """max over the rows of (Cx_i x_T - c_i) / c_i from x_0 = 0 under a feasible adversary of
    x+ = Acl x + H w + W d, ||w|| <= ||E x||, ||d|| <= 1: w and d aligned with the nominal
    costate (Acl')^(T-1-k) Cx_i. Above 0 no robust invariant set exists: the constraints and
    the uncertainty are symmetric, so a nonempty one S gives the invariant (S - S) / 2, which
    holds 0."""
    worst = -np.inf
    for row, ci in zip(Cx, c, strict=True):
        lam = [row]
        for _ in range(steps - 1):
            lam.append(Acl.T @ lam[-1])
        x = np.zeros(Acl.shape[0])
        for lk in lam[::-1]:
            hw, ww = H.T @ lk, W.T @ lk
            w = np.linalg.norm(E @ x) * hw / max(float(np.linalg.norm(hw)), 1e-300)
            x = Acl @ x + H @ w + W @ (ww / max(float(np.linalg.norm(ww)), 1e-300))
        worst = max(worst, float((row @ x - ci) / ci))
    return worst


def _irredundant(A: np.ndarray, b: np.ndarray) -> bool:
    """Every row is a facet: without it, its own maximum over the others exceeds its bound
    (the set's redundant rows are removed; scipy's LP, not the module's)."""
    for i in range(A.shape[0]):
        others = np.delete(np.arange(A.shape[0]), i)
        res = linprog(-A[i], A_ub=A[others], b_ub=b[others], bounds=[(None, None)] * A.shape[1],
                      method="highs")
        if res.status == 0 and -res.fun <= b[i] + 1e-9:
            return False
    return True


def _box_invariant(ts, vertices, Cx, c) -> float:
    """max over the polytope's vertices x, the vertex matrices A_v and the facets h'x <= b of
    h'A_v x - b, and of the constraint rows Cx x - c (<= 0: invariant and inside)."""
    V = _vertices(ts.A, ts.b)
    worst = -np.inf
    for x in V:
        for Av in vertices:
            worst = max(worst, float(np.max(ts.A @ (Av @ x) - ts.b)))
        worst = max(worst, float(np.max(Cx @ x - c)))
    return worst


def test_constraints_on_some_states_only_give_an_invariant_set():
    """Only |x_0| <= 1 is constrained (the constraint set is a slab, unbounded in x_1): the
    first LPs of the pre-set iteration are unbounded, which is "not redundant", not "empty";
    the maximal set is bounded (x_1 moves x_0), invariant for every vertex matrix and inside."""
    F = np.array([[1.0, 0.1], [0.0, 1.0]])
    G = np.array([[0.005], [0.1]])
    H = np.array([[0.0], [0.02]])
    Ex, Eu = np.array([[0.5, 0.0]]), np.zeros((1, 1))
    Kf = np.array([[6.0, 4.0]])
    Mx, Mu, o = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.zeros((2, 1)), np.array([1.0, 1.0])
    ts = rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o)
    assert ts.check["chebyshev_radius"] > 1e-3
    assert ts.A.shape[0] > 2  # rows beyond the slab: the set is bounded
    assert _irredundant(ts.A, ts.b)
    worst = _box_invariant(ts, box_vertices(F, G, H, Ex, Eu, Kf), Mx - Mu @ Kf, o)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, worst {worst:.3g}")
    assert worst <= 1e-7


def test_a_state_the_loop_resets_gives_zero_mapped_rows_and_a_set():
    """x_1+ = 0 (a state the closed loop resets every step): the pre-set of |x_1| <= 1 maps
    to the zero row 0 x <= 1 (always true, skipped); the set is found, invariant and inside."""
    F = np.array([[0.9, 0.3], [0.0, 0.0]])
    G = np.array([[0.1], [0.0]])
    H = np.array([[0.05], [0.0]])
    Ex, Eu = np.array([[1.0, 0.0]]), np.zeros((1, 1))
    Kf = np.array([[1.0, 0.0]])
    Mx = np.vstack([np.eye(2), -np.eye(2)])
    Mu, o = np.zeros((4, 1)), np.array([1.0, 1.0, 1.0, 1.0])
    vs = box_vertices(F, G, H, Ex, Eu, Kf)
    assert all(np.all(Av[1] == 0) for Av in vs)  # the row of x_1 maps to zero
    ts = rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o)
    worst = _box_invariant(ts, vs, Mx - Mu @ Kf, o)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, worst {worst:.3g}")
    assert worst <= 1e-7
    assert ts.check["chebyshev_radius"] > 1e-3


def test_box_set_with_input_uncertainty_is_invariant_for_the_true_vertex_loops():
    """Uncertainty through the input too (Eu != 0): the "box" set is invariant for the loops
    built here from the true system, (F + H diag(s) Ex) x + (G + H diag(s) Eu) u with
    u = -Kf x, for every sign vector s, and inside the constraints."""
    F = np.array([[1.0, 0.1], [0.0, 1.0]])
    G = np.array([[0.005], [0.1]])
    H = np.array([[0.0, 0.01], [0.03, 0.0]])
    Ex, Eu = np.array([[0.5, 0.0], [0.0, 0.4]]), np.array([[0.3], [0.6]])
    Kf = np.array([[6.0, 4.0]])
    Mx = np.vstack([np.eye(2), -np.eye(2), np.zeros((2, 2))])
    Mu = np.vstack([np.zeros((4, 1)), [[1.0]], [[-1.0]]])
    o = np.array([1.0, 2.0, 1.0, 2.0, 8.0, 8.0])
    loops = [(F + H @ np.diag(sg) @ Ex) - (G + H @ np.diag(sg) @ Eu) @ Kf
             for sg in itertools.product((-1.0, 1.0), repeat=2)]
    ts = rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o, uncertainty="box")
    worst = _box_invariant(ts, loops, Mx - Mu @ Kf, o)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, worst {worst:.3g}")
    assert worst <= 1e-7
    assert ts.check["chebyshev_radius"] > 1e-3
    # with Eu's sign flipped the loops differ: the check can fail
    flipped = rpi_polytope(F, G, H, Ex, -Eu, Kf, Mx, Mu, o, uncertainty="box")
    assert _box_invariant(flipped, loops, Mx - Mu @ Kf, o) > 1e-6


def test_a_fixed_constant_state_gives_the_slice_and_a_moving_one_is_refused():
    """``fixed``: a constant state x_2 = 1 (kept by every loop) held at 1: the set is the slice
    at x_2 = 1 of an affine loop (x_0, x_1 driven by the constant), invariant there; a state
    the loop moves cannot be fixed (by name); a row budget smaller than the iteration needs
    is refused by name (``max_rows``)."""
    F = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.02], [0.0, 0.0, 1.0]])
    G = np.array([[0.005], [0.1], [0.0]])
    H = np.array([[0.0], [0.02], [0.0]])
    Ex, Eu = np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 1))
    Kf = np.array([[6.0, 4.0, 0.0]])
    Mx = np.vstack([np.eye(3)[:2], -np.eye(3)[:2]])
    Mu, o = np.zeros((4, 1)), np.array([1.0, 1.0, 1.0, 1.0])
    ts = rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o, fixed={2: 1.0})
    assert ts.fixed == {2: 1.0} and ts.check["chebyshev_radius"] > 1e-3
    worst = _box_invariant_slice(ts, box_vertices(F, G, H, Ex, Eu, Kf), Mx - Mu @ Kf, o, 2)
    print(f"{ts.A.shape[0]} facets, {ts.iterations} iterations, worst {worst:.3g}")
    assert worst <= 1e-7
    with pytest.raises(TerminalSetError, match="cannot be a fixed parameter"):
        rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o, fixed={1: 0.5})
    with pytest.raises(TerminalSetError, match="max_rows"):
        rpi_polytope(F, G, H, Ex, Eu, Kf, Mx, Mu, o, fixed={2: 1.0}, max_rows=4)


def _box_invariant_slice(ts, vertices, Cx, c, j: int) -> float:
    """``_box_invariant`` on the slice x_j = 1 (its vertices from the rows in the other
    coordinates)."""
    keep = np.delete(np.arange(ts.A.shape[1]), j)
    A2, b2 = ts.A[:, keep], ts.b - ts.A[:, j]
    worst = -np.inf
    for x2 in _vertices(A2, b2):
        x = np.insert(x2, j, 1.0)
        for Av in vertices:
            worst = max(worst, float(np.max(ts.A @ (Av @ x) - ts.b)))
        worst = max(worst, float(np.max(Cx @ x - c)))
    return worst


# seed 2623: its first draw constrains every state (the test then failed as vacuous); the
# next draw of the fixed sequence is a proper subset
@pytest.mark.parametrize("seed", [621, 623, 2623])
def test_constrained_states_are_those_that_reach_a_constrained_state(seed):
    """``constrained_states``: the states of the rows' Mx columns and every state that moves
    one of them through F or H Ex, over any number of steps; computed here from the powers of
    the nonnegative influence matrix |F| + |H| |Ex| (x_j reaches x_i in k steps iff entry (i, j)
    of its k-th power is positive). Every draw of the fixed sequence seed, (seed, 1), ... is
    checked until one constrains a proper subset (states in and out both matter)."""
    from types import SimpleNamespace

    n, q = 6, 2
    for i in range(20):
        sub = seed if i == 0 else (seed, i)
        rng = np.random.default_rng(sub)
        F = rng.standard_normal((n, n)) * (rng.uniform(size=(n, n)) < 0.25)
        H = rng.standard_normal((n, q)) * (rng.uniform(size=(n, q)) < 0.4)
        Ex = rng.standard_normal((q, n)) * (rng.uniform(size=(q, n)) < 0.3)
        Mx = np.zeros((2, n))
        Mx[0, rng.integers(n)] = 1.0
        Mx[1, rng.integers(n)] = -1.0
        design = SimpleNamespace(system=SimpleNamespace(F=F, H=H, Ex=Ex), Mx=Mx)
        A = ((np.abs(F) + np.abs(H) @ np.abs(Ex)) > 0).astype(float)
        reach = np.eye(n)
        acc = np.eye(n)
        for _ in range(n):
            acc = (acc @ A > 0).astype(float)
            reach = reach + acc
        rows = np.any(Mx != 0, axis=0)
        want = np.flatnonzero(np.any(reach[rows] > 0, axis=0))
        got = constrained_states(design)
        print(f"seed={seed} draw={i} (default_rng({sub})): constrained "
              f"{rows.nonzero()[0].tolist()} -> states {want.tolist()}")
        np.testing.assert_array_equal(got, want)
        if 0 < want.size < n:
            return
    raise AssertionError(f"seed={seed}: no draw of 20 constrains a proper subset")
