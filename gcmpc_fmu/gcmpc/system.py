"""The uncertain discrete-time linear system of the guaranteed-cost MPC.

    x_{k+1} = (F + H D_k Ex) x_k + (G + H D_k Eu) u_k + W d_k,
    for every D_k with ||D_k||_2 <= 1 and every d_k with ||d_k||_2 <= 1,

D_k and d_k may change at every step. Equivalently x_{k+1} = F x_k + G u_k + H w_k + W d_k with
||w_k||_2 <= ||Ex x_k + Eu u_k||_2 (the norm-bounded multiplicative disturbance) and the additive
disturbance W d_k (W in the state's units per step; none when W is omitted).
Units are the user's; the library only requires consistent ones (see ``docs/gcmpc.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GCMPCError", "UncertainSystem", "as_matrix"]


class GCMPCError(ValueError):
    """Bad input or an infeasible design; the message names the problem."""


def as_matrix(name: str, a: object, shape: tuple[int | None, int | None]) -> np.ndarray:
    """Return ``a`` as a finite 2-D float array of the given shape (``None``: any size)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and shape[1] == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise GCMPCError(f"{name} must be a 2-D matrix, got an array with {arr.ndim} dimension(s)")
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            raise GCMPCError(
                f"{name} has shape {arr.shape}, expected "
                f"({shape[0] if shape[0] is not None else '*'}, "
                f"{shape[1] if shape[1] is not None else '*'})"
            )
    if not np.all(np.isfinite(arr)):
        raise GCMPCError(f"{name} contains NaN or Inf")
    return arr


@dataclass(frozen=True, eq=False)
class UncertainSystem:
    """x+ = (F + H D Ex) x + (G + H D Eu) u + W d with ||D||_2 <= 1, ||d||_2 <= 1.

    Shapes: F (n, n), G (n, m), H (n, q), Ex (q, n), Eu (q, m), W (n, p) (``W=None``: p = 0, no
    additive disturbance). A system without multiplicative uncertainty (``is_nominal``) has
    H = 0 or Ex = Eu = 0; it may still have an additive part (``has_additive``).
    """

    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    Ex: np.ndarray
    Eu: np.ndarray
    W: np.ndarray

    def __init__(self, F: object, G: object, H: object, Ex: object, Eu: object,
                 W: object | None = None) -> None:
        Fm = as_matrix("F", F, (None, None))
        n = Fm.shape[0]
        if Fm.shape[1] != n:
            raise GCMPCError(f"F must be square, got shape {Fm.shape}")
        Gm = as_matrix("G", G, (n, None))
        m = Gm.shape[1]
        Hm = as_matrix("H", H, (n, None))
        q = Hm.shape[1]
        Exm = as_matrix("Ex", Ex, (q, n))
        Eum = as_matrix("Eu", Eu, (q, m))
        Wm = np.zeros((n, 0)) if W is None else as_matrix("W", W, (n, None))
        if m == 0 or n == 0:
            raise GCMPCError("the system needs at least one state and one input")
        for name, val in (("F", Fm), ("G", Gm), ("H", Hm), ("Ex", Exm), ("Eu", Eum),
                          ("W", Wm)):
            object.__setattr__(self, name, val)

    def __setstate__(self, state: dict) -> None:
        # a system pickled before the additive channel existed has no W: none (p = 0)
        state.setdefault("W", np.zeros((np.asarray(state["F"]).shape[0], 0)))
        self.__dict__.update(state)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.F.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.G.shape[1]

    @property
    def q(self) -> int:
        """Number of uncertainty channels (columns of H)."""
        return self.H.shape[1]

    @property
    def p(self) -> int:
        """Number of additive disturbance inputs (columns of W; 0 without W)."""
        return self.W.shape[1]

    @property
    def is_nominal(self) -> bool:
        """True when there is no multiplicative uncertainty (H = 0 or Ex = Eu = 0); the additive
        part W d does not count (see ``has_additive``)."""
        return self.q == 0 or not np.any(self.H) or (not np.any(self.Ex) and not np.any(self.Eu))

    @property
    def has_additive(self) -> bool:
        """True when W has a nonzero entry."""
        return bool(self.W.size) and bool(np.any(self.W))
