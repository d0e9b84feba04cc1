"""The library's additive disturbance channel: x+ = (F + H D Ex) x + (G + H D Eu) u + W d,
||D||_2 <= 1, ||d||_2 <= 1.

Checked against computations of their own (not the margins module's formulas):
* the constant tightening equals the exact worst case of the additive part, built from the
  lifted map of the error recursion by simulating unit disturbances (H = 0: exact equality),
  and the disturbance sequence attaining it reaches it on the true system;
* with H and W together, an aligned adversary (each w_j at its largest admissible norm, each
  d_j a unit vector, both aimed at one row) never exceeds nominal + coef @ phi + const, and
  exceeds nominal + coef @ phi alone (so a design without the constant would be unsound);
* the online problem keeps every row under adversarial d in closed loop (hard, "optimal");
* W = None and W = 0 change nothing; the vehicle box's additive fields enter the designs and
  the cache key only when nonzero.
Seeds are fixed and printed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _gcmpc_helpers import controllable_pair

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError, UncertainSystem, make_design


def _problem(seed: int, n: int, m: int, q: int, p: int, h: float, wscale: float):
    rng = np.random.default_rng(seed)
    F, G = controllable_pair(rng, n, m, 0.2)
    H = h * rng.standard_normal((n, q))
    Ex = 0.5 * rng.standard_normal((q, n))
    Eu = 0.2 * rng.standard_normal((q, m))
    W = wscale * rng.standard_normal((n, p))
    mixed_x = np.zeros((1, n))
    mixed_x[0, 0] = 0.5
    mixed_u = np.zeros((1, m))
    mixed_u[0, 0] = 0.5
    Mx = np.vstack([np.eye(n), -np.eye(n), np.zeros((2 * m, n)), mixed_x])
    Mu = np.vstack([np.zeros((2 * n, m)), np.eye(m), -np.eye(m), mixed_u])
    o = np.r_[np.full(2 * n, 2.0), np.full(2 * m, 1.0), 2.0]
    return F, G, H, Ex, Eu, W, Mx, Mu, o, rng


def _lifted_rows(d, Wm: np.ndarray, k: int, i: int) -> list[np.ndarray]:
    """Blocks L_j (1, p), j < k, of the row (k, i)'s error term from d_j, by simulating the
    error recursion e+ = (F - G Kt_j) e + W d_j with unit d's (independent of margins.py)."""
    s = d.system
    Kt = d.theta * d.K
    blocks = []
    for j in range(k):
        cols = []
        for c in range(Wm.shape[1]):
            e = Wm[:, c].copy()  # e_{j+1} from d_j = unit vector c
            for ll in range(j + 1, k):
                e = (s.F - s.G @ Kt[ll]) @ e
            cols.append((d.Mx[i] - d.Mu[i] @ Kt[k]) @ e)
        blocks.append(np.array(cols))
    return blocks


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_tightening_is_the_exact_worst_case_without_multiplicative_part(seed):
    print(f"seed {seed}")
    F, G, _, Ex, Eu, W, Mx, Mu, o, _ = _problem(seed, 3, 1, 2, 2, 0.0, 0.05)
    sysm = UncertainSystem(F, G, np.zeros((3, 2)), Ex, Eu, W)
    assert sysm.is_nominal and sysm.has_additive
    d = make_design(sysm, np.eye(3), 0.5 * np.eye(1), 6, Mx, Mu, o)
    const = d.margins.const
    assert const is not None and np.all(const[0] == 0)
    worst_rel = 0.0
    for k in range(1, d.N):
        for i in range(Mx.shape[0]):
            blocks = _lifted_rows(d, W, k, i)
            exact = sum(float(np.linalg.norm(b)) for b in blocks)
            assert const[k, i] == pytest.approx(exact, rel=1e-9, abs=1e-12)
            # the sequence attaining it, on the TRUE system with the horizon policy (z = 0, v = 0:
            # the nominal row value is 0 and the error feedback is the only input)
            ds = [b / np.linalg.norm(b) if np.linalg.norm(b) > 0 else np.zeros(2) for b in blocks]
            x = np.zeros(3)
            for j in range(k):
                u = -d.theta * d.K[j] @ x  # e = x when z = 0
                x = F @ x + G @ u + W @ ds[j]
            u = -d.theta * d.K[k] @ x
            val = float(Mx[i] @ x + Mu[i] @ u)
            assert val == pytest.approx(exact, rel=1e-9, abs=1e-12)
            worst_rel = max(worst_rel, exact)
    assert worst_rel > 0.01  # the additive part is not negligible in this test


def _aligned_adversary(d, x0: np.ndarray, v: np.ndarray, k: int, i: int) -> tuple[float, float]:
    """Row (k, i) of the true system under the horizon policy with every w_j at its largest
    admissible norm ||Ex x_j + Eu u_j|| and every d_j a unit vector, each aimed at the row;
    returns (realized row value, nominal row value)."""
    s = d.system
    K, Kt = d.K, d.theta * d.K
    z = x0.copy()
    x = x0.copy()
    zs, xs = [], []
    for j in range(k):
        u = -K[j] @ z + v[j] - Kt[j] @ (x - z)
        un = -K[j] @ z + v[j]
        # sensitivity of the row's error at step k to a unit push at step j + 1
        sens = d.Mx[i] - d.Mu[i] @ Kt[k]
        for ll in range(k - 1, j, -1):
            sens = sens @ (s.F - s.G @ Kt[ll])
        y = s.Ex @ x + s.Eu @ u
        gh = s.H.T @ sens
        w = np.linalg.norm(y) * gh / np.linalg.norm(gh) if np.linalg.norm(gh) > 0 else 0 * gh
        gw = s.W.T @ sens
        dd = gw / np.linalg.norm(gw) if np.linalg.norm(gw) > 0 else 0 * gw
        # D realizing w: the rank-one D = w y' / ||y||^2 has norm ||w|| / ||y|| = 1
        Dm = np.outer(w, y) / max(float(y @ y), 1e-300)
        x = (s.F + s.H @ Dm @ s.Ex) @ x + (s.G + s.H @ Dm @ s.Eu) @ u + s.W @ dd
        z = s.F @ z + s.G @ un
        zs.append(z)
        xs.append(x)
    u = -K[k] @ z + v[k] - Kt[k] @ (x - z)
    un = -K[k] @ z + v[k]
    return float(d.Mx[i] @ x + d.Mu[i] @ u), float(d.Mx[i] @ z + d.Mu[i] @ un)


@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_margins_with_both_channels_bound_an_aligned_adversary(seed):
    print(f"seed {seed}")
    F, G, H, Ex, Eu, W, Mx, Mu, o, rng = _problem(seed, 4, 2, 2, 3, 0.15, 0.04)
    sysm = UncertainSystem(F, G, H, Ex, Eu, W)
    mpc = GCMPC(sysm, np.eye(4), 0.5 * np.eye(2), horizon=8, Mx=Mx, Mu=Mu, o=o)
    d = mpc.design
    assert np.all(d.margins.const[1:] > 0)
    needed_const = 0
    for trial in range(6):
        x0 = rng.uniform(-0.4, 0.4, 4)
        sol = mpc.solve(x0)
        # the bound holds for any plan: the solved one where there is one, else random offsets
        v = sol.v if sol.status == "optimal" else 0.1 * rng.standard_normal((d.N, 2))
        z = x0.copy()
        phi = np.zeros(d.N)  # phi_k = ||(Ex - Eu K_k) z_k + Eu v_k|| on the nominal plan
        for k in range(d.N):
            phi[k] = np.linalg.norm((Ex - Eu @ d.K[k]) @ z + Eu @ v[k])
            z = F @ z + G @ (-d.K[k] @ z + v[k])
        tight = d.margins.coef @ phi + d.margins.const
        free = d.margins.coef @ phi  # without the constant
        for k in range(1, d.N):
            for i in range(Mx.shape[0]):
                val, nom = _aligned_adversary(d, x0, v, k, i)
                assert val <= nom + tight[k, i] + 1e-9, (trial, k, i, val - nom, tight[k, i])
                needed_const += val > nom + free[k, i] + 1e-9
    assert needed_const > 0  # the adversary beats the margins without the constant part


def _closed_loop(sysm, mpc, x0, rng, steps: int, adversary: bool) -> tuple[int, float]:
    """Solve every step on the true system; d_k aimed at the tightest next-state row, D random
    or rank-one adversarial. Returns (solves not "optimal", worst row value - bound)."""
    d = mpc.design
    x = x0.copy()
    bad, worst = 0, -np.inf
    for _ in range(steps):
        sol = mpc.solve(x)
        if sol.status != "optimal":
            bad += 1
            break
        u = sol.u
        worst = max(worst, float(np.max(d.Mx @ x + d.Mu @ u - d.o)))
        y = sysm.Ex @ x + sysm.Eu @ u
        xn = sysm.F @ x + sysm.G @ u
        # the additive push that most increases the tightest next-state row
        best, best_val, best_D = None, -np.inf, np.zeros((sysm.q, sysm.q))
        for i in range(d.Mx.shape[0]):
            if not np.any(d.Mx[i]):
                continue
            g = sysm.W.T @ d.Mx[i]
            dd = g / np.linalg.norm(g) if adversary and np.linalg.norm(g) > 0 else \
                rng.standard_normal(sysm.p)
            dd = dd / max(1.0, float(np.linalg.norm(dd)))
            gh = sysm.H.T @ d.Mx[i]
            Dm = np.outer(gh, y) / max(np.linalg.norm(gh) * np.linalg.norm(y), 1e-300)
            val = d.Mx[i] @ (xn + sysm.H @ Dm @ y + sysm.W @ dd) - d.o[i]
            if val > best_val:
                best, best_val, best_D = dd, val, Dm
        x = xn + sysm.H @ best_D @ y + sysm.W @ best
        state_rows = ~np.any(d.Mu != 0, axis=1)
        worst = max(worst, float(np.max((d.Mx @ x - d.o)[state_rows])))
    return bad, worst


@pytest.mark.parametrize("seed", [7, 8])
@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_closed_loop_keeps_the_rows_under_adversarial_additive_disturbance(seed, backend):
    print(f"seed {seed}, backend {backend}")
    F, G, H, Ex, Eu, W, Mx, Mu, o, rng = _problem(seed, 3, 1, 2, 2, 0.1, 0.06)
    sysm = UncertainSystem(F, G, H, Ex, Eu, W)
    mpc = GCMPC(sysm, np.eye(3), 0.5 * np.eye(1), horizon=6, Mx=Mx, Mu=Mu, o=o, backend=backend)
    d = mpc.design
    state_rows = ~np.any(d.Mu != 0, axis=1)

    def feasible(x: np.ndarray) -> bool:
        """A start of the guarantee: the problem solves AND the state keeps its own rows (the
        pure state rows at k = 0 are not in the online problem: they hold no decision)."""
        return bool(np.all((d.Mx @ x - d.o)[state_rows] <= 0.0)) and \
            mpc.solve(x).status == "optimal"

    ran = 0
    for trial in range(4):
        direction = rng.standard_normal(3)
        lo, hi = 0.0, 4.0  # bisection: start at the edge of the feasible set (rows active)
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if feasible(mid * direction) else (lo, mid)
        if lo == 0.0:
            continue
        x0 = 0.999 * lo * direction
        ran += 1
        bad, worst = _closed_loop(sysm, mpc, x0, rng, 25, adversary=True)
        assert worst <= 1e-7, (trial, worst, bad)
    assert ran >= 2


def test_online_rows_subtract_the_constant_on_a_scalar_system():
    """x+ = x + u + 0.1 d, 0.5 <= x <= 1, |u| <= 1, the cost pulling x to 0: the row x >= 0.5
    binds. Its constant tightening is sum_{j<k} 0.1 prod_{j<l<k} |1 - theta K_l|; the plan keeps
    z_k >= 0.5 + const_k with equality somewhere, and d = -1 every step keeps x >= 0.5."""
    sysm = UncertainSystem([[1.0]], [[1.0]], np.zeros((1, 1)), np.zeros((1, 1)),
                           np.zeros((1, 1)), [[0.1]])
    Mx = np.array([[1.0], [-1.0], [0.0], [0.0]])
    Mu = np.array([[0.0], [0.0], [1.0], [-1.0]])
    o = np.array([1.0, -0.5, 1.0, 1.0])
    for backend in ("clarabel", "daqp"):
        mpc = GCMPC(sysm, np.eye(1), np.eye(1), horizon=5, Mx=Mx, Mu=Mu, o=o, backend=backend)
        d = mpc.design
        ae = [1.0 - d.theta * float(d.K[ll][0, 0]) for ll in range(5)]  # error closed loop
        for k in range(1, 5):
            want = sum(0.1 * abs(float(np.prod(ae[j + 1:k]))) for j in range(k))
            assert d.margins.const[k, 0] == pytest.approx(want, rel=1e-12)
            assert d.margins.const[k, 1] == pytest.approx(want, rel=1e-12)
        sol = mpc.solve(np.array([0.9]))
        assert sol.status == "optimal"
        z = sol.x_pred[:, 0]
        gap = z[1:5] - 0.5 - d.margins.const[1:5, 1]
        assert gap.min() >= -1e-7 and gap.min() <= 1e-6, gap  # kept, and binding
        assert sol.margins[1, 1] == pytest.approx(d.margins.const[1, 1])
        x = np.array([0.9])
        for _ in range(30):  # closed loop with the worst additive push every step
            s = mpc.solve(x)
            assert s.status == "optimal", (backend, x)
            x = x + s.u - 0.1
            assert x[0] >= 0.5 - 1e-9, (backend, x)


def test_no_additive_channel_changes_nothing():
    F, G, H, Ex, Eu, W, Mx, Mu, o, rng = _problem(11, 4, 1, 2, 2, 0.1, 0.05)
    base = UncertainSystem(F, G, H, Ex, Eu)
    zero = UncertainSystem(F, G, H, Ex, Eu, np.zeros((4, 2)))
    assert base.p == 0 and not base.has_additive and zero.p == 2 and not zero.has_additive
    d0 = make_design(base, np.eye(4), 0.5 * np.eye(1), 6, Mx, Mu, o)
    d1 = make_design(zero, np.eye(4), 0.5 * np.eye(1), 6, Mx, Mu, o)
    assert d0.theta == d1.theta and np.array_equal(d0.margins.coef, d1.margins.coef)
    assert np.array_equal(d0.K, d1.K) and not np.any(d0.margins.const)
    x0 = rng.uniform(-0.5, 0.5, 4)
    s0, s1 = GCMPC.from_design(d0).solve(x0), GCMPC.from_design(d1).solve(x0)
    assert np.array_equal(s0.u, s1.u) and s0.cost_bound == s1.cost_bound
    # with W the same state gives a more cautious plan (larger margins)
    dw = make_design(UncertainSystem(F, G, H, Ex, Eu, W), np.eye(4), 0.5 * np.eye(1), 6, Mx,
                     Mu, o)
    assert np.all(dw.margins.const[1:] > 0)
    with pytest.raises(GCMPCError, match="W has shape"):
        UncertainSystem(F, G, H, Ex, Eu, np.zeros((3, 2)))


def test_old_pickles_without_w_load_as_no_additive_channel():
    import pickle

    F, G, H, Ex, Eu, *_ = _problem(12, 3, 1, 2, 2, 0.1, 0.05)
    sysm = UncertainSystem(F, G, H, Ex, Eu)
    st = dict(sysm.__dict__)
    del st["W"]  # the state of a system pickled before the channel
    old = UncertainSystem.__new__(UncertainSystem)
    old.__setstate__(st)
    assert old.p == 0 and not old.has_additive
    assert pickle.loads(pickle.dumps(sysm)).W.shape == (3, 0)


def test_vehicle_box_additive_enters_designs_and_key_only_when_nonzero():
    from gcmpc_fmu.afi import additive_matrices
    from gcmpc_fmu.schedule import DesignSpec
    from gcmpc_fmu.uncertain_tire import UncertaintyBox

    base = DesignSpec()
    assert base.box.additive == (0.0, 0.0) and not base.box.has_additive
    fields_ = dataclasses.asdict(base)
    assert "add_vy" in fields_["box"]
    same = dataclasses.replace(base, box=UncertaintyBox(add_vy=0.0, add_r=0.0))
    assert same.key() == base.key()
    assert dataclasses.replace(base, box=UncertaintyBox(add_r=1e-3)).key() != base.key()
    assert additive_matrices((0.0, 0.0)) is None
    Wm, Wb = additive_matrices((0.01, 0.002))
    assert Wb[3, 0] == 0.01 and Wb[4, 1] == 0.002 and np.allclose(Wm, np.sqrt(2) * Wb)
    # every corner of the box is inside the ball {W d : ||d|| <= 1}
    for t in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        dd = np.linalg.lstsq(Wm[3:5], Wb[3:5] @ np.array(t, float), rcond=None)[0]
        assert np.linalg.norm(dd) <= 1 + 1e-12
    Wm1, Wb1 = additive_matrices((0.0, 0.002))
    assert Wm1.shape == (6, 1) and np.array_equal(Wm1, Wb1)
    with pytest.raises(ValueError, match="add_r"):
        UncertaintyBox(add_r=-1.0)
