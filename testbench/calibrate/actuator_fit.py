"""Identify the plant's steering actuator from recorded transitions.

The model is :class:`gcmpc_fmu.actuator.SteeringActuator` (first-order lag ``tau`` [s] with
the rate limit ``rate_max`` [rad/s]) over a command held for the step h. A transition k gives
the plant's actual road-wheel angle at t_k and t_k + h (interface output role ``delta``) and the
command held in between; the fit is the (tau, rate_max) whose predicted end angle has the
least squared error over the transitions (``scipy.optimize.least_squares`` on log tau and
log rate_max, started at the median one-step lag factor and the largest observed rate).

- A plant without the ``delta`` output cannot be identified (None, reason "no angle output").
- A plant whose angle at t_k + h is the command held over the step (within ``DIRECT_TOL``, the
  actuator off: the bundled SingleTrack by default) has no actuator (None, reason "direct").
- ``rate_limited``: the transitions on which the fitted rate limit acts
  (|command - angle| > rate_max tau). With none, the data do not identify the rate limit: the
  fitted value is then no larger than needed, the largest observed rate (a lower bound).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcmpc_fmu.actuator import SteeringActuator
from testbench.calibrate.record import Transitions

DIRECT_TOL = 1e-9  # rad: an angle that equals the held command this closely is direct


def end_errors(act: SteeringActuator, tr: Transitions, h: float) -> np.ndarray:
    """Predicted minus recorded actual angle at t_k + h [rad] per transition."""
    return np.array([act.step(float(d0), float(c), h)[0] - float(d1)
                     for d0, c, d1 in zip(tr.delta_act, tr.delta, tr.delta_act_next,
                                          strict=True)])


def fit_actuator(tr: Transitions, h: float) -> tuple[SteeringActuator | None, dict[str, Any]]:
    """(the identified actuator or None, the fit's figures; module docstring)."""
    from scipy.optimize import least_squares

    ok = np.isfinite(tr.delta_act) & np.isfinite(tr.delta_act_next)
    if not ok.any():
        return None, {"identified": False, "reason": "no angle output"}
    t = tr.select(ok)
    direct = float(np.max(np.abs(t.delta_act_next - t.delta)))
    if direct <= DIRECT_TOL:
        return None, {"identified": False, "reason": "direct",
                      "max_angle_minus_command_rad": direct}
    rate_obs = float(np.max(np.abs(t.delta_act_next - t.delta_act)) / h)
    e0 = t.delta - t.delta_act
    sel = np.abs(e0) > 1e-4
    q = np.median((t.delta[sel] - t.delta_act_next[sel]) / e0[sel]) if sel.any() else 0.5
    tau0 = -h / math.log(min(max(float(q), 1e-6), 1.0 - 1e-6))

    def resid(z: np.ndarray) -> np.ndarray:
        return end_errors(SteeringActuator(math.exp(z[0]), math.exp(z[1])), t, h)

    sol = least_squares(resid, [math.log(tau0), math.log(max(rate_obs, 1e-6))],
                        x_scale=[1.0, 1.0], xtol=1e-12, ftol=1e-14, gtol=1e-14)
    act = SteeringActuator(math.exp(float(sol.x[0])), math.exp(float(sol.x[1])))
    limited = int(np.sum(np.abs(e0) > act.rate_max * act.tau))
    if limited == 0 and act.rate_max > rate_obs:  # not identified: no more than observed
        act = SteeringActuator(act.tau, rate_obs)
        limited = int(np.sum(np.abs(e0) > act.rate_max * act.tau))
    return act, {"identified": True, "tau_s": act.tau, "rate_max_rad_s": act.rate_max,
                 "rate_limited": limited, "max_observed_rate_rad_s": rate_obs,
                 **check_actuator(act, t, h)}  # transitions, end-angle errors on the fit data


def check_actuator(act: SteeringActuator | None, tr: Transitions, h: float) -> dict[str, Any]:
    """The fitted actuator's end-angle errors on other transitions (the held-out check)."""
    ok = np.isfinite(tr.delta_act) & np.isfinite(tr.delta_act_next)
    if act is None or not ok.any():
        return {}
    err = end_errors(act, tr.select(ok), h)
    return {"transitions": int(ok.sum()), "rms_end_error_rad": float(np.sqrt(np.mean(err ** 2))),
            "max_end_error_rad": float(np.max(np.abs(err)))}
