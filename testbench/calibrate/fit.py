"""Fit the smallest uncertainty set of the controller's model that contains every recorded
one-step prediction error.

The set is the box B = (C, mu, R_mu) of :class:`gcmpc_fmu.uncertain_tire.UncertaintyBox` (both
axles, relative half-widths) and, where a box cannot cover the plant, the box's additive channel
(per-step bounds add_vy [m/s], add_r [rad/s] on the model's rows vy, r).

1. **Coverage a box can reach.** The admissible boxes are those inside :data:`BOUNDS` (and
   with R_mu (1 + s_R) <= 1, else the envelopes do not exist). Coverage grows with the box, so
   the best a box alone can do is the coverage of the largest admissible box, ``q_max`` (the
   fraction of training transitions inside the set).
2. **The box.** The smallest admissible box whose coverage is at least ``q_max - slack``: each
   half-width is shrunk by bisection (to :data:`RESOLUTION`) while the coverage holds, in the
   order mu, R_mu, C (mu first: its lower end sets the robust yaw-rate bound), twice round,
   never below the scenario's box (``floor``): the plant's tire parameters vary over that box
   (the excitation applies it), and the box also sets the robust limits (the lowest mu in it
   gives the robust yaw-rate bound), which one-step errors below the peak slips do not test.
3. **Force excess** (a diagnostic). For the transitions the box leaves out, the residual beyond
   it per axle channel (:meth:`testbench.calibrate.model.Errors.excess`) as held axle forces;
   w_r, w_f [N] are its maxima: where the box falls short, and by how much.
4. **The additive channel** (:func:`fit_additive`): the box's per-step additive bounds on the
   rows vy, r (``UncertaintyBox.add_vy`` [m/s], ``add_r`` [rad/s]; the library's channel
   ``W d``, the bench's check with ``|t_j| <= 1`` per row). A transition is explained when
   some D of the box and some a with |a_vy| <= add_vy, |a_r| <= add_r give its residual,
   ``res = D_r h_r + D_f h_f + a``. The bounds lie on a fixed direction
   ``(add_vy, add_r) = w (|h_f,vy|, |h_f,r|)``, the front-force column of the model (the
   residual the box leaves is an error of the front force: the TwoTrack's steering actuator
   lags the command the model takes as applied), w [N] the equivalent front force; the
   smallest w per transition is an LP (:func:`needed_additive`), the fitted w their maximum
   over the training transitions (times ``1 + ADD_MARGIN``): the smallest bound on that
   direction containing every training transition.

Only transitions in the controller's operating range are fitted: vx at or above the
controller's pass-through speed, rear slip within the robust rear peak and front slip within the
monotone branch of the scenario box's design (the envelope rows keep the plant there; a larger
box has a smaller range, so the filter is conservative).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.uncertain_tire import UncertaintyBox, axle_envelopes
from testbench.calibrate.model import ROWS, Errors, decompose, one_step_models, ratios
from testbench.calibrate.record import Transitions

RESOLUTION = 0.01  # resolution of the half-widths [-]
BOUNDS = {"C": (0.0, 0.5), "mu": (0.0, 0.3), "R_mu": (0.0, 0.24)}  # admissible half-widths
ORDER = ("mu", "R_mu", "C")
ADD_MARGIN = 1e-6  # relative, on the fitted additive bound (the LP's tolerance)


def controller_vx_min() -> float:
    """The GCMPC's pass-through speed [m/s] (its settings' default)."""
    return float(DasSettings().vx_min)


def operating_range(spec: DesignSpec, tr: Transitions) -> np.ndarray:
    """Mask of the transitions in the controller's operating range (module docstring)."""
    p = spec.params
    front, rear = axle_envelopes(p, spec.box)
    a_r = np.arctan((tr.vy - p.b * tr.r) / tr.vx)
    a_f = np.arctan((tr.vy + p.a * tr.r) / tr.vx) - tr.delta_tire
    return ((tr.vx >= controller_vx_min()) & (np.abs(a_r) <= rear.alpha_peak_robust)
            & (np.abs(a_f) <= front.alpha_inv_max))


@dataclass
class Evaluation:
    box: UncertaintyBox
    errors: Errors
    coverage: float  # fraction of the transitions inside the box's set
    w_r: float  # N, rear-force excess beyond the box (max over the transitions)
    w_f: float  # N, front-force excess beyond the box

    @property
    def force_excess(self) -> tuple[float, float]:
        return (self.w_r, self.w_f)


def evaluate(spec: DesignSpec, box: UncertaintyBox, tr: Transitions) -> Evaluation:
    s_F = spec.force_scale
    e = decompose(one_step_models(spec, box, tr), tr)
    ex_r, ex_f = e.excess()
    cov = float(np.mean(e.ratio <= 1.0 + 1e-6)) if len(tr) else 1.0
    return Evaluation(box, e, cov, float(ex_r.max(initial=0.0)) * s_F,
                      float(ex_f.max(initial=0.0)) * s_F)


def admissible(spec: DesignSpec, box: UncertaintyBox) -> list[str]:
    """Why ``box`` is not admissible (empty: it is)."""
    out = [f"{k} = {getattr(box, k):g} outside [{lo:g}, {hi:g}]"
           for k, (lo, hi) in BOUNDS.items() if not lo <= getattr(box, k) <= hi]
    for axle, R in (("front", spec.params.Rmu_f), ("rear", spec.params.Rmu_r)):
        if R * (1.0 + box.R_mu) > 1.0:
            out.append(f"{axle} R_mu {R:g} x (1 + {box.R_mu:g}) = {R * (1 + box.R_mu):g} > 1 "
                       f"(by {R * (1 + box.R_mu) - 1:.3g})")
    return out


def fit(spec: DesignSpec, tr: Transitions, floor: UncertaintyBox, slack: float = 0.005,
        progress: Callable[[], None] | None = None) -> tuple[Evaluation, float]:
    """Steps 1-3 of the module docstring: (the fitted box, no additive channel yet; q_max).
    ``progress()`` after each evaluation of a box."""
    cache: dict[tuple[float, float, float], Evaluation] = {}

    def ev(c: dict[str, float]) -> Evaluation:
        key = (round(c["C"], 6), round(c["mu"], 6), round(c["R_mu"], 6))
        if key not in cache:
            cache[key] = evaluate(spec, UncertaintyBox(C=key[0], mu=key[1], R_mu=key[2]), tr)
            if progress is not None:
                progress()
        return cache[key]

    hi = {k: BOUNDS[k][1] for k in BOUNDS}
    for axle_R in (spec.params.Rmu_f, spec.params.Rmu_r):
        hi["R_mu"] = min(hi["R_mu"], math.floor((1.0 / axle_R - 1.0) / RESOLUTION) * RESOLUTION)
    q_max = ev(hi).coverage
    target = q_max - slack
    cur = dict(hi)
    for _ in range(2):
        for k in ORDER:
            lo_k, hi_k = max(BOUNDS[k][0], getattr(floor, k)), cur[k]
            if ev({**cur, k: lo_k}).coverage >= target:
                cur[k] = lo_k
                continue
            while hi_k - lo_k > RESOLUTION + 1e-9:
                mid = round(0.5 * (lo_k + hi_k) / RESOLUTION) * RESOLUTION
                if mid in (lo_k, hi_k):
                    break
                if ev({**cur, k: mid}).coverage >= target:
                    hi_k = mid
                else:
                    lo_k = mid
            cur[k] = hi_k
    return ev(cur), q_max


def front_direction(spec: DesignSpec, box: UncertaintyBox, tr: Transitions) -> np.ndarray:
    """(|h_f,vy|, |h_f,r|) per newton of front force: the median over ``tr`` of the model's
    front-force column on the rows vy, r (m/s and rad/s per step, per N)."""
    ms = one_step_models(spec, replace(box, add_vy=0.0, add_r=0.0), tr)
    h = np.array([np.abs(m.H[list(ROWS), 2]) for m in ms]) / spec.force_scale
    return np.median(h, axis=0)


def needed_additive(spec: DesignSpec, box: UncertaintyBox, tr: Transitions,
                    direction: np.ndarray) -> np.ndarray:
    """Per transition the smallest w >= 0 with res = D_r h_r + D_f h_f + a,
    |D_r| <= b_r, |D_f| <= b_f (the box's channels), |a_i| <= w direction_i (0 where the box
    alone explains it). An LP in (D_r, D_f, w) per transition outside the box."""
    from scipy.optimize import linprog

    box0 = replace(box, add_vy=0.0, add_r=0.0)
    ms = one_step_models(spec, box0, tr)
    e = decompose(ms, tr)
    out = np.zeros(len(tr))
    for i in np.flatnonzero(e.ratio > 1.0 + 1e-9):
        m = ms[i]
        res = np.array([tr.vy_next[i], tr.r_next[i]]) - (m.F @ m.x + m.G @ m.u)[list(ROWS)]
        H2 = m.H[list(ROWS)][:, [0, 2]]
        # |res - H2 D| <= w dir  as  +-(H2 D) - w dir <= +-res; minimize w
        A = np.vstack([np.hstack([H2, -direction[:, None]]),
                       np.hstack([-H2, -direction[:, None]])])
        b = np.concatenate([res, -res])
        lp = linprog([0.0, 0.0, 1.0], A_ub=A, b_ub=b,
                     bounds=[(-e.b_r[i], e.b_r[i]), (-e.b_f[i], e.b_f[i]), (0.0, None)],
                     method="highs")
        if lp.status != 0:
            raise RuntimeError(f"additive-bound LP failed on transition {i}: {lp.message}")
        out[i] = float(lp.x[2])
    return out


def fit_additive(spec: DesignSpec, box: UncertaintyBox, tr: Transitions
                 ) -> tuple[UncertaintyBox, float, np.ndarray]:
    """Step 4 of the module docstring: (``box`` with add_vy, add_r set, w [N], the direction
    per N)."""
    direction = front_direction(spec, box, tr)
    w = float(needed_additive(spec, box, tr, direction).max(initial=0.0)) * (1.0 + ADD_MARGIN)
    add = w * direction
    return replace(box, add_vy=float(add[0]), add_r=float(add[1])), w, direction


def coverage(spec: DesignSpec, box: UncertaintyBox, tr: Transitions) -> dict[str, float | int]:
    """The bench's check (:func:`testbench.model_validity.prediction_ratio`) of the set on
    transitions ``tr``: with the tire box alone ("box") and with its additive channel
    ("box_and_additive", the box's add_vy, add_r)."""
    out: dict[str, float | int] = {"transitions": len(tr)}
    for tag, b in (("box", replace(box, add_vy=0.0, add_r=0.0)), ("box_and_additive", box)):
        rat = ratios(one_step_models(spec, b, tr), tr)
        inside = rat <= 1.0 + 1e-6
        fin = rat[np.isfinite(rat)]
        out[f"{tag}_inside"] = int(inside.sum())
        out[f"{tag}_fraction"] = float(inside.mean()) if len(tr) else math.nan
        out[f"{tag}_max_ratio"] = float(fin.max()) if fin.size else 0.0
        out[f"{tag}_unexplained"] = int((~np.isfinite(rat)).sum())
    return out
