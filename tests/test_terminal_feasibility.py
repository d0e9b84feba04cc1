"""The terminal set in the online problem (issue #11 item 3): ``terminal="invariant"``.

Hard constraints (soft=False), receding horizon on the true system from initial states whose
first problem is feasible: with the terminal constraint no later problem becomes infeasible
under random, rank-one adversarial and multi-step adversarial D (``_adversary``); without it the
same loop does become infeasible (so the test can fail). Every case prints its seed.
"""

from __future__ import annotations

import numpy as np
import pytest
from _adversary import Horizon, uncertain_problem, worst_case
from _gcmpc_helpers import adversarial_D, draw_D

from gcmpc_fmu.gcmpc import GCMPC, GCMPCError, GCMPCSettings, UncertainSystem
from gcmpc_fmu.gcmpc.terminal import TerminalSetEmpty, design_terminal_set


def _double_integrator(h: float, q: int, w: float = 0.0):
    """x = (position, speed), Ts = 0.5; |p| <= 1, |v| <= 2, |u| <= 0.5; a lazy cost (small Q),
    so that a short horizon without a terminal set steers toward states it cannot brake from.
    q = 1: one channel (the box and the full block coincide); q = 2: a diagonal channel per
    state."""
    F = np.array([[1.0, 0.5], [0.0, 1.0]])
    G = np.array([[0.125], [0.5]])
    if q == 1:
        H, Ex, Eu = h * np.array([[0.5], [1.0]]), np.array([[0.0, 1.0]]), np.array([[0.5]])
    else:
        H, Ex, Eu = h * np.eye(2), np.eye(2), np.array([[0.0], [0.5]])
    Mx = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1], [0, 0], [0, 0]])
    Mu = np.array([[0.0], [0], [0], [0], [1], [-1]])
    o = np.array([1.0, 1.0, 2.0, 2.0, 0.5, 0.5])
    W = w * np.eye(2) if w else None
    return (UncertainSystem(F, G, H, Ex, Eu, W=W), np.diag([1e-2, 1e-3]), np.array([[1.0]]),
            Mx, Mu, o)


def _problem(name: str):
    if name == "double integrator q=1, 20 %":
        return _double_integrator(0.2, 1)
    if name == "double integrator q=1, 20 %, additive 0.02":
        return _double_integrator(0.2, 1, 0.02)
    if name == "double integrator q=2, 5 %":
        return _double_integrator(0.05, 2)
    assert name == "random 101 (3 states, q=2, 10 % of ||F||)"
    sysm, Q, R, Mx, Mu, o, _ = uncertain_problem(101, 3, 1, 2, 0.10)
    return sysm, Q, R, Mx, Mu, o


def _disturbance(mode: str, mpc: GCMPC, sol, x, Mx, o, rng) -> np.ndarray:
    s = mpc.design.system
    if mode == "random":
        return draw_D("random", s.q, rng)
    if mode == "diagonal":  # the box: independent |delta_i| <= 1, vertices half the time
        dlt = rng.uniform(-1, 1, s.q)
        return np.diag(np.sign(dlt) if rng.random() < 0.5 else dlt)
    if mode == "rank-one":
        return adversarial_D(s, Mx, o, x, sol.u, rng)
    assert mode == "multi-step"
    # the first D of the sequence that pushes the tightest state row h steps ahead furthest
    hz = Horizon.of(mpc, sol)
    h = min(3, mpc.design.N)
    state = ~np.any(mpc.design.Mu != 0, axis=1)
    i = int(np.argmax(Mx[state] @ sol.x_pred[h] - o[state]))
    c = Mx[state][i]

    def g(e):
        return float(c @ e[h])

    def ge(e):
        out = np.zeros_like(e)
        out[h] = c
        return out

    _, dirs = worst_case(hz, g, ge, rng, steps=h, vertex_max=16, iters=10, starts=1)
    y = s.Ex @ x + s.Eu @ sol.u
    ny2 = float(y @ y)
    return np.zeros((s.q, s.q)) if ny2 == 0 else np.outer(np.sqrt(ny2) * dirs[0], y) / ny2


def _closed_loop(mpc: GCMPC, mode: str, seed: int, runs: int, steps: int):
    """(runs started feasible, runs that became infeasible later, steps) from uniform states."""
    s = mpc.design.system
    Mx, o = mpc.design.Mx, mpc.design.o
    rng = np.random.default_rng(seed)
    started = infeasible = nsteps = 0
    scale = np.array([1.0] * s.n) if s.n != 2 else np.array([1.0, 2.0])
    for _ in range(runs):
        x = rng.uniform(-1, 1, s.n) * scale
        if mpc.solve(x).status != "optimal":
            continue
        started += 1
        for _ in range(steps):
            sol = mpc.solve(x)
            if sol.status != "optimal":
                assert sol.status == "infeasible", sol.info
                infeasible += 1
                break
            assert np.all(Mx @ x + mpc.design.Mu @ sol.u <= o + 1e-7)  # the applied step
            D = _disturbance(mode, mpc, sol, x, Mx, o, rng)
            assert np.linalg.norm(D, 2) <= 1 + 1e-9
            x = (s.F + s.H @ D @ s.Ex) @ x + (s.G + s.H @ D @ s.Eu) @ sol.u
            if s.W.size:  # the additive channel: d on the unit sphere (its worst size)
                dd = rng.standard_normal(s.W.shape[1])
                x = x + s.W @ (dd / np.linalg.norm(dd))
            nsteps += 1
    return started, infeasible, nsteps


CASES = [
    ("double integrator q=1, 20 %", 3, "invariant", ("random", "rank-one", "multi-step")),
    ("random 101 (3 states, q=2, 10 % of ||F||)", 6, "invariant", ("random", "rank-one")),
    ("double integrator q=2, 5 %", 3, "invariant-box", ("diagonal",)),
    ("double integrator q=1, 20 %, additive 0.02", 3, "invariant", ("rank-one",)),
]


@pytest.mark.parametrize(("name", "N", "terminal", "modes"), CASES)
def test_invariant_terminal_keeps_the_hard_closed_loop_feasible(name, N, terminal, modes):
    """From every initial state whose first problem is feasible, no later problem of the
    hard-constrained closed loop is infeasible, whatever the admissible D (for
    "invariant-box": the diagonal D the set is invariant for)."""
    sysm, Q, R, Mx, Mu, o = _problem(name)
    mpc = GCMPC(sysm, Q, R, horizon=N, Mx=Mx, Mu=Mu, o=o, soft=False, terminal=terminal)
    ts = mpc.terminal_set
    assert ts is not None and ts.check["invariance_max"] <= 1e-7
    for mode in modes:
        seed = 7
        started, infeasible, steps = _closed_loop(mpc, mode, seed, runs=25, steps=15)
        print(f"{name} N={N} terminal={terminal} D={mode} seed={seed}: {started} runs, "
              f"{steps} steps, {infeasible} infeasible, {ts.A.shape[0]} facets")
        assert started >= 5 and steps >= 60
        assert infeasible == 0


def test_without_the_terminal_set_the_same_loop_becomes_infeasible():
    """The case of the first test with terminal="none": some runs that start feasible end
    infeasible (the short horizon steers toward states it cannot brake from); with the
    terminal set, from the same initial states and the same disturbance rule, none does."""
    sysm, Q, R, Mx, Mu, o = _problem("double integrator q=1, 20 %")
    counts = {}
    for terminal in ("none", "invariant"):
        mpc = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o, terminal=terminal)
        counts[terminal] = _closed_loop(mpc, "rank-one", 11, runs=20, steps=15)
        print(f"terminal={terminal} seed=11: (started, infeasible, steps) {counts[terminal]}")
    assert counts["none"][1] >= 1
    assert counts["invariant"][1] == 0 and counts["invariant"][0] >= 5


def test_terminal_rows_hold_at_the_solution_with_their_margins():
    """The terminal rows are in the problem: at every optimal solution the nominal z_N plus the
    margin formula (with the solution's true phi) is inside the set."""
    sysm, Q, R, Mx, Mu, o = _problem("random 101 (3 states, q=2, 10 % of ||F||)")
    mpc = GCMPC(sysm, Q, R, horizon=6, Mx=Mx, Mu=Mu, o=o, terminal="invariant")
    ts, cd = mpc.terminal_set, mpc.cd
    nd = cd.n_design_rows
    assert cd.nrows - nd == ts.A.shape[0]
    assert mpc.design.N - 1 in cd.t_steps  # w_{N-1} moves x_N: its bound is a variable
    rng = np.random.default_rng(5)
    active = 0
    for _ in range(20):
        x0 = rng.uniform(-1, 1, 3)
        sol = mpc.solve(x0)
        if sol.status != "optimal":
            continue
        zN = sol.x_pred[-1]
        margin = cd.coef_rows[nd:] @ sol.phi
        val = ts.A @ zN + margin - ts.b
        assert np.all(val <= 1e-6), val.max()
        active += int(val.max() > -1e-4)
    print(f"solutions with an active terminal row: {active}")
    assert active >= 1


def test_terminal_errors_by_name():
    sysm, Q, R, Mx, Mu, o = _problem("double integrator q=1, 20 %")
    with pytest.raises(GCMPCError, match="terminal must be one of"):
        GCMPCSettings(terminal="yes")
    o_bad = o.copy()
    o_bad[0] = o_bad[1] = -0.5  # p <= -0.5 and -p <= -0.5: no state keeps both
    with pytest.raises(TerminalSetEmpty):
        GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o_bad, terminal="invariant")
    mpc = GCMPC(sysm, Q, R, horizon=3, Mx=Mx, Mu=Mu, o=o)
    box = design_terminal_set(mpc.design, "box")
    with pytest.raises(GCMPCError, match="'block'"):
        GCMPC.from_design(mpc.design, terminal="invariant", terminal_set=box)
    same = GCMPC.from_design(mpc.design, terminal="invariant-box", terminal_set=box)
    assert same.terminal_set is box
