"""Safe-handling envelope constraints and the tracking cost of the DAS (paper Sec. IV-A, IV-B).

State x = [vy_ref, r_ref, delta_ref, vy, r, 1] (m/s, rad/s, rad, m/s, rad/s, -), input
u = Fyf / s_F (``force_scale`` s_F [N], default kN). Constraints ``Mx x + Mu u <= o``, six rows:

    +-(vy - b r) <= vx tan(alpha_r_max)       rear slip, alpha_r_max = robust rear peak slip
    +-r          <= r_max                     yaw rate
    +-u          <= Fyf_max / s_F             front force, Fyf_max = |F_bar_f(alpha_f robust peak)|

Yaw-rate limit, both with the robust friction mu_min = mu (1 - s_mu) and g [m/s^2]:
``"sustainable"`` (default) r_max = mu_min g / vx (steady-state turning at the friction limit);
``"paper"`` r_max = (ab + max(a,b)^2)/(min(a,b)(a+b)) mu_min g / vx (the paper's formula, with the
missing g restored: about 1.31 mu g / vx for Table II, i.e. above what the tires can sustain).

The front force bound deviates from the paper's mu Fz_f: the Fiala peak is ~0.82 mu Fz, and the
input is commanded through F_bar_f^{-1}, which is only defined up to the robust front peak.

Rows are normalized by their bound at the design speed (``o = 1`` there), so every row is O(1);
:meth:`EnvelopeConstraints.o_at` gives the normalized bounds at another speed.

Cost (Table I, weights in SI then converted to the scaled input): per step
``x'Qx + u'Ru`` with ``Q = W_vy e_vy e_vy' + W_r e_r e_r'``, ``e_vy = [1,0,0,-1,0,0]``,
``e_r = [0,1,0,0,-1,0]`` (units s^2/m^2, s^2/rad^2), ``R = W_F s_F^2`` (W_F in 1/N^2), plus a
penalty ``W_dF s_F^2 (u_k - u_{k-1})^2`` on the change of the force command per step (W_dF in
1/N^2): with Table I's W_F = 1e-10 the input is nearly free and the command chatters otherwise.
All weights are divided by ``cost_scale`` (default W_r) so the largest is 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcmpc_fmu.uncertain_tire import TireEnvelope
from gcmpc_fmu.vehicle import VehicleParams

R_MAX_FORMS = ("sustainable", "paper")
ROW_NAMES = ("alpha_r+", "alpha_r-", "r+", "r-", "Fyf+", "Fyf-")


def yaw_rate_limit(p: VehicleParams, vx: float, mu: float, form: str = "sustainable") -> float:
    """Yaw-rate bound r_max [rad/s] at speed vx [m/s] with friction ``mu`` (see module doc)."""
    if form not in R_MAX_FORMS:
        raise ValueError(f"r_max form must be one of {R_MAX_FORMS}, got {form!r}")
    if not (math.isfinite(vx) and vx > 0.0):
        raise ValueError(f"vx must be > 0 m/s, got {vx!r}")
    base = mu * p.g / vx
    if form == "paper":
        a, b = p.a, p.b
        base *= (a * b + max(a, b) ** 2) / (min(a, b) * (a + b))
    return float(base)


@dataclass(frozen=True)
class EnvelopeBounds:
    """Envelope bounds at one speed: rear slip [rad], yaw rate [rad/s], front force [N]."""

    alpha_r_max: float
    r_max: float
    Fyf_max: float
    r_max_form: str


@dataclass(frozen=True)
class EnvelopeConstraints:
    """Normalized constraint rows ``Mx x + Mu u <= o`` (order :data:`ROW_NAMES`, then the two
    slip-window rows ``tan(a_lo) <= (vy - b r)/vx <= tan(a_hi)`` when ``window`` = (a_lo, a_hi)
    [rad] is set)."""

    Mx: NDArray[np.float64]
    Mu: NDArray[np.float64]
    row_scale: NDArray[np.float64]  # the raw bound of each row at the design speed
    alpha_r_max: float
    mu_min: float
    Fyf_max: float
    force_scale: float
    r_max_form: str
    params: VehicleParams
    window: tuple[float, float] | None = None

    def bounds(self, vx: float) -> EnvelopeBounds:
        """Physical bounds at speed vx [m/s]."""
        return EnvelopeBounds(self.alpha_r_max, yaw_rate_limit(self.params, vx, self.mu_min,
                                                               self.r_max_form),
                              self.Fyf_max, self.r_max_form)

    def raw_o(self, vx: float, dv: float = 0.0) -> NDArray[np.float64]:
        """Unnormalized bounds (m/s, rad/s, input units) valid at every speed of
        [vx - dv, vx + dv] [m/s] (dv = 0: at vx): each row's bound is its smallest over that
        interval, the slip rows' (v tan(alpha_r_max)) at the low end, the yaw rows' (mu g / v)
        at the high end."""
        if not dv > 0.0:
            v_lo = v_hi = vx
        else:
            v_lo, v_hi = max(vx - dv, 0.5 * vx), vx + dv
        # the fields of bounds(v_hi), without building its record (a per-step call)
        r_max = yaw_rate_limit(self.params, v_hi, self.mu_min, self.r_max_form)
        s = v_lo * math.tan(self.alpha_r_max)
        u = self.Fyf_max / self.force_scale
        o = [s, s, r_max, r_max, u, u]
        if self.window is not None:
            lo, hi = self.window
            th, tl = math.tan(hi), -math.tan(lo)
            o += [(v_lo if th >= 0.0 else v_hi) * th, (v_lo if tl >= 0.0 else v_hi) * tl]
        return np.array(o)

    def o_at(self, vx: float, dv: float = 0.0) -> NDArray[np.float64]:
        """Normalized bounds valid at every speed of [vx - dv, vx + dv] [m/s] (1 at the design
        speed for dv = 0)."""
        return self.raw_o(vx, dv) / self.row_scale


def envelope_constraints(p: VehicleParams, front: TireEnvelope, rear: TireEnvelope, vx: float,
                         force_scale: float = 1000.0, r_max_form: str = "sustainable",
                         window: tuple[float, float] | None = None) -> EnvelopeConstraints:
    """Constraint rows at design speed vx [m/s] from the robust peaks of the envelopes.

    The robust friction ``mu_min`` is the low end of the rear box (rear.box.mu). ``window``
    (a_lo, a_hi) [rad] adds the slip-window rows of the sound AFI extension (see
    :func:`gcmpc_fmu.afi.slip_window`). Rows are normalized by
    ``max(|o|, vx tan((a_hi - a_lo)/2))`` at the design speed (a window bound can be <= 0).
    """
    if r_max_form not in R_MAX_FORMS:
        raise ValueError(f"r_max form must be one of {R_MAX_FORMS}, got {r_max_form!r}")
    nr = 6 if window is None else 8
    if window is not None and not (-math.pi / 4 < window[0] < window[1] < math.pi / 4):
        raise ValueError(f"slip window must be an interval inside +-45 deg, got {window!r}")
    Mx = np.zeros((nr, 6))
    Mu = np.zeros((nr, 1))
    if window is not None:
        Mx[6, 3], Mx[6, 4] = 1.0, -p.b
        Mx[7, 3], Mx[7, 4] = -1.0, p.b
    Mx[0, 3], Mx[0, 4] = 1.0, -p.b
    Mx[1, 3], Mx[1, 4] = -1.0, p.b
    Mx[2, 4], Mx[3, 4] = 1.0, -1.0
    Mu[4, 0], Mu[5, 0] = 1.0, -1.0
    Fyf_max = float(abs(front.F_bar(front.alpha_peak_robust)))
    mu_min = p.mu * (1.0 - rear.box.mu)
    c = EnvelopeConstraints(Mx, Mu, np.ones(nr), rear.alpha_peak_robust, mu_min, Fyf_max,
                            float(force_scale), r_max_form, p, window)
    scale = np.abs(c.raw_o(vx))
    if window is not None:
        scale[6:] = np.maximum(scale[6:], vx * math.tan(0.5 * (window[1] - window[0])))
    return EnvelopeConstraints(Mx / scale[:, None], Mu / scale[:, None], scale,
                               rear.alpha_peak_robust, mu_min, Fyf_max, float(force_scale),
                               r_max_form, p, window)


@dataclass(frozen=True)
class CostWeights:
    """Table I weights in SI: W_vy [s^2/m^2], W_r [s^2/rad^2], W_F and W_dF [1/N^2]."""

    W_vy: float = 1.0
    W_r: float = 1.0e6
    W_F: float = 1.0e-10
    W_dF: float = 0.1

    def __post_init__(self) -> None:
        for name in ("W_vy", "W_r", "W_F", "W_dF"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"CostWeights.{name} must be finite and >= 0, got {v!r}")
        if self.W_F <= 0.0:
            raise ValueError("CostWeights.W_F must be > 0 (R must be positive definite)")


@dataclass(frozen=True)
class ScaledCost:
    """Q (6x6), R (1x1), du weight (1x1), in scaled units and divided by ``cost_scale``."""

    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    du_weight: NDArray[np.float64]
    cost_scale: float


def tracking_cost(w: CostWeights = CostWeights(), force_scale: float = 1000.0) -> ScaledCost:
    """The tracking cost of the module docstring in scaled, normalized units."""
    e_vy = np.array([1.0, 0, 0, -1.0, 0, 0])
    e_r = np.array([0, 1.0, 0, 0, -1.0, 0])
    scale = max(w.W_vy, w.W_r, w.W_F * force_scale**2, w.W_dF * force_scale**2)
    Q = (w.W_vy * np.outer(e_vy, e_vy) + w.W_r * np.outer(e_r, e_r)) / scale
    R = np.array([[w.W_F * force_scale**2 / scale]])
    dW = np.array([[w.W_dF * force_scale**2 / scale]])
    return ScaledCost(Q, R, dW, float(scale))
