"""The robustness score: negative exactly when a limit is exceeded, equal to 1 - the summary's
ratios, the regulation margins when the summary has them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbench.results import envelope_misses, summarize
from testbench.robustness import (
    MARGINS,
    margin_signal,
    min_margin,
    regulation_margins,
    robustness,
    with_min,
)

SEED = 20261215
LIMITS = [3.0, 0.1, 1.0, 0.3, 7.1e-2, 4.2e3, 1e-6, 5.0e7]


@pytest.mark.parametrize("limit", LIMITS)
def test_margin_sign_at_just_below_just_above_the_limit(limit: float) -> None:
    at, below = limit, math.nextafter(limit, 0.0)
    above = math.nextafter(limit, math.inf)
    for sign in (1.0, -1.0):  # |x| is judged: both directions of the signal
        assert min_margin(np.array([0.0, sign * at]), np.array([limit, limit])) == 0.0
        assert min_margin(np.array([0.0, sign * below]), np.array([limit, limit])) > 0.0
        assert min_margin(np.array([0.0, sign * above]), np.array([limit, limit])) < 0.0


def test_margin_sign_matches_the_comparison_on_random_signals() -> None:
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        n = int(rng.integers(1, 50))
        limit = rng.uniform(0.05, 5.0, n)
        # values around the limit, some exactly on it, some one ulp either side
        x = limit * rng.choice([0.5, 1.0, 1.0 + 1e-12, 1.0 - 1e-12], n)
        k = rng.integers(0, n)
        x[k] = np.nextafter(limit[k], rng.choice([0.0, np.inf]))
        x *= rng.choice([-1.0, 1.0], n)
        rho = min_margin(x, limit)
        assert (rho < 0.0) == bool(np.any(np.abs(x) > limit))
        assert (rho == 0.0) == bool(np.all(np.abs(x) <= limit) and np.any(np.abs(x) == limit))
        assert rho == pytest.approx(1.0 - np.max(np.abs(x) / limit), abs=1e-15)


def test_missing_or_nonpositive_limits_are_ignored() -> None:
    m = margin_signal(np.array([1.0, 5.0, 5.0, math.nan]), np.array([2.0, math.nan, 0.0, 1.0]))
    assert m[0] == 0.5 and np.isnan(m[1:]).all()
    assert math.isnan(min_margin(np.array([1.0]), np.array([math.nan])))


def _rows(rng: np.random.Generator, n: int, scale: float) -> list[dict[str, float]]:
    """Synthetic bench rows: every signal at ``scale`` x a random fraction of its limit."""
    rows = []
    for k in range(n):
        row: dict[str, float] = {"t": 0.02 * k, "t_ctrl": 1e-4, "vy": 0.0, "vy_ref": 0.0,
                                 "r_ref": 0.0, "delta_cmd": 0.0, "delta_driver": 0.0,
                                 "slack": 0.0}
        for signal, limit in MARGINS.values():
            lim = float(rng.uniform(0.1, 3.0))
            row[limit] = lim
            row.setdefault(signal, float(scale * rng.uniform(-1.0, 1.0) * lim))
        rows.append(row)
    return rows


@pytest.mark.parametrize("scale", [0.5, 0.99, 1.3])
def test_robustness_agrees_with_the_summary_ratios(scale: float) -> None:
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        rows = _rows(rng, 30, scale)
        s = summarize(rows)
        rob = robustness(rows)
        ratio = {"yaw_rate": "max_abs_r_over_r_max", "rear_slip": "max_abs_alpha_r_over_peak",
                 "front_slip": "max_abs_alpha_f_over_peak",
                 "front_force": "max_abs_Fyf_over_limit"}
        for name in MARGINS:
            c, kind = name.split("/")
            assert rob[name] == pytest.approx(1.0 - s[ratio[c]][kind], abs=1e-14)
        # negative exactly when the summary reports a robust or true limit missed
        missed = {k for k in envelope_misses(s) if not k.endswith("/controller")}
        assert (rob["min"] < 0.0) == bool(missed)
        assert rob["min"] == min(rob[n] for n in MARGINS)
        assert rob[rob["argmin"]] == rob["min"]


def test_empty_run_and_regulation_margins() -> None:
    assert robustness([]) == {"min": None, "argmin": None}
    reg = {"passed": False, "margins": {"yaw_ratio_1s": 0.2, "lateral_disp": -0.05,
                                         "flag": True, "missing": None}}
    assert regulation_margins(reg) == {"regulation/yaw_ratio_1s": 0.2,
                                       "regulation/lateral_disp": -0.05}
    rows = _rows(np.random.default_rng(SEED), 5, 0.5)
    rob = robustness(rows, reg)
    assert rob["min"] == -0.05 and rob["argmin"] == "regulation/lateral_disp"
    assert regulation_margins("not a table") == {}
    assert with_min({"a": math.nan}) == {"a": math.nan, "min": None, "argmin": None}
