"""Fit the smallest uncertainty set of the controller's model that contains every recorded
one-step prediction error.

The set is the box B = (C, mu, R_mu) of :class:`gcmpc_fmu.uncertain_tire.UncertaintyBox` (both
axles, relative half-widths) and, where a box cannot cover the plant, additive axle-force
channels (w_r, w_f) [N] along the rear and front force directions h_r, h_f of the model (the
norm-bounded form with a constant bound: channel rows on the constant state 1).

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
3. **Additive channels.** For the transitions the box leaves out, the residual beyond it per
   channel (:meth:`testbench.calibrate.model.Errors.excess`); w_r, w_f are its maxima [N]. The
   box with them contains every training transition (by construction). The controller has no
   such channel yet: they say by how much the box alone falls short, and where.

Only transitions in the controller's operating range are fitted: vx at or above the
controller's pass-through speed, rear slip within the robust rear peak and front slip within the
monotone branch of the scenario box's design (the envelope rows keep the plant there; a larger
box has a smaller range, so the filter is conservative).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.uncertain_tire import UncertaintyBox, axle_envelopes
from testbench.calibrate.model import Errors, decompose, one_step_models, ratios
from testbench.calibrate.record import Transitions

RESOLUTION = 0.01  # resolution of the half-widths [-]
BOUNDS = {"C": (0.0, 0.5), "mu": (0.0, 0.3), "R_mu": (0.0, 0.24)}  # admissible half-widths
ORDER = ("mu", "R_mu", "C")


def controller_vx_min() -> float:
    """The GCMPC's pass-through speed [m/s] (its settings' default)."""
    return float(DasSettings().vx_min)


def operating_range(spec: DesignSpec, tr: Transitions) -> np.ndarray:
    """Mask of the transitions in the controller's operating range (module docstring)."""
    p = spec.params
    front, rear = axle_envelopes(p, spec.box)
    a_r = np.arctan((tr.vy - p.b * tr.r) / tr.vx)
    a_f = np.arctan((tr.vy + p.a * tr.r) / tr.vx) - tr.delta
    return ((tr.vx >= controller_vx_min()) & (np.abs(a_r) <= rear.alpha_peak_robust)
            & (np.abs(a_f) <= front.alpha_inv_max))


@dataclass
class Evaluation:
    box: UncertaintyBox
    errors: Errors
    coverage: float  # fraction of the transitions inside the box's set
    w_r: float  # N, additive rear-force bound needed beyond the box
    w_f: float  # N, additive front-force bound needed beyond the box

    @property
    def additive(self) -> tuple[float, float]:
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
    """Steps 1-3 of the module docstring: (the fitted set, q_max). ``progress()`` after each
    evaluation of a box."""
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


def coverage(spec: DesignSpec, box: UncertaintyBox, additive: tuple[float, float],
             tr: Transitions) -> dict[str, float | int]:
    """The bench's check (:func:`testbench.model_validity.prediction_ratio`) of the set on
    transitions ``tr``: with the box alone and with the additive channels."""
    out: dict[str, float | int] = {"transitions": len(tr)}
    for tag, add in (("box", (0.0, 0.0)), ("box_and_additive", additive)):
        rat = ratios(one_step_models(spec, box, tr, add), tr)
        inside = rat <= 1.0 + 1e-6
        fin = rat[np.isfinite(rat)]
        out[f"{tag}_inside"] = int(inside.sum())
        out[f"{tag}_fraction"] = float(inside.mean()) if len(tr) else math.nan
        out[f"{tag}_max_ratio"] = float(fin.max()) if fin.size else 0.0
        out[f"{tag}_unexplained"] = int((~np.isfinite(rat)).sum())
    return out
