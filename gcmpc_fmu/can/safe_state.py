"""The steady-state envelope angle: the road-wheel angle a safe state may command without knowing
the car's lateral state.

For the linear single-track model in steady state the yaw rate at road-wheel angle ``delta`` is
``r = vx delta / (L + K vx^2)`` with the understeer gradient ``K = m (b / Cf - a / Cr) / L``
[rad s^2 / m]. :func:`envelope_angle` returns the angle whose steady-state yaw rate is the robust
sustainable bound ``r_max = mu (1 - box.mu) g / vx`` (:func:`gcmpc_fmu.envelope.yaw_rate_limit`),
with the least understeering stiffness corner of the box (``Cf (1 + C)``, ``Cr (1 - C)``), so the
bound holds for every tire in the box once the transient has settled. Units: rad, m/s.
"""

from __future__ import annotations

import math

from gcmpc_fmu.envelope import yaw_rate_limit
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams


def understeer_gradient(p: VehicleParams, box: UncertaintyBox) -> float:
    """The smallest understeer gradient K [rad s^2/m] over the box's stiffness corners."""
    cf, cr = p.Cf * (1 + box.C), p.Cr * (1 - box.C)
    return p.m * (p.b / cf - p.a / cr) / p.L


def envelope_angle(p: VehicleParams, box: UncertaintyBox, vx: float,
                   angle_max: float = math.inf) -> float:
    """|delta| [rad] whose steady-state yaw rate is the robust r_max at ``vx`` [m/s], capped at
    ``angle_max``; a non-finite speed gives the angle at the top of the table's speeds (40 m/s)."""
    v = abs(vx) if math.isfinite(vx) else 40.0
    v = max(v, p.vx_min)
    r_max = yaw_rate_limit(p, v, p.mu * (1 - box.mu))
    k = max(understeer_gradient(p, box), 0.0)
    return float(min(r_max * (p.L + k * v * v) / v, angle_max))
