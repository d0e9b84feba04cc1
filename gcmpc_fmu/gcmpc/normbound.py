"""Polyhedral upper bounds of the Euclidean norm: rows S with ||y||_2 <= max_i S_i y for all y.

The QP backends replace each disturbance-bound cone ||y_k||_2 <= t_k by the linear rows
S y_k <= t_k. Any S whose rows satisfy the inequality above keeps the QP sound (its t_k is an
upper bound of ||y_k||_2, so its margins and cost bound are those of a larger phi). Two
choices (``GCMPCSettings.qp_norm``):

* "1-norm": the 2^q sign vectors (||y||_2 <= ||y||_1 = max sigma'y); up to sqrt(q) x the norm.
* "polygon": for q = 2 and 3 the directions c of the nonzero vectors of {-1, 0, 1}^q
  (8 for q = 2, 26 for q = 3), normalized, divided by the inradius r of their convex hull:
  for every unit y, max_i c_i'y >= r (the hull contains the ball of radius r, so its support
  function is >= r), hence ||y||_2 <= max_i (c_i / r)'y. Over-estimation at most 1 / r:
  1.082 (q = 2, 1 / cos(pi / 8)) and 1.128 (q = 3), against 1.414 and 1.732 for the 1-norm.
  For q = 1 both are exact (+-1); for q >= 4 "polygon" falls back to the sign vectors.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

__all__ = ["QP_NORMS", "norm_bound_rows", "overestimation"]

QP_NORMS = ("1-norm", "polygon")


@lru_cache(maxsize=16)
def _rows(q: int, kind: str) -> np.ndarray:
    if kind not in QP_NORMS:
        raise ValueError(f"qp_norm must be one of {QP_NORMS}, got {kind!r}")
    if kind == "1-norm" or q == 1 or q >= 4:
        return np.array(list(itertools.product((1.0, -1.0), repeat=q)))
    from scipy.spatial import ConvexHull

    pts = np.array([s for s in itertools.product((-1.0, 0.0, 1.0), repeat=q) if any(s)])
    C = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    hull = ConvexHull(C)
    # facets a'x + c <= 0 with unit a: the distance of the origin to each facet is -c
    r = float(np.min(-hull.equations[:, -1]))
    return C / r


def norm_bound_rows(q: int, kind: str = "1-norm") -> np.ndarray:
    """(M, q) rows S with ||y||_2 <= max_i S_i y for every y in R^q (module docstring)."""
    if not (isinstance(q, int | np.integer) and q >= 1):
        raise ValueError(f"q must be a positive integer, got {q!r}")
    return _rows(int(q), kind).copy()


def overestimation(q: int, kind: str = "1-norm") -> float:
    """The largest max_i S_i y / ||y||_2 (the rows' worst over-estimation of the norm)."""
    S = _rows(int(q), kind)
    return float(np.max(np.linalg.norm(S, axis=1)))
