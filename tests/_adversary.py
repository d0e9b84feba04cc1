"""A multi-step adversary for the guarantees of the GCMPC horizon policy, and random uncertain
systems with a large uncertainty (10-40 % of ||F||).

The horizon policy of one solve is u_k = -K_k z_k + v_k - Kt_k e_k with e_k = x_k - z_k, so on
the true system x+ = F x + G u + H w, ||w_k|| <= ||y_k||, y_k = Ex x_k + Eu u_k:

    e_{k+1} = A_k e_k + H w_k,  A_k = F - G Kt_k,  e_0 = 0
    y_k     = yn_k + B_k e_k,    B_k = Ex - Eu Kt_k,  yn_k = Ex z_k + Eu un_k

Every w_k with ||w_k|| <= ||y_k|| is realized by the admissible D_k = w_k y_k' / ||y_k||^2
(||D_k||_2 = ||w_k|| / ||y_k|| <= 1), so searching the w sequence IS searching the D
sequences, several steps ahead. The adversary writes w_k = ||y_k|| d_k, ||d_k|| <= 1, and
maximizes an objective g(e_0..e_N) by projected gradient ascent (gradient by the adjoint of the
recursion above), from several starts, and over the vertex sequences D_k = diag(+-1) (all of
them for short horizons, a sample otherwise). Every candidate it returns is re-simulated on the
TRUE system (``step_true``) with the D sequence it stands for, independently of the e-form.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from _gcmpc_helpers import controllable_pair

from gcmpc_fmu.gcmpc import UncertainSystem

__all__ = ["Horizon", "row_objective", "uncertain_problem", "worst_case"]


def scaled_channels(rng: np.random.Generator, F: np.ndarray, G: np.ndarray, q: int,
                    ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, Ex, Eu) of q random channels drawn in that order: ||H||_2 = 1,
    ||Ex||_2 = ratio ||F||_2 and ||Eu||_2 = ratio ||G||_2 / 2."""
    n, m = G.shape
    H = rng.standard_normal((n, q))
    H /= np.linalg.norm(H, 2)
    Ex = rng.standard_normal((q, n))
    Ex *= ratio * np.linalg.norm(F, 2) / np.linalg.norm(Ex, 2)
    Eu = rng.standard_normal((q, m))
    Eu *= 0.5 * ratio * np.linalg.norm(G, 2) / np.linalg.norm(Eu, 2)
    return H, Ex, Eu


def uncertain_problem(seed: int | tuple[int, int], n: int, m: int, q: int, ratio: float,
                      xmax: float = 1.0, umax: float = 1.0):
    """A controllable random system whose uncertainty is ``ratio`` of ||F||_2:
    ||H||_2 ||Ex||_2 = ratio ||F||_2 and ||H||_2 ||Eu||_2 = ratio ||G||_2 / 2, with box
    constraints |x_i| <= xmax, |u_j| <= umax and 0.5 (x_1 + u_1) <= xmax.
    Returns (system, Q, R, Mx, Mu, o, rng)."""
    rng = np.random.default_rng(seed)
    F, G = controllable_pair(rng, n, m, 0.2)
    H, Ex, Eu = scaled_channels(rng, F, G, q, ratio)
    sysm = UncertainSystem(F, G, H, Ex, Eu)
    # the boxes, plus one mixed row 0.5 (x_1 + u_1) <= xmax (a row with both parts: the error
    # term (Mx_i - Mu_i Kt_k) e_k is then not that of a pure row)
    mixed_x = np.zeros((1, n))
    mixed_x[0, 0] = 0.5
    mixed_u = np.zeros((1, m))
    mixed_u[0, 0] = 0.5
    Mx = np.vstack([np.eye(n), -np.eye(n), np.zeros((2 * m, n)), mixed_x])
    Mu = np.vstack([np.zeros((2 * n, m)), np.eye(m), -np.eye(m), mixed_u])
    o = np.r_[np.full(2 * n, xmax), np.full(2 * m, umax), xmax]
    return sysm, np.eye(n), 0.5 * np.eye(m), Mx, Mu, o, rng


@dataclass
class Horizon:
    """The horizon policy of one solution: nominal z (N+1, n), un (N, m), gains K, Kt (N, m, n)."""

    sysm: UncertainSystem
    z: np.ndarray
    un: np.ndarray
    K: np.ndarray
    Kt: np.ndarray

    @classmethod
    def of(cls, mpc, sol) -> Horizon:
        d = mpc.design
        return cls(d.system, sol.x_pred, sol.u_pred, d.K, d.Kt)

    @property
    def N(self) -> int:
        return self.un.shape[0]

    def errors(self, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """e (N+1, n) and y (N, q) for w_k = ||y_k|| dirs[k]."""
        s = self.sysm
        e = np.zeros((self.N + 1, s.n))
        y = np.zeros((self.N, s.q))
        for k in range(self.N):
            y[k] = s.Ex @ self.z[k] + s.Eu @ self.un[k] + (s.Ex - s.Eu @ self.Kt[k]) @ e[k]
            e[k + 1] = (s.F - s.G @ self.Kt[k]) @ e[k] + s.H @ (np.linalg.norm(y[k]) * dirs[k])
        return e, y

    def gradient(self, dirs: np.ndarray, ge: np.ndarray) -> np.ndarray:
        """d g / d dirs for an objective with gradient ``ge`` (N+1, n) in e (adjoint sweep)."""
        s = self.sysm
        _e, y = self.errors(dirs)
        gd = np.zeros_like(dirs)
        lam = ge[self.N].copy()
        for k in range(self.N - 1, -1, -1):
            ny = np.linalg.norm(y[k])
            hl = s.H.T @ lam
            gd[k] = ny * hl
            back = (s.F - s.G @ self.Kt[k]).T @ lam
            if ny > 0:
                back += (s.Ex - s.Eu @ self.Kt[k]).T @ (y[k] / ny) * float(dirs[k] @ hl)
            lam = ge[k] + back
        return gd

    def true_run(self, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simulate the TRUE system x+ = (F + H D Ex) x + (G + H D Eu) u under the policy, with
        D_k = w_k y_k'/||y_k||^2 built from the directions; returns x (N+1, n), u (N, m) and the
        norms ||D_k||_2 (N,) (all <= 1 by construction)."""
        s = self.sysm
        x = np.zeros((self.N + 1, s.n))
        u = np.zeros((self.N, s.m))
        nD = np.zeros(self.N)
        x[0] = self.z[0]
        for k in range(self.N):
            u[k] = self.un[k] - self.Kt[k] @ (x[k] - self.z[k])
            yk = s.Ex @ x[k] + s.Eu @ u[k]
            ny2 = float(yk @ yk)
            D = np.zeros((s.q, s.q)) if ny2 == 0 else np.outer(np.linalg.norm(yk) * dirs[k],
                                                              yk) / ny2
            nD[k] = np.linalg.norm(D, 2)
            x[k + 1] = (s.F + s.H @ D @ s.Ex) @ x[k] + (s.G + s.H @ D @ s.Eu) @ u[k]
        return x, u, nD


def row_objective(c: np.ndarray, k: int) -> tuple[Callable[[np.ndarray], float],
                                                  Callable[[np.ndarray], np.ndarray]]:
    """The objective pair (g, ge) of ``worst_case`` for the row c at step k: g(e) = c @ e_k and
    its gradient in e (N+1, n), c at step k and zero elsewhere."""

    def g(e: np.ndarray) -> float:
        return float(c @ e[k])

    def ge(e: np.ndarray) -> np.ndarray:
        out = np.zeros_like(e)
        out[k] = c
        return out

    return g, ge


def _proj(d: np.ndarray) -> np.ndarray:
    nrm = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1.0)
    return d / nrm


def worst_case(hz: Horizon, g: Callable[[np.ndarray], float],
               ge: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator,
               starts: int = 4, iters: int = 60, vertex_max: int = 256,
               steps: int | None = None) -> tuple[float, np.ndarray]:
    """Maximize g(e) over the admissible disturbance sequences; returns (value, directions).

    ``g(e)`` and its gradient ``ge(e)`` take e (N+1, n). ``steps``: only w_0..w_{steps-1} matter
    (the objective looks at e up to e_steps), the rest are zero."""
    N, q = hz.N, hz.sysm.q
    h = N if steps is None else steps
    best_val, best = -np.inf, np.zeros((N, q))

    def val(dirs):
        return g(hz.errors(dirs)[0])

    cands = []
    if h > 0:  # vertex sequences D_k = diag(+-1): w_k = D_k y_k, a direction dependent on y_k
        nvert = 2 ** (q * h)
        signs = (itertools.product((-1.0, 1.0), repeat=q * h) if nvert <= vertex_max else
                 (rng.choice((-1.0, 1.0), size=q * h) for _ in range(vertex_max)))
        for sg in signs:
            sg = np.asarray(sg).reshape(h, q)
            dirs = np.zeros((N, q))
            e = np.zeros(hz.sysm.n)
            s = hz.sysm
            for k in range(h):  # the direction of diag(sg) y_k / ||y_k||
                yk = s.Ex @ hz.z[k] + s.Eu @ hz.un[k] + (s.Ex - s.Eu @ hz.Kt[k]) @ e
                ny = np.linalg.norm(yk)
                dirs[k] = sg[k] * yk / ny if ny > 0 else 0.0
                e = (s.F - s.G @ hz.Kt[k]) @ e + s.H @ (sg[k] * yk)
            v = val(dirs)
            if v > best_val:
                best_val, best = v, dirs
        cands.append(best.copy())
    for _ in range(starts):
        d0 = rng.standard_normal((N, q))
        cands.append(_proj(d0 / np.linalg.norm(d0, axis=1, keepdims=True)))
    for dirs in cands:
        dirs = dirs.copy()
        dirs[h:] = 0.0
        cur = val(dirs)
        step = 1.0
        for _ in range(iters):
            gd = hz.gradient(dirs, ge(hz.errors(dirs)[0]))
            gd[h:] = 0.0
            gn = np.linalg.norm(gd)
            if gn == 0:
                break
            while step > 1e-6:
                trial = _proj(dirs + step * gd / gn)
                tv = val(trial)
                if tv > cur:
                    dirs, cur = trial, tv
                    step = min(2.0 * step, 4.0)
                    break
                step *= 0.5
            else:
                break
        if cur > best_val:
            best_val, best = cur, dirs
    return float(best_val), best


def check_tightest_rows(mpc, sol, Mx: np.ndarray, Mu: np.ndarray, o: np.ndarray,
                        rng: np.random.Generator, tol: float = 1e-7
                        ) -> list[tuple[int, int, float, float, float]]:
    """For the two tightest rows (relative to their bound) of the steps 1, N // 2, N - 1 of one
    solve: the multi-step worst case of the error term (Mx_i - Mu_i Kt_k) e_k (``worst_case``)
    is at most the design's margin coef[k, i, :] @ phi at the solution's phi; the TRUE run under
    that disturbance sequence has ||D_k|| <= 1, realizes nominal + the adversary's error term
    and keeps the row. Asserts all of it; returns (k, i, adversary, margin, nominal) per row."""
    d = mpc.design
    N = d.N
    hz = Horizon.of(mpc, sol)
    margin = np.einsum("kij,j->ki", d.margins.coef, sol.phi)  # formula at the true phi
    nominal = sol.x_pred[:N] @ Mx.T + sol.u_pred @ Mu.T  # (N, nr)
    out = []
    for k in sorted({1, N // 2, N - 1}):
        for i in np.argsort(-(nominal[k] + margin[k] - o))[:2]:
            g, ge = row_objective(Mx[i] - Mu[i] @ d.Kt[k], k)
            adv, dirs = worst_case(hz, g, ge, rng, steps=k, vertex_max=64, iters=40)
            assert adv <= margin[k, i] * (1 + 1e-6) + 1e-9, (k, i, adv, margin[k, i])
            x, u, nD = hz.true_run(dirs)
            assert np.all(nD <= 1 + 1e-9)
            row = Mx[i] @ x[k] + Mu[i] @ u[k]
            # the true run realizes nominal + the adversary's error term
            assert row == pytest.approx(nominal[k, i] + adv, abs=1e-8, rel=1e-8)
            assert row <= o[i] + tol, (k, i, row, o[i])
            out.append((k, int(i), adv, float(margin[k, i]), float(nominal[k, i])))
    return out
