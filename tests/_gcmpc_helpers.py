"""Shared fixtures of the gcmpc tests: random uncertain systems and true-plant simulation."""

from __future__ import annotations

import numpy as np

from gcmpc_fmu.gcmpc import UncertainSystem


def controllable_pair(rng: np.random.Generator, n: int, m: int,
                      spread: float) -> tuple[np.ndarray, np.ndarray]:
    """F = I + spread N(0, 1) (n x n) and G = N(0, 1) (n x m), drawn from ``rng`` again until
    (F, G) is controllable (the Kalman matrix has rank n)."""
    while True:
        F = np.eye(n) + spread * rng.standard_normal((n, n))
        G = rng.standard_normal((n, m))
        C = np.hstack([np.linalg.matrix_power(F, i) @ G for i in range(n)])
        if np.linalg.matrix_rank(C) == n:
            return F, G


def random_problem(seed: int, n: int, m: int, q: int = 2, h: float = 0.03, xmax: float = 2.0,
                   umax: float = 1.0):
    """A controllable random system with box constraints |x_i| <= xmax, |u_j| <= umax."""
    rng = np.random.default_rng(seed)
    F, G = controllable_pair(rng, n, m, 0.15)
    H = h * rng.standard_normal((n, q))
    Ex = 0.5 * rng.standard_normal((q, n))
    Eu = 0.2 * rng.standard_normal((q, m))
    sysm = UncertainSystem(F, G, H, Ex, Eu)
    Mx = np.vstack([np.eye(n), -np.eye(n), np.zeros((2 * m, n))])
    Mu = np.vstack([np.zeros((2 * n, m)), np.eye(m), -np.eye(m)])
    o = np.r_[np.full(2 * n, xmax), np.full(2 * m, umax)]
    return sysm, np.eye(n), 0.5 * np.eye(m), Mx, Mu, o, rng


def draw_D(kind: str, q: int, rng: np.random.Generator, y: np.ndarray | None = None,
           h: np.ndarray | None = None) -> np.ndarray:
    """A D with ||D||_2 <= 1: "random", "vertex" (diagonal +-1) or "adversarial" (h y'/|h||y|)."""
    if kind == "random":
        D = rng.standard_normal((q, q))
        return D / max(1.0, np.linalg.norm(D, 2)) * rng.uniform(0.5, 1.0)
    if kind == "vertex":
        return np.diag(rng.choice([-1.0, 1.0], size=q))
    assert y is not None and h is not None
    ny, nh = np.linalg.norm(y), np.linalg.norm(h)
    if ny == 0 or nh == 0:
        return np.zeros((q, q))
    return np.outer(h, y) / (nh * ny)


def adversarial_D(sysm, Mx, o, x, u, rng) -> np.ndarray:
    """The rank-one D that maximizes the next step's tightest state row (relative to o)."""
    y = sysm.Ex @ x + sysm.Eu @ u
    xn = sysm.F @ x + sysm.G @ u
    best, best_val = np.zeros((sysm.q, sysm.q)), -np.inf
    for i in range(Mx.shape[0]):
        if not np.any(Mx[i]):
            continue
        hvec = sysm.H.T @ Mx[i]
        D = draw_D("adversarial", sysm.q, rng, y, hvec)
        val = Mx[i] @ (xn + sysm.H @ D @ y) - o[i]
        if val > best_val:
            best, best_val = D, val
    return best


def step_true(sysm, x, u, D):
    return (sysm.F + sysm.H @ D @ sysm.Ex) @ x + (sysm.G + sysm.H @ D @ sysm.Eu) @ u


def nominal_rollout(d, x0: np.ndarray, v: np.ndarray):
    """Nominal z_k (N+1, n), u_k (N, m) and y_k = Ex z_k + Eu u_k (N, q) of a design's policy
    u_k = -K_k z_k + v_k (v stacked, (N m,)), simulated step by step."""
    s = d.system
    m = s.m
    z, u, y = [x0.copy()], [], []
    for k in range(d.N):
        uk = -d.K[k] @ z[k] + v[k * m:(k + 1) * m]
        u.append(uk)
        y.append(s.Ex @ z[k] + s.Eu @ uk)
        z.append(s.F @ z[k] + s.G @ uk)
    return np.array(z), np.array(u), np.array(y)


def error_impulses(d, j: int, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e (N+1, n, cols), u - u_nominal (N, m, cols)) of the true policy
    u_k = -K_k z_k + v_k - Kt_k (x_k - z_k) when only step j's disturbance acts, through B (H
    or W), one column per unit input: simulated, x and z stepped separately."""
    s = d.system
    n, m, N = s.n, s.m, d.N
    e = np.zeros((N + 1, n, B.shape[1]))
    du = np.zeros((N, m, B.shape[1]))
    v = np.zeros((N, m))
    for c in range(B.shape[1]):
        x, z = np.zeros(n), np.zeros(n)
        for k in range(N):
            u = -d.K[k] @ z + v[k] - d.Kt[k] @ (x - z)
            du[k, :, c] = u - (-d.K[k] @ z + v[k])
            x = s.F @ x + s.G @ u + (B[:, c] if k == j else 0.0)
            z = (s.F - s.G @ d.K[k]) @ z + s.G @ v[k]
            e[k + 1, :, c] = x - z
    return e, du
