"""Uncertain Fiala tire: force and local-stiffness envelopes over a parameter box (paper Sec. II-C).

Units SI: slip ``alpha`` [rad], forces [N], stiffness [N/rad]. Sign convention as in
:mod:`gcmpc_fmu.tire` (ISO 8855): ``F_y = -C alpha`` for small slip, so on ``alpha > 0`` the force
is negative. Every envelope is odd (forces) or even (stiffness, deviations) in ``alpha``.

The uncertainty box of one axle (paper eq. 5, Table II) is

    W = {C in [1 - s_C, 1 + s_C] C_n,  R_mu in [1 - s_R, 1 + s_R] R_mu_n,
         mu in [1 - s_mu, 1 + s_mu] mu_n}

with default half-widths s_C = 0.2 (Table II; Section II says 0.3), s_R = s_mu = 0.1.

Envelopes, for each slip on a fine grid (default 0.01 deg over +-20 deg):

    F_sup(alpha) = max_W F(alpha; p),  F_inf(alpha) = min_W F(alpha; p)
    F_bar = (F_sup + F_inf)/2,  dF = (F_sup - F_inf)/2   (so F(alpha; p) = F_bar + g dF, |g| <= 1)
    C_sup(alpha) = max_W C_hat(alpha; p),  C_inf = min_W C_hat,  C_hat = -dF/dalpha (analytic)
    C_bar = (C_sup + C_inf)/2,  dC = (C_sup - C_inf)/2

The sup / inf are taken over a grid of W, not its vertices: at a fixed slip |F| is monotone in
R_mu and mu but unimodal in C (a stiffer tire saturates earlier), so C is gridded (``n_C`` points,
default 41). The local stiffness is linear in R_mu but NOT monotone in mu near saturation
(with y = |f|/(3 mu Fz), -dF/df = (1-y)(1-3y) + 2 R y (1-y) has its minimum at y = (2-R)/(3-2R)),
so mu is gridded too (``n_mu`` points, default 9); R_mu uses its two ends. Between grid points the
values are linearly interpolated (the interpolation error at 0.01 deg is below 0.01 N).

Peak slips: ``alpha_peak = atan(q mu Fz / C)`` with ``q = 1/(1 - 2 R_mu/3)``; the robust peak is
its minimum over W (max C, min mu, min R_mu), the nominal one uses the nominal parameters.

Inverse: ``F_bar^{-1}`` on the monotone branch ``|alpha| <= alpha_inv_max`` (default the robust
peak slip), and the front multiplicative input bound ``e_b = sup dF/|F_bar|`` over that branch
(at alpha -> 0 the ratio tends to dC/C_bar at 0, which is used there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcmpc_fmu.tire import FialaTire, fiala_force, fiala_peak, fiala_stiffness
from gcmpc_fmu.vehicle import VehicleParams


@dataclass(frozen=True)
class UncertaintyBox:
    """Relative half-widths of the tire-parameter box W (dimensionless, each in [0, 1)).

    ``C``: cornering stiffness (Table II: 0.2; Section II: 0.3); ``R_mu``: friction ratio;
    ``mu``: friction coefficient. ``n_C`` / ``n_mu``: grid sizes used for the sup / inf over W.

    ``add_vy`` [m/s] / ``add_r`` [rad/s]: the per-step additive bound of the vehicle's model
    by state row: over one control step (the design's Ts, the bench's 20 ms) the plant's next
    lateral speed / yaw rate may differ from the model's set by up to this much on top of the
    tire box (``|a_vy| <= add_vy``, ``|a_r| <= add_r``; what the box cannot describe: a swapped
    plant's dynamics, the AFI model's structure errors; a calibration file can set them). The
    controller covers that box by the library's additive channel W d, ||d||_2 <= 1
    (:func:`gcmpc_fmu.afi.additive_matrices`). Default 0: no additive channel (designs and
    cache keys as without these fields).
    """

    C: float = 0.2
    R_mu: float = 0.1
    mu: float = 0.1
    n_C: int = 41  # noqa: N815
    n_mu: int = 9
    add_vy: float = 0.0
    add_r: float = 0.0

    def __post_init__(self) -> None:
        for name in ("C", "R_mu", "mu"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(
                    f"UncertaintyBox.{name} must be a finite half-width in [0, 1), got {v!r}")
        for name in ("add_vy", "add_r"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(
                    f"UncertaintyBox.{name} must be a finite additive bound >= 0, got {v!r}")
        if self.n_C < 2 or self.n_mu < 2:
            raise ValueError(
                f"UncertaintyBox grid sizes must be >= 2, got n_C={self.n_C}, n_mu={self.n_mu}")

    @property
    def additive(self) -> tuple[float, float]:
        """(add_vy [m/s], add_r [rad/s]) per control step."""
        return (float(self.add_vy), float(self.add_r))

    @property
    def has_additive(self) -> bool:
        return self.add_vy > 0.0 or self.add_r > 0.0

    def samples(self, tire: FialaTire
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Flattened grid (C, mu, R_mu) over W used for the envelopes (each a 1-D array)."""
        Cs = tire.C * np.linspace(1.0 - self.C, 1.0 + self.C, self.n_C)
        mus = tire.mu * np.linspace(1.0 - self.mu, 1.0 + self.mu, self.n_mu)
        Rs = tire.R_mu * np.array([1.0 - self.R_mu, 1.0 + self.R_mu])
        C, mu, R = np.meshgrid(Cs, mus, Rs, indexing="ij")
        return C.ravel(), mu.ravel(), R.ravel()

    def extreme_low_grip(self, tire: FialaTire) -> FialaTire:
        """The parameters of W with the smallest peak slip (max C, min mu, min R_mu)."""
        return FialaTire(C=tire.C * (1 + self.C), mu=tire.mu * (1 - self.mu),
                         R_mu=tire.R_mu * (1 - self.R_mu), Fz=tire.Fz)


ZERO_BOX = UncertaintyBox(C=0.0, R_mu=0.0, mu=0.0)


class TireEnvelope:
    """Tabulated envelopes of one axle's Fiala tire over an :class:`UncertaintyBox`.

    Build with :func:`build_envelope`. All evaluation methods accept scalars or arrays of slip
    [rad]; slips beyond the table (``|alpha| > alpha_max``) are clamped to its ends.
    """

    def __init__(self, tire: FialaTire, box: UncertaintyBox, alpha: NDArray[np.float64],
                 F_sup: NDArray[np.float64], F_inf: NDArray[np.float64],
                 C_sup: NDArray[np.float64], C_inf: NDArray[np.float64],
                 alpha_inv_max: float | None = None) -> None:
        self.tire = tire
        self.box = box
        self.alpha = alpha
        self.F_sup = F_sup
        self.F_inf = F_inf
        self.C_sup = C_sup
        self.C_inf = C_inf
        self.alpha_peak_nominal = float(fiala_peak(tire.C, tire.mu, tire.R_mu, tire.Fz)[0])
        lo = box.extreme_low_grip(tire)
        self.alpha_peak_robust = float(fiala_peak(lo.C, lo.mu, lo.R_mu, lo.Fz)[0])
        F_bar = 0.5 * (F_sup + F_inf)
        # Monotone branch of F_bar on alpha >= 0: F_bar strictly decreasing (force negative).
        pos = alpha >= 0.0
        a_pos, f_pos = alpha[pos], F_bar[pos]
        inc = np.nonzero(np.diff(f_pos) >= 0.0)[0]
        self.alpha_bar_peak = float(a_pos[inc[0]] if inc.size else a_pos[-1])
        # Default: the robust peak slip, clamped to the tabulated monotone branch (they differ by
        # less than one grid step for a zero-width box).
        a_inv = (min(self.alpha_peak_robust, self.alpha_bar_peak) if alpha_inv_max is None
                 else float(alpha_inv_max))
        if not 0.0 < a_inv <= self.alpha_bar_peak + 1e-12:
            raise ValueError(
                f"alpha_inv_max={a_inv:.5f} rad must be in (0, {self.alpha_bar_peak:.5f}] "
                "(the monotone branch of F_bar)")
        self.alpha_inv_max = a_inv
        sel = pos & (alpha <= a_inv + 1e-12)
        inv_a, inv_f = alpha[sel], -F_bar[sel]  # slip >= 0 and |F_bar|, both increasing
        if inv_a[-1] < a_inv:  # end the table exactly at alpha_inv_max
            inv_a = np.append(inv_a, a_inv)
            inv_f = np.append(inv_f, -np.interp(a_inv, alpha, F_bar))
        self._inv_alpha, self._inv_force = inv_a, inv_f
        self.F_bar_max = float(inv_f[-1])  # |F_bar| at alpha_inv_max [N]
        dF = 0.5 * (F_sup - F_inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(alpha[sel] > 0.0, dF[sel] / np.abs(F_bar[sel]), 0.0)
        i0 = int(np.argmin(np.abs(alpha)))
        C_bar0 = 0.5 * (C_sup[i0] + C_inf[i0])
        ratio0 = 0.5 * (C_sup[i0] - C_inf[i0]) / C_bar0 if C_bar0 > 0 else 0.0
        self.e_b = float(max(np.max(ratio), ratio0))

    # --- envelopes -------------------------------------------------------------------------
    def _interp(self, table: NDArray[np.float64], alpha: ArrayLike) -> NDArray[np.float64]:
        if isinstance(alpha, float):  # the controller's per-step scalar: no array conversion
            return np.interp(alpha, self.alpha, table)
        return np.interp(np.asarray(alpha, dtype=float), self.alpha, table)

    def _F_bar_table(self) -> NDArray[np.float64]:
        """(F_sup + F_inf)/2 on the slip table, computed once (an envelope unpickled from an
        older cache computes it on first use)."""
        t = self.__dict__.get("_F_bar_tab")
        if t is None:
            t = self._F_bar_tab = 0.5 * (self.F_sup + self.F_inf)
        return t

    def F_bar(self, alpha: ArrayLike) -> NDArray[np.float64]:
        """Intermediary force (F_sup + F_inf)/2 [N]."""
        return self._interp(self._F_bar_table(), alpha)

    def dF(self, alpha: ArrayLike) -> NDArray[np.float64]:
        """Force deviation (F_sup - F_inf)/2 [N] (>= 0)."""
        return self._interp(0.5 * (self.F_sup - self.F_inf), alpha)

    def C_bar(self, alpha: ArrayLike) -> NDArray[np.float64]:
        """Intermediary local cornering stiffness (C_sup + C_inf)/2 [N/rad]."""
        return self._interp(0.5 * (self.C_sup + self.C_inf), alpha)

    def dC(self, alpha: ArrayLike) -> NDArray[np.float64]:
        """Local-stiffness deviation (C_sup - C_inf)/2 [N/rad] (>= 0)."""
        return self._interp(0.5 * (self.C_sup - self.C_inf), alpha)

    def sup(self, alpha: ArrayLike) -> NDArray[np.float64]:
        return self._interp(self.F_sup, alpha)

    def inf(self, alpha: ArrayLike) -> NDArray[np.float64]:
        return self._interp(self.F_inf, alpha)

    # --- inverse ---------------------------------------------------------------------------
    def inverse_F_bar(self, F: ArrayLike) -> NDArray[np.float64]:
        """Slip [rad] with F_bar(alpha) = F on the monotone branch; |F| is clipped to F_bar_max."""
        if isinstance(F, float):  # the controller's per-step scalar: no array conversion
            m = float(np.interp(min(abs(F), self.F_bar_max), self._inv_force, self._inv_alpha))
            return np.float64(-m if F > 0 else (m if F < 0 else 0.0))
        F = np.asarray(F, dtype=float)
        mag = np.interp(np.minimum(np.abs(F), self.F_bar_max), self._inv_force, self._inv_alpha)
        return -np.sign(F) * mag


def build_envelope(tire: FialaTire, box: UncertaintyBox = UncertaintyBox(),
                   alpha_max: float = math.radians(20.0), step: float = math.radians(0.01),
                   alpha_inv_max: float | None = None) -> TireEnvelope:
    """Tabulate the envelopes of ``tire`` over ``box`` on ``[-alpha_max, alpha_max]`` [rad]."""
    if not (0.0 < step < alpha_max < math.pi / 2):
        raise ValueError(
            f"need 0 < step < alpha_max < pi/2, got step={step}, alpha_max={alpha_max}")
    if tire.R_mu * (1.0 + box.R_mu) > 1.0:
        raise ValueError(f"R_mu box exceeds 1: R_mu={tire.R_mu} x (1 + {box.R_mu})")
    n = round(alpha_max / step)
    a_pos = np.linspace(0.0, n * step, n + 1)
    C, mu, R = box.samples(tire)
    A = a_pos[None, :]
    F = fiala_force(A, C[:, None], mu[:, None], R[:, None], tire.Fz)
    K = fiala_stiffness(A, C[:, None], mu[:, None], R[:, None], tire.Fz)
    F_sup_p, F_inf_p = F.max(axis=0), F.min(axis=0)
    C_sup_p, C_inf_p = K.max(axis=0), K.min(axis=0)
    alpha = np.concatenate([-a_pos[:0:-1], a_pos])
    # Odd symmetry: F(-a) = -F(a), so sup(-a) = -inf(a); the stiffness is even.
    F_sup = np.concatenate([-F_inf_p[:0:-1], F_sup_p])
    F_inf = np.concatenate([-F_sup_p[:0:-1], F_inf_p])
    C_sup = np.concatenate([C_sup_p[:0:-1], C_sup_p])
    C_inf = np.concatenate([C_inf_p[:0:-1], C_inf_p])
    return TireEnvelope(tire, box, alpha, F_sup, F_inf, C_sup, C_inf, alpha_inv_max)


def axle_tires(params: VehicleParams) -> tuple[FialaTire, FialaTire]:
    """Nominal (front, rear) Fiala tires of a :class:`gcmpc_fmu.vehicle.VehicleParams`."""
    return (FialaTire(C=params.Cf, mu=params.mu, R_mu=params.Rmu_f, Fz=params.Fz_f),
            FialaTire(C=params.Cr, mu=params.mu, R_mu=params.Rmu_r, Fz=params.Fz_r))


def axle_envelopes(params: VehicleParams, box: UncertaintyBox = UncertaintyBox(),
                   **kw: float) -> tuple[TireEnvelope, TireEnvelope]:
    """(front, rear) envelopes of a vehicle's axles over the same relative box."""
    front, rear = axle_tires(params)
    return build_envelope(front, box, **kw), build_envelope(rear, box, **kw)
