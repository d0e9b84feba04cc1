"""The rate-aware terminal set (``GCMPCSettings.terminal_du_max``, issue #11 item 3).

A hard first-input rate bound |u_0 - u_prev| <= du_max breaks the shifted-candidate argument of
a set that is invariant under the terminal law only: the shifted plan's first input may move
more than du_max from the input just applied. With ``terminal_du_max`` the set lives in
(x, u_prev) and also keeps the law's own rate, its rows bind (x_N, u_{N-1}), and the plan's
true inputs of steps 1..N-1 keep the rate with margins. Tested here: the hard, rate-limited
closed loop stays feasible with it and becomes infeasible without it (same initial states, same
disturbance rule); the set's a-posteriori check holds and fails on a perturbed set; the
rows hold at the solution with their margins; mismatched sets are refused by name. Every case
prints its seed.
"""

from __future__ import annotations

import numpy as np
import pytest
from _adversary import uncertain_problem
from _gcmpc_helpers import error_impulses
from test_gcmpc_terminal_rows import _system
from test_terminal_feasibility import _disturbance, _problem

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError, GCMPCSettings
from gcmpc_fmu.gcmpc.terminal import (
    TerminalSetBudgetExceeded,
    TerminalSetEmpty,
    affine_rows,
    design_terminal_set,
    mapped_rows,
    rate_augmented,
    rate_extra_rows,
    terminal_rows,
    verify_invariance,
)

DU = 0.2  # rate bound of the double integrator's input (|u| <= 0.5)


def _rate_loop(mpc: GCMPC, mode: str, seed: int, runs: int, steps: int, du: float):
    """(runs started feasible, runs that became infeasible later, steps): hard rate bound
    |u_0 - u_prev| <= du every solve, u_prev the input applied before (the first drawn)."""
    s = mpc.design.system
    Mx, o = mpc.design.Mx, mpc.design.o
    rng = np.random.default_rng(seed)
    started = infeasible = nsteps = 0
    for _ in range(runs):
        x = rng.uniform(-1, 1, s.n) * (np.array([1.0, 2.0]) if s.n == 2 else 1.0)
        up = np.array([rng.uniform(-0.5, 0.5)])
        if mpc.solve(x, u_prev=up, du_max=du).status != "optimal":
            continue
        started += 1
        for _ in range(steps):
            sol = mpc.solve(x, u_prev=up, du_max=du)
            if sol.status != "optimal":
                assert sol.status == "infeasible", sol.info
                infeasible += 1
                break
            assert np.all(np.abs(sol.u - up) <= du + 1e-7)
            assert np.all(Mx @ x + mpc.design.Mu @ sol.u <= o + 1e-7)
            D = _disturbance(mode, mpc, sol, x, Mx, o, rng)
            assert np.linalg.norm(D, 2) <= 1 + 1e-9
            x = (s.F + s.H @ D @ s.Ex) @ x + (s.G + s.H @ D @ s.Eu) @ sol.u
            up = sol.u.copy()
            nsteps += 1
    return started, infeasible, nsteps


def test_rate_aware_set_keeps_the_rate_limited_hard_loop_feasible():
    """Double integrator, 20 % uncertainty, N = 3, hard rows and a hard rate bound 0.2 on
    |u_0 - u_prev|: with the set of terminal="invariant" alone some runs that start feasible
    end infeasible; with terminal_du_max = 0.2 none does (random, rank-one and multi-step
    adversarial D)."""
    sysm, Q, R, Mx, Mu, o = _problem("double integrator q=1, 20 %")
    seed = 7
    plain = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o, terminal="invariant")
    rate = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o, terminal="invariant",
                 terminal_du_max=DU)
    ts = rate.terminal_set
    assert ts is not None and ts.rate is not None and ts.A.shape[1] == 3
    assert ts.check["invariance_max"] <= 1e-9 and ts.check["inside_constraints_max"] <= 1e-9
    base = _rate_loop(plain, "rank-one", seed, runs=60, steps=20, du=DU)
    print(f"terminal=invariant, du_max={DU}, D=rank-one seed={seed}: (started, infeasible, "
          f"steps) {base}")
    assert base[1] >= 1  # the test can fail: without the rate rows the loop does break
    for mode in ("random", "rank-one", "multi-step"):
        got = _rate_loop(rate, mode, seed, runs=60, steps=20, du=DU)
        print(f"terminal_du_max={DU}, D={mode} seed={seed}: (started, infeasible, steps) {got}")
        assert got[0] >= 5 and got[2] >= 100
        assert got[1] == 0


# [LPs] the pre-set budget of the drawn systems' rate-aware sets: seed 101's takes 448; seeds
# 1101 and 2101 are not found within it (they went past the former 60 s CPU limit, at 20000
# LPs they are still growing; so are 3101, 4101, 5101 at 2000) and are refused by name
RATE_TEST_LPS = 1000


@pytest.mark.parametrize("seed", [101, 1101, 2101])
def test_rate_aware_set_check_holds_and_fails_when_perturbed(seed):
    """The a-posteriori figures of the rate-aware set (every facet x every mapped row, by LP,
    in (x, u_prev)) are at round-off; any facet moved out, or a dropped one, fails them (the
    set is maximal); the
    set keeps the law's rate (every point: |-Kf x - p| <= du_max). A draw whose set is empty
    or not found within the LP budget is refused by name (TerminalSetEmpty /
    TerminalSetBudgetExceeded), the same way twice."""
    print(f"seed={seed}")
    sysm, Q, R, Mx, Mu, o, _ = uncertain_problem(seed, 3, 1, 2, 0.10)
    base = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o)
    try:
        ts = design_terminal_set(base.design, "block", du_max=0.3, max_lps=RATE_TEST_LPS)
    except (TerminalSetEmpty, TerminalSetBudgetExceeded) as err:
        print(f"seed={seed}: refused: {type(err).__name__}: {err}")
        with pytest.raises(type(err)) as again:  # deterministic: the same refusal
            design_terminal_set(base.design, "block", du_max=0.3, max_lps=RATE_TEST_LPS)
        assert str(again.value) == str(err)
        if isinstance(err, TerminalSetBudgetExceeded):
            assert f"max_lps={RATE_TEST_LPS}" in str(err)
        return
    mpc = GCMPC.from_design(base.design, terminal="invariant", terminal_du_max=0.3,
                            terminal_set=ts)
    d, ts = mpc.design, mpc.terminal_set
    s = d.system
    Fa, Ga, Ha, Exa, Eua, Kfa, Mxa, Mua, oa, _ = rate_augmented(
        s.F, s.G, s.H, s.Ex, s.Eu, ts.Kf, d.Mx, d.Mu, d.o, ts.rate)
    mapped = mapped_rows(Fa, Ga, Ha, Exa, Eua, Kfa, "block")
    Cx, c = Mxa - Mua @ Kfa, oa
    ok = verify_invariance(ts.A, ts.b, mapped, Cx, c)
    print(f"seed={seed}: {ts.A.shape[0]} facets, check {ok}")
    assert ok["invariance_max"] <= 1e-9 and ok["inside_constraints_max"] <= 1e-9
    # the rate rows are inside: the law's input moves at most du_max from p on the set
    rng = np.random.default_rng(seed)
    pts = 0
    for _ in range(3000):
        xi = rng.uniform(-1, 1, 4)
        if ts.contains(xi):
            pts += 1
            assert abs(-ts.Kf[0] @ xi[:3] - xi[3]) <= ts.rate[0] + 1e-9
    assert pts >= 10
    worst = []
    for i in range(ts.A.shape[0]):  # each facet moved out by 5 % of the set's size: the
        b = ts.b.copy()  # larger set leaves the constraints or is no longer invariant
        b[i] += 0.05 * ok["chebyshev_radius"]
        chk = verify_invariance(ts.A, b, mapped, Cx, c)
        worst.append(max(chk["invariance_max"], chk["inside_constraints_max"]))
    assert min(worst) > 1e-6, min(worst)
    drop = verify_invariance(ts.A[1:], ts.b[1:], mapped, Cx, c)
    assert drop["invariance_max"] > 1e-6 or drop["inside_constraints_max"] > 1e-6


def test_rate_rows_are_the_true_trajectory_rows():
    """affine_rows reproduces terminal_rows for the single term x_N, and the rate rows' nominal
    part is the plan's nominal input change (predicted u_k - u_{k-1})."""
    sysm, Q, R, Mx, Mu, o = _problem("double integrator q=1, 20 %")
    mpc = GCMPC(sysm, Q, R, horizon=4, Mx=Mx, Mu=Mu, o=o, terminal="invariant",
                terminal_du_max=DU)
    d, ts = mpc.design, mpc.terminal_set
    T = np.random.default_rng(3).standard_normal((5, 2))
    a, b = terminal_rows(d, T, np.ones(5)), affine_rows(d, [("x", d.N, T)], np.ones(5))
    for f in ("nom_x", "nom_v", "coef", "const"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=1e-12)
    x0 = np.array([0.3, -0.4])
    sol = mpc.solve(x0, u_prev=np.array([0.0]), du_max=DU)
    assert sol.status == "optimal"
    cd = mpc.cd
    nd, nt = cd.n_design_rows, ts.A.shape[0]
    rate_rows = slice(nd + nt, cd.nrows)
    up = sol.u_pred[:, 0]
    nominal = cd.nom_x[rate_rows] @ x0 + cd.nom_v[rate_rows] @ sol.v.reshape(-1)
    expect = np.array([sg * (up[k] - up[k - 1]) for k in range(1, d.N) for sg in (1, -1)])
    np.testing.assert_allclose(nominal, expect, atol=1e-9)
    # with their margins they hold at the solution
    assert np.all(nominal + cd.coef_rows[rate_rows] @ sol.phi <= DU + 1e-6)


@pytest.mark.parametrize(("seed", "zero", "additive"), [(601, "", 0.05), (603, "Eu", 0.03)])
def test_affine_rows_u_terms_equal_the_simulatederror_impulses(seed, zero, additive):
    """The margins of rows with input terms: the mixed rows of a rate-aware set on
    (x_N, u_{N-1}) and the rate rows u_k - u_{k-1}, k = 1..N-1 (``rate_extra_rows``): gamma[i, j]
    = || row i of the simulated response to unit H w_j || (the input's error part -Kt_k e_k,
    zero for j >= k), coef = gamma @ Cphi; the additive constant the same for W plus
    gamma @ Cphi @ w_const. error_gain=0.5, so Kt != K."""
    print(f"seed={seed} zero={zero} additive={additive}")
    sysm, Q, R, Mx, Mu, o, rng = _system(seed, zero, additive)
    N = 4
    d = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, error_gain=0.5).design
    n, m = sysm.n, sysm.m
    assert not np.allclose(d.Kt[1:], d.K[1:])
    md = d.margins
    Tx, Tu = rng.standard_normal((3, n)), rng.standard_normal((3, m))
    t = rng.uniform(0.5, 1.5, 3)
    mixed = affine_rows(d, [("x", N, Tx), ("u", N - 1, Tu)], t)
    du_max = 0.3
    rate = rate_extra_rows(d, du_max)
    np.testing.assert_allclose(rate.o, du_max)
    signs = [(k, sg) for k in range(1, N) for sg in (1.0, -1.0)]
    assert rate.coef.shape[0] == len(signs) * m
    hs = [error_impulses(d, j, sysm.H) for j in range(N)]

    def mixed_resp(e, du):
        return Tx @ e[N] + Tu @ du[N - 1]

    def rate_resp(e, du):
        return np.vstack([sg * (du[k] - du[k - 1]) for k, sg in signs])

    for resp, rows in ((mixed_resp, mixed), (rate_resp, rate)):
        gam = np.stack([np.linalg.norm(resp(*hs[j]), axis=1) for j in range(N)], axis=1)
        assert np.all(gam[:, -1] == 0) if resp is rate_resp else np.all(gam[:, -1] > 0)
        assert np.all(gam[:, 0] > 0)  # w_0 moves every later input and x_N
        np.testing.assert_allclose(rows.coef, gam @ md.Cphi, rtol=1e-9, atol=1e-12)
        want = np.zeros(rows.coef.shape[0])
        if additive:
            want += sum(np.linalg.norm(resp(*error_impulses(d, j, sysm.W)), axis=1)
                        for j in range(N))
            if md.w_const is not None:
                want += gam @ (md.Cphi @ md.w_const)
            assert np.all(want > 0)
        np.testing.assert_allclose(rows.const, want, rtol=1e-9, atol=1e-12)


def test_rate_aware_errors_by_name():
    sysm, Q, R, Mx, Mu, o = _problem("double integrator q=1, 20 %")
    with pytest.raises(GCMPCError, match="needs a terminal set"):
        GCMPCSettings(terminal_du_max=0.1)
    with pytest.raises(GCMPCError, match="terminal_du_max must be finite"):
        GCMPCSettings(terminal="invariant", terminal_du_max=-1.0)
    mpc = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o)
    plain = design_terminal_set(mpc.design, "block")
    with pytest.raises(GCMPCError, match="needs a set with that rate bound"):
        GCMPC.from_design(mpc.design, terminal="invariant", terminal_du_max=DU,
                          terminal_set=plain)
    with pytest.raises(TerminalSetEmpty):  # no rate: the law cannot move the input at all
        design_terminal_set(mpc.design, "block", du_max=0.0)
