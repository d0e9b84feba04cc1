"""A run's robustness score, signal-temporal-logic style: how far inside its envelope it stayed.

For each envelope constraint ``|x(t)| <= L(t)`` the margin signal is

    m(t) = (L(t) - |x(t)|) / L(t)        (= 1 - |x(t)| / L(t), the summary's ratio)

and the constraint's robustness is its minimum over the run, ``rho = min_t m(t)`` (the STL
robustness of ``always |x| <= L`` normalized by the limit). ``rho`` is negative exactly when the
limit is exceeded at some instant, zero when it is touched, and at most 1. The numerator is
computed as a difference (exact in floating point when ``|x|`` and ``L`` are close), so the sign is
exact: a value one ulp above its limit gives a negative margin.

Constraints (the same signals and limits as the summary's ratios, ``testbench.results``), each for
the robust limits (worst case over the uncertainty box) and the true limits (the tire in force):

    yaw_rate     r        against r_max          (rad/s)
    rear_slip    alpha_r  against alpha_r_peak   (rad)
    front_slip   alpha_f  against alpha_f_peak   (rad)
    front_force  Fyf_des  against Fyf_peak_robust (robust), Fyf against Fyf_peak_true (true)  (N)

Regulation criteria enter when the caller passes the run's regulation block:
``regulation["margins"]``, a mapping of criterion name to a normalized margin (>= 0: passes),
becomes ``regulation/<name>``. The FMVSS 126 judging (``testbench.regulation.judge``) produces
the block; the master judges every sine-with-dwell run before it scores it, so campaign and
falsification runs carry the margins too (docs/falsification.md).

``summary["robustness"]`` = ``{"yaw_rate/robust": rho, ..., "min": rho_min, "argmin": name}``
(``min``/``argmin`` over the margins the run has; ``None`` when it has none, e.g. no rows).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

# margin name -> (signal column, limit column); the order is the order of the summary entry
MARGINS: dict[str, tuple[str, str]] = {
    "yaw_rate/robust": ("r", "r_max_robust"),
    "yaw_rate/true": ("r", "r_max_true"),
    "rear_slip/robust": ("alpha_r", "alpha_r_peak_robust"),
    "rear_slip/true": ("alpha_r", "alpha_r_peak_true"),
    "front_slip/robust": ("alpha_f", "alpha_f_peak_robust"),
    "front_slip/true": ("alpha_f", "alpha_f_peak_true"),
    "front_force/robust": ("Fyf_des", "Fyf_peak_robust"),
    "front_force/true": ("Fyf", "Fyf_peak_true"),
}


def margin_signal(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``(L - |x|) / L`` per sample; NaN where the sample or its limit is missing or ``L <= 0``."""
    x, limit = np.asarray(x, dtype=float), np.asarray(limit, dtype=float)
    ok = np.isfinite(x) & np.isfinite(limit) & (limit > 0.0)
    out = np.full(x.shape, math.nan)
    out[ok] = (limit[ok] - np.abs(x[ok])) / limit[ok]
    return out


def min_margin(x: np.ndarray, limit: np.ndarray) -> float:
    """The constraint's robustness ``min_t m(t)`` (NaN when no sample has a limit)."""
    m = margin_signal(x, limit)
    return float(np.nanmin(m)) if np.isfinite(m).any() else math.nan


def regulation_margins(regulation: Any) -> dict[str, float]:
    """``regulation/<name>`` margins from ``summary["regulation"]["margins"]`` (finite numbers)."""
    if not isinstance(regulation, Mapping):
        return {}
    margins = regulation.get("margins")
    if not isinstance(margins, Mapping):
        return {}
    return {f"regulation/{k}": float(v) for k, v in margins.items()
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)}


def robustness(rows: Sequence[Mapping[str, Any]], regulation: Any = None,
               columns: Callable[[str], np.ndarray] | None = None) -> dict[str, Any]:
    """The run's robustness entry from its time-series rows (and regulation margins, if any);
    ``columns(name)``: the rows' column as a float array, when the caller has them
    (:class:`testbench.results.Columns`)."""
    def own(name: str) -> np.ndarray:
        return np.array([float(r.get(name, math.nan)) for r in rows], dtype=float)

    col = columns if columns is not None else own

    out: dict[str, Any] = {}
    if rows:
        for name, (signal, limit) in MARGINS.items():
            out[name] = min_margin(col(signal), col(limit))
    out.update(regulation_margins(regulation))
    return with_min(out)


def with_min(margins: dict[str, Any]) -> dict[str, Any]:
    """``margins`` with ``min`` and ``argmin`` over its finite entries (first name on a tie)."""
    finite = {k: v for k, v in margins.items() if isinstance(v, float) and math.isfinite(v)}
    if not finite:
        return {**margins, "min": None, "argmin": None}
    name = min(finite, key=lambda k: finite[k])
    return {**margins, "min": finite[name], "argmin": name}


def score(summary: Mapping[str, Any]) -> float:
    """A summary's overall robustness (``robustness.min``), NaN when it has none."""
    rob = summary.get("robustness")
    v = rob.get("min") if isinstance(rob, Mapping) else None
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else math.nan
