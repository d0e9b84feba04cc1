"""A steering actuator's road-wheel angle over one held command: first-order lag, rate limit.

The model (the plants' actuator, ``fmu_build/common/vehicle.c`` and
:func:`gcmpc_fmu.vehicle.derivatives`)::

    d delta / dt = clip((delta_cmd - delta) / tau, -rate_max, rate_max)

with the command ``delta_cmd`` held over the step [0, T]. Units: rad, s, rad/s; signs ISO 8855
(left positive). For a held command the angle has a closed form: with e0 = delta_cmd - delta_0
and E = rate_max tau (the error below which the lag is linear),

- |e0| <= E: delta(t) = delta_cmd - e0 exp(-t / tau), so the step average is
  delta_cmd - e0 phi with phi = (tau / T)(1 - exp(-T / tau));
- |e0| > E: the rate limit holds until t1 = (|e0| - E) / rate_max (the angle a ramp at
  rate_max), then the linear lag from the error sgn(e0) E; t1 >= T: a ramp over the whole step.

The step average is continuous and strictly increasing in the command (its derivative is
(1 - phi) > 0 in the linear case and positive in the rate-limited one while t1 < T), so a
requested average has exactly one command when it is reachable:
:meth:`SteeringActuator.command_for_average` (closed form in the linear case, bisection on
the monotone average otherwise). The DAS uses it to give the tire the step-average angle its
planned force needs (:class:`gcmpc_fmu.das.DasSettings` ``actuator_tau``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

__all__ = ["SteeringActuator"]


@lru_cache(maxsize=64)
def _lag(tau: float, T: float) -> tuple[float, float]:
    """(q, phi) of the linear lag over a held step: q = exp(-T / tau), the start error's
    weight at T, and phi = (tau / T)(1 - exp(-T / tau)), its weight in the step average;
    computed once per (tau, T) (the DAS asks for them several times per step)."""
    x = T / tau
    return math.exp(-T / tau), -math.expm1(-x) / x


@dataclass(frozen=True)
class SteeringActuator:
    """First-order steering lag ``tau`` [s] (> 0) with the road-wheel rate limit ``rate_max``
    [rad/s] (> 0; ``math.inf``: none) over a command held for ``T`` [s]."""

    tau: float
    rate_max: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau) and self.tau > 0.0):
            raise ValueError(f"actuator tau must be a finite time > 0 s, got {self.tau!r}")
        if not self.rate_max > 0.0:
            raise ValueError(f"actuator rate_max must be > 0 rad/s (inf: none), got "
                             f"{self.rate_max!r}")

    def phi(self, T: float) -> float:
        """(tau / T)(1 - exp(-T / tau)): the weight of the start angle in the step average of
        the linear lag (0 < phi < 1)."""
        return _lag(self.tau, T)[1]

    def step(self, delta0: float, cmd: float, T: float) -> tuple[float, float]:
        """(angle at T, average angle over [0, T]) [rad] from the angle ``delta0`` with the
        command ``cmd`` held (module docstring)."""
        tau, R = self.tau, self.rate_max
        e0 = cmd - delta0
        E = R * tau
        if abs(e0) <= E:
            q, phi = _lag(tau, T)
            return cmd - e0 * q, cmd - e0 * phi
        s = 1.0 if e0 > 0.0 else -1.0
        t1 = (abs(e0) - E) / R
        if t1 >= T:  # the rate limit over the whole step
            return delta0 + s * R * T, delta0 + 0.5 * s * R * T
        T2 = T - t1
        e1 = s * E
        one_minus_q2 = -math.expm1(-T2 / tau)
        integral = (delta0 * t1 + 0.5 * s * R * t1 * t1
                    + cmd * T2 - e1 * tau * one_minus_q2)
        return cmd - e1 * (1.0 - one_minus_q2), integral / T

    def average(self, delta0: float, cmd: float, T: float) -> float:
        """The average road-wheel angle [rad] over the step (see :meth:`step`)."""
        return self.step(delta0, cmd, T)[1]

    def reach(self, T: float) -> float:
        """The largest |average - delta0| [rad] any command reaches in T from any start angle
        delta0 (inf: no rate limit): the ramp at rate_max, rate_max T / 2."""
        return 0.5 * self.rate_max * T

    def command_for_average(self, delta0: float, target: float, T: float) -> float:
        """The command [rad] whose step-average angle from ``delta0`` is ``target`` (the
        nearest reachable average when it is beyond :meth:`reach`: the smallest command of
        the full-step ramp)."""
        tau, R = self.tau, self.rate_max
        phi = _lag(tau, T)[1]
        cmd = (target - phi * delta0) / (1.0 - phi)  # the linear lag's closed form
        E = R * tau
        if abs(cmd - delta0) <= E:
            return cmd
        s = 1.0 if cmd > delta0 else -1.0
        e_ramp = E + R * T  # from this error on the rate limit holds over the whole step
        if s * (target - delta0) >= self.reach(T):
            return delta0 + s * e_ramp
        lo, hi = E, e_ramp  # |e0| of the command; the average is increasing in it
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if s * (self.average(delta0, delta0 + s * mid, T) - delta0) < s * (target - delta0):
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-15 * max(1.0, hi):
                break
        return delta0 + s * 0.5 * (lo + hi)
