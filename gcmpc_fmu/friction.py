"""Online friction estimation: a recursive set-membership estimator on the axle forces.

Frames and units: ISO 8855 body axes, SI (m/s, rad/s, m/s^2, rad, N); the slip and force signs
of :mod:`gcmpc_fmu.tire` (``F_y = -C alpha`` at small slip).

Measured axle forces. From the lateral acceleration ay and the yaw acceleration (the backward
difference of the yaw rate over the step h, ``rdot = (r_k - r_{k-1})/h``) of the single-track
body (``m ay = Fyf cos(delta) + Fyr``, ``Iz rdot = a Fyf cos(delta) - b Fyr``):

    Fyf cos(delta) = (b m ay + Iz rdot) / L,     Fyr = (a m ay - Iz rdot) / L,   L = a + b

as means over the step [t_{k-1}, t_k]: ``rdot`` is the step's mean yaw acceleration exactly;
ay is the step's mean ``(vy_k - vy_{k-1})/h + (vx r)_mid`` (``ay_from_vy``, default; exact in
dvy/dt) or the mean of the ay samples at the step's ends. The samples miss the step's force when
the command changes at t_{k-1} and no actuator smooths it (the forces jump at t_{k-1}, a sample
at t_{k-1} still has the old command); the vy difference does not. The slips are those of the
controller's model at the middle of the step, ``alpha_f = atan((vy + a r)/vx) - delta``,
``alpha_r = atan((vy - b r)/vx)``, with ``delta`` the road-wheel angle in force over the step:
the angle passed at t_k when the command is held over the step (``held_delta``; default: the
vehicle has no actuator, ``VehicleParams.actuator_enabled``), else the mean of the angles at
t_{k-1} and t_k (a continuous, lagging angle). The bench passes the plant's ``delta`` output,
the adaptive controller its own previous command.

Consistent friction. With the controller's tire model (Fiala, :func:`gcmpc_fmu.tire.fiala_force`)
and its uncertainty box for the other parameters (C, R_mu over their half-widths of
:class:`gcmpc_fmu.uncertain_tire.UncertaintyBox`), a friction coefficient mu of an axle is
consistent with a measurement when some (C, R_mu) of the box gives a force within
``e = e_abs + e_rel |F_meas|`` of the measured one. At a fixed slip |F| does not decrease with mu,
so the consistent set is an interval; it is evaluated on a grid of mu (``n_grid`` points over
``[mu_lo_prior, mu_hi_prior]``), the force bounds over C (``n_C`` points) and the two ends of R_mu:
by binary searches on the grid in scalar floats (:meth:`FrictionEstimator.consistent`, the
force bounds at one mu at a time), which give the same intervals as the whole grid evaluated
as arrays (:meth:`FrictionEstimator.consistent_grid`, the reference).

Recursion (per axle). The bound [lo, hi] is widened by ``drift`` [1/s] x h on both sides (the
friction may change slowly), then intersected with the step's consistent interval. An empty
intersection means the friction changed faster than ``drift`` (a wet patch): the bound is reset
to the step's consistent interval (counted in ``resets``). Below ``vx_min`` or with a non-finite
input the step is skipped. The estimate is the middle of the bound; at small slips only the lower
bound is informative (every larger mu gives the same force), so ``hi`` stays at the prior until
the tire is near its peak. The bound holds (the true mu stays inside) when the measured forces
are within e of a Fiala force of the box at the true mu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

__all__ = ["FrictionBound", "FrictionEstimator"]


def _fiala(x: float, k2: float, k3: float) -> float:
    """The Fiala magnitude |F| = g(x) = x (1 - k2 x + k3 x^2) [N] below sliding, in Horner
    form x (1 + x (k3 x - k2)): the scalar search's one spelling (the grid's array form,
    :meth:`FrictionEstimator.consistent_grid`, does the same operations in the same order)."""
    return x * (1.0 + x * (k3 * x - k2))


@dataclass
class FrictionBound:
    """One axle's friction bound [lo, hi] (absolute mu, -)."""

    lo: float
    hi: float
    resets: int = 0

    @property
    def estimate(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @property
    def width(self) -> float:
        return self.hi - self.lo


@dataclass
class FrictionEstimator:
    """Recursive set-membership friction estimator (module docstring), one bound per axle.

    ``params``: the controller's nominal vehicle; ``box``: its uncertainty box (C and R_mu
    half-widths used); ``h`` [s]: the step; ``prior`` (lo, hi): multiples of ``params.mu``;
    ``e_abs`` [N], ``e_rel`` [-]: the force-measurement error bound; ``drift`` [1/s]: the
    admitted rate of change of mu; ``vx_min`` [m/s]: below it no update; ``held_delta``,
    ``ay_from_vy``: the step's angle and mean lateral acceleration (module docstring)."""

    params: VehicleParams
    box: UncertaintyBox
    h: float
    prior: tuple[float, float] = (0.2, 1.3)
    e_abs: float = 150.0
    e_rel: float = 0.05
    drift: float = 0.2
    vx_min: float = 3.0
    n_grid: int = 111
    n_C: int = 5  # noqa: N815
    held_delta: bool | None = None
    ay_from_vy: bool = True
    front: FrictionBound = field(init=False)
    rear: FrictionBound = field(init=False)

    def __post_init__(self) -> None:
        if not (self.h > 0 and 0 < self.prior[0] < self.prior[1]):
            raise ValueError(f"need h > 0 and 0 < prior lo < hi, got {self.h}, {self.prior}")
        if self.held_delta is None:
            self.held_delta = not self.params.actuator_enabled
        p, b = self.params, self.box
        self._mu = p.mu * np.linspace(self.prior[0], self.prior[1], self.n_grid)
        cs = np.linspace(1.0 - b.C, 1.0 + b.C, self.n_C)
        rs = np.array([1.0 - b.R_mu, 1.0 + b.R_mu])
        # both axles in one grid: columns = (C, R_mu) pairs of the front then of the rear,
        # rows = the grid mu. The Fiala magnitude |F| = g(x) = x (1 - k2 x + k3 x^2) of
        # x = C |tan alpha| up to x = 3 mu Fz, where g = R_mu mu Fz (the sliding force): so
        # |F| = g(min(x, 3 mu Fz)) (gcmpc_fmu.tire.fiala_force, written out for the grid)
        cols_C, cols_R, cols_Fz = [], [], []
        for C, R, Fz in ((p.Cf, p.Rmu_f, p.Fz_f), (p.Cr, p.Rmu_r, p.Fz_r)):
            Cg, Rg = np.meshgrid(C * cs, np.minimum(R * rs, 1.0), indexing="ij")
            cols_C.append(Cg.ravel())
            cols_R.append(Rg.ravel())
            cols_Fz.append(np.full(Cg.size, Fz))
        self._nc = n = cols_C[0].size
        # layout (axle, column, grid mu): the reductions over the columns run along whole rows
        self._C = np.stack(cols_C)[:, :, None]
        R_ = np.stack(cols_R)[:, :, None]
        muFz = np.stack(cols_Fz)[:, :, None] * self._mu[None, None, :]
        self._k2 = (2.0 - R_) / (3.0 * muFz)
        self._k3 = (1.0 - 2.0 * R_ / 3.0) / (3.0 * muFz) ** 2
        self._thr = 3.0 * muFz
        self._x = np.empty_like(muFz)  # work buffers of the per-step evaluation
        self._y = np.empty_like(muFz)
        self._cols = np.empty((2, n, 1))
        self._tan = np.empty((2, 1, 1))
        self._scalar_tables(cs, rs)
        self.reset()

    def _scalar_tables(self, cs: np.ndarray, rs: np.ndarray) -> None:
        """Per axle and grid mu, the Fiala coefficients of the box's two R_mu ends as Python
        floats (the same float operations as the grid's), for :meth:`consistent`."""
        p = self.params
        mu = [float(v) for v in self._mu]
        self._mu_list = mu
        self._axles = []
        for C, R, Fz in ((p.Cf, p.Rmu_f, p.Fz_f), (p.Cr, p.Rmu_r, p.Fz_r)):
            Cs = [float(v) for v in C * cs]  # ascending
            ends = []
            for Rv in (float(min(R * rs[-1], 1.0)), float(min(R * rs[0], 1.0))):  # hi, lo
                k2, k3, thr, peak = [], [], [], []
                for m in mu:
                    muFz = Fz * m
                    k2.append((2.0 - Rv) / (3.0 * muFz))
                    k3.append((1.0 - 2.0 * Rv / 3.0) / (3.0 * muFz) ** 2)
                    thr.append(3.0 * muFz)
                    # |F| = g(x) increases up to x = 3 mu Fz / (3 - 2 R_mu), then falls to the
                    # sliding force at x = 3 mu Fz (g' = (1 - s)(1 - (3 - 2 R_mu) s), s = x/thr)
                    peak.append(3.0 * muFz / (3.0 - 2.0 * Rv))
                ends.append((k2, k3, thr, peak))
            self._axles.append((Cs, ends[0], ends[1]))

    def reset(self) -> None:
        lo, hi = float(self._mu[0]), float(self._mu[-1])
        self.front, self.rear = FrictionBound(lo, hi), FrictionBound(lo, hi)
        self._prev: tuple[float, float, float, float, float] | None = None

    def consistent(self, alpha_f: float, F_f: float, alpha_r: float, F_r: float
                   ) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """The intervals of grid mu consistent with the front force ``F_f`` [N] at slip
        ``alpha_f`` [rad] and the rear force ``F_r`` at ``alpha_r`` (None: no grid mu is).

        The same intervals as :meth:`consistent_grid` (the whole grid; ``tests/test_friction.py``
        checks they agree), by binary searches on the grid that evaluate the box's force
        bounds at one mu at a time, in scalar floats: |F| increases with R_mu at fixed x and mu
        (dg/dR_mu = x^2 w (1 - 2 x w / 3) > 0, w = 1 / (3 mu Fz), x w <= 1; the sliding force
        R_mu mu Fz too), so the largest |F| of the box is at the upper R_mu end and the smallest
        at the lower one; over C, g(min(C |tan alpha|, 3 mu Fz)) rises to its peak and then
        falls, so its smallest value is at an end of the C grid and, while the largest C is
        before the peak, both extremes are at the ends (else the largest is searched over the
        C grid)."""
        mu = self._mu_list
        n = len(mu)
        out: list[tuple[float, float] | None] = []
        for (Cs, hi_t, lo_t), alpha, F in zip(self._axles, (alpha_f, alpha_r), (F_f, F_r),
                                              strict=True):
            t = abs(math.tan(alpha))
            Fm = -math.copysign(1.0, alpha) * F  # in the direction of the model's -sgn(alpha)
            e = self.e_abs + self.e_rel * abs(F)
            # first grid index whose largest |F| reaches Fm - e (hi_F increases with mu)
            v = Fm - e
            k2, k3, thr, peak = hi_t
            c_top = Cs[-1] * t
            lo, hi = 0, n
            while lo < hi:
                i = (lo + hi) // 2
                th = thr[i]
                if c_top <= peak[i]:
                    x = c_top if c_top < th else th
                    y = _fiala(x, k2[i], k3[i])
                else:
                    y = -math.inf
                    for C in Cs:
                        x = C * t
                        yc = _fiala(x if x < th else th, k2[i], k3[i])
                        if yc > y:
                            y = yc
                if y < v:
                    lo = i + 1
                else:
                    hi = i
            first = lo
            # last grid index whose smallest |F| is at most Fm + e (lo_F increases with mu)
            v = Fm + e
            k2, k3, thr, peak = lo_t
            c_bot = Cs[0] * t
            lo, hi = 0, n
            while lo < hi:
                i = (lo + hi) // 2
                th = thr[i]
                x = c_bot if c_bot < th else th
                y = _fiala(x, k2[i], k3[i])
                if c_top > peak[i]:  # past the peak: the largest C may give the smallest |F|
                    x = c_top if c_top < th else th
                    yc = _fiala(x, k2[i], k3[i])
                    if yc < y:
                        y = yc
                if y <= v:
                    lo = i + 1
                else:
                    hi = i
            last = lo - 1
            out.append((mu[first], mu[last]) if first <= last else None)
        return out[0], out[1]

    def consistent_grid(self, alpha_f: float, F_f: float, alpha_r: float, F_r: float
                        ) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """:meth:`consistent` on the whole grid (every mu, every (C, R_mu) column of the box,
        as arrays): the definition, kept as the reference of the faster scalar search."""
        tn = self._tan
        tn[0], tn[1] = abs(math.tan(alpha_f)), abs(math.tan(alpha_r))
        x, y = self._x, self._y
        np.minimum(np.multiply(self._C, tn, out=self._cols), self._thr, out=x)
        np.multiply(self._k3, x, out=y)  # |F| = x (1 + x (k3 x - k2)) (Horner)
        y -= self._k2
        y *= x
        y += 1.0
        y *= x
        hi_F, lo_F = y.max(axis=1), y.min(axis=1)  # (axle, grid): max / min |F| over the box
        # |F| of every (C, R_mu) increases strictly with mu, so hi_F and lo_F do: the mu with
        # hi_F >= Fm - e are a suffix of the grid, those with lo_F <= Fm + e a prefix
        out = []
        for i, (alpha, F) in enumerate(((alpha_f, F_f), (alpha_r, F_r))):
            Fm = -math.copysign(1.0, alpha) * F  # in the direction of the model's -sgn(alpha)
            e = self.e_abs + self.e_rel * abs(F)
            first = int(np.searchsorted(hi_F[i], Fm - e))
            last = int(np.searchsorted(lo_F[i], Fm + e, side="right")) - 1
            out.append((float(self._mu[first]), float(self._mu[last])) if first <= last
                       else None)
        return out[0], out[1]

    def update(self, vx: float, vy: float, r: float, ay: float, delta: float) -> None:
        """One step with the measurement at t_k (m/s, m/s, rad/s, m/s^2) and the road-wheel
        angle at t_k [rad] (with ``held_delta``: the angle held over [t_{k-1}, t_k))."""
        cur = (vx, vy, r, ay, delta)
        prev, self._prev = self._prev, cur
        if prev is None or not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(r)
                                and math.isfinite(ay) and math.isfinite(delta)) \
                or min(vx, prev[0]) < self.vx_min:
            return
        p = self.params
        L = p.a + p.b
        vx0, vy0, r0, ay0, d0 = prev
        vxm, vym, rm = 0.5 * (vx + vx0), 0.5 * (vy + vy0), 0.5 * (r + r0)
        # the angle at t_k is the one held over the step (no actuator), else the midpoint
        d = delta if self.held_delta else 0.5 * (delta + d0)
        if self.ay_from_vy:  # the step's mean ay: d vy / dt exactly, v r at the midpoint
            aym = (vy - vy0) / self.h + 0.5 * (vx * r + vx0 * r0)
        else:
            aym = 0.5 * (ay + ay0)
        rdot = (r - r0) / self.h
        Fyf = (p.b * p.m * aym + p.Iz * rdot) / L / max(math.cos(d), 1e-3)
        Fyr = (p.a * p.m * aym - p.Iz * rdot) / L
        a_f = math.atan((vym + p.a * rm) / vxm) - d
        a_r = math.atan((vym - p.b * rm) / vxm)
        grow = self.drift * self.h
        for bound, c in zip((self.front, self.rear), self.consistent(a_f, Fyf, a_r, Fyr),
                            strict=True):
            if c is None:  # no friction in the prior explains the force: keep the bound
                continue
            lo = max(bound.lo - grow, float(self._mu[0]), c[0])
            hi = min(bound.hi + grow, float(self._mu[-1]), c[1])
            if lo > hi:  # the friction changed faster than the drift: restart from this step
                bound.lo, bound.hi = c
                bound.resets += 1
            else:
                bound.lo, bound.hi = lo, hi

    @property
    def estimate(self) -> float:
        """The road's friction estimate: the middle of the tighter of the two axle bounds."""
        b = min((self.front, self.rear), key=lambda x: x.width)
        return b.estimate

    @property
    def bound(self) -> tuple[float, float]:
        """(lo, hi) of the road friction: the intersection of the axle bounds when they
        overlap, else their hull."""
        lo, hi = max(self.front.lo, self.rear.lo), min(self.front.hi, self.rear.hi)
        if lo > hi:
            lo, hi = min(self.front.lo, self.rear.lo), max(self.front.hi, self.rear.hi)
        return lo, hi


def summarize_estimates(t: list[float], estimate: list[float], lo: list[float],
                        hi: list[float], true_f: list[float], true_r: list[float],
                        tol: float = 0.1) -> dict[str, float | int | None]:
    """Figures of a run's friction estimates (per step: time [s], estimate, road bound (lo,
    hi), the true front and rear mu): ``max_abs_error`` / ``rms_error`` of the estimate
    against the mean true mu over the steps after convergence (None: never converged),
    ``inside_fraction`` of the steps whose road bound holds both true values,
    ``convergence_time_s`` the first time from which the error stays within ``tol`` for the
    rest of the run (None: never), ``final_bound``."""
    if not t:
        return {"steps": 0}
    truth = 0.5 * (np.asarray(true_f) + np.asarray(true_r))
    err = np.asarray(estimate) - truth
    lo_a, hi_a = np.asarray(lo), np.asarray(hi)
    inside = ((lo_a <= np.minimum(true_f, true_r) + 1e-9)
              & (np.maximum(true_f, true_r) <= hi_a + 1e-9))
    bad = np.flatnonzero(np.abs(err) > tol)
    k0 = 0 if bad.size == 0 else int(bad[-1]) + 1
    conv = float(t[k0]) if k0 < len(t) else None
    after = err[k0:]
    return {"steps": len(t), "tolerance": tol,
            "max_abs_error": float(np.max(np.abs(after))) if after.size else None,
            "rms_error": float(np.sqrt(np.mean(after ** 2))) if after.size else None,
            "max_abs_error_all": float(np.max(np.abs(err))),
            "inside_fraction": float(np.mean(inside)), "convergence_time_s": conv,
            "final_bound": [float(lo_a[-1]), float(hi_a[-1])],
            "final_estimate": float(estimate[-1]), "final_true": float(truth[-1])}
