"""Time-varying tire parameters inside the uncertainty box, fed to the plant's tire inputs.

The box is the paper's W per axle: cornering stiffness in [1 - s_C, 1 + s_C], friction
coefficient in [1 - s_mu, 1 + s_mu] and friction ratio in [1 - s_R, 1 + s_R] times nominal. Each
of the six scales (C, mu, R_mu, front and rear) is drawn independently.

Variations:
- ``uniform``: a fresh uniform draw inside the box every ``hold`` seconds, linearly interpolated
  in between (a convex combination, so every value stays inside the box);
- ``constant``: one uniform draw held for the whole run;
- ``vertex``: one random vertex of the box held for the whole run;
- ``switching``: a fresh random vertex every ``hold`` seconds, switched instantaneously (held
  piecewise constant): the extreme points of W visited with the fastest admissible variation,
  the worst case of a polytopic time-varying uncertainty (open-loop: the vertex sequence is
  random, not chosen against the vehicle state);
- ``nominal``: all scales 1;
- ``schedule``: a given piecewise-constant trajectory, no draw: ``schedule = {"times": [t_0 = 0,
  t_1, ...], "scales": [[six scales], ...]}`` holds row ``k`` on ``[t_k, t_{k+1})`` (the
  falsifier's parameterized tires; every scale must lie inside the box).

The correlation time of ``uniform`` is ``3 hold / 4`` (derived in ``docs/campaigns.md``;
:func:`hold_for_correlation_time` inverts it).

Every draw comes from ``numpy.random.default_rng(seed)``, so a run is reproducible from its seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox

SCALE_ROLES = ("Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale", "Rmu_f_scale", "Rmu_r_scale")
VARIATIONS = ("uniform", "constant", "vertex", "switching", "nominal", "schedule")


def half_widths(box: UncertaintyBox) -> np.ndarray:
    """The box's half-widths in the order of SCALE_ROLES (C, C, mu, mu, R_mu, R_mu)."""
    return np.array([box.C, box.C, box.mu, box.mu, box.R_mu, box.R_mu])


class TireVariation:
    """Tire scales as a function of time for one run."""

    def __init__(
        self,
        box: UncertaintyBox,
        duration: float,
        variation: str = "uniform",
        hold: float = 0.5,
        seed: int = 0,
        schedule: dict[str, list[Any]] | None = None,
    ) -> None:
        if variation not in VARIATIONS:
            known = ", ".join(VARIATIONS)
            raise ValueError(f"unknown tire variation {variation!r}; known: {known}")
        if variation in ("uniform", "switching") and not hold > 0.0:
            raise ValueError(f"tire variation hold time must be > 0 s, got {hold}")
        self.box, self.variation, self.hold = box, variation, hold
        rng = np.random.default_rng(seed)
        w = half_widths(box)
        if variation == "uniform":
            n = int(np.ceil(duration / hold)) + 2
            self._knots = 1.0 + w * rng.uniform(-1.0, 1.0, size=(n, len(SCALE_ROLES)))
        elif variation == "constant":
            self._knots = 1.0 + w * rng.uniform(-1.0, 1.0, size=(1, len(SCALE_ROLES)))
        elif variation == "vertex":
            self._knots = 1.0 + w * rng.choice([-1.0, 1.0], size=(1, len(SCALE_ROLES)))
        elif variation == "switching":
            n = int(np.ceil(duration / hold)) + 1
            self._knots = 1.0 + w * rng.choice([-1.0, 1.0], size=(n, len(SCALE_ROLES)))
        elif variation == "schedule":
            self._times, self._knots = _checked_schedule(schedule, w)
        else:
            self._knots = np.ones((1, len(SCALE_ROLES)))

    def scales(self, t: float) -> dict[str, float]:
        """The six scales at time ``t`` [s], keyed by plant-interface role."""
        if len(self._knots) == 1:
            row = self._knots[0]
        elif self.variation == "switching":
            row = self._knots[min(int(max(t, 0.0) / self.hold), len(self._knots) - 1)]
        elif self.variation == "schedule":
            row = self._knots[max(int(np.searchsorted(self._times, t, side="right")) - 1, 0)]
        else:
            x = max(t, 0.0) / self.hold
            i = min(int(x), len(self._knots) - 2)
            f = x - i
            row = (1.0 - f) * self._knots[i] + f * self._knots[i + 1]
        return dict(zip(SCALE_ROLES, row.tolist(), strict=True))  # floats, as float(v)


def _checked_schedule(schedule: dict[str, list[Any]] | None, w: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The ``schedule`` variation's switching times [s] and scale rows, checked: times start at 0
    and increase, one row of six scales per time, each inside the box."""
    if not schedule or "times" not in schedule or "scales" not in schedule:
        raise ValueError("tire variation 'schedule' needs times = [...] and scales = [[...]]")
    times = np.asarray(schedule["times"], dtype=float)
    knots = np.asarray(schedule["scales"], dtype=float)
    if times.ndim != 1 or times.size < 1 or times[0] != 0.0 or np.any(np.diff(times) < 0.0):
        raise ValueError(f"tire schedule times must start at 0 and not decrease, got {times}")
    if knots.shape != (times.size, len(SCALE_ROLES)):
        raise ValueError(f"tire schedule scales: need {times.size} rows of "
                         f"{len(SCALE_ROLES)} ({', '.join(SCALE_ROLES)}), got shape {knots.shape}")
    if not np.all(np.isfinite(knots)) or np.any(np.abs(knots - 1.0) > w + 1e-12):
        raise ValueError(f"tire schedule scales must lie inside the box 1 +- {w.tolist()}")
    return times, knots


def hold_for_correlation_time(correlation_time: float) -> float:
    """Knot spacing [s] of the ``uniform`` variation whose integral time scale is
    ``correlation_time`` [s] (``hold = 4 T_c / 3``, see the module docstring)."""
    if not correlation_time > 0.0:
        raise ValueError(f"correlation time must be > 0 s, got {correlation_time}")
    return 4.0 * correlation_time / 3.0
