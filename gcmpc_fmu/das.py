"""The GCMPC driver-assistance steering controller ("gcmpc") and its nominal baseline ("nominal").

Per control period (Ts = 20 ms), from the measured (vx, vy, r) [m/s, m/s, rad/s] and the
driver's road-wheel angle request delta_driver [rad] (ISO 8855, left positive):

1. below ``vx_min`` (default 3 m/s) the driver is passed through (status "passthrough-low-speed")
   and the reference state follows the measurement;
2. x0 = [vy_ref, r_ref, delta_driver, vy, r, 1], where (vy_ref, r_ref) is the driver-intent
   reference: the ZOH-discretized linear bicycle at the measured vx driven by delta_driver
   (internal state, zero after :meth:`GCMPCController.reset`, as the paper's x = [0,0,0,0,0,1]);
3. the design nearest to (vx, alpha_hat_r = atan((vy - b r)/vx)) is picked from the
   :class:`gcmpc_fmu.schedule.GainSchedule`; its constraint bounds are re-evaluated at the
   measured vx (``o`` per step). Near a cell boundary (within ``blend_vx`` / ``blend_alpha_deg``
   of it) the neighbouring designs are solved too and their force commands blended with
   weights continuous in (vx, alpha_r), which removes the command jump at a switch. The blend
   keeps the input bound (convex) but the state-constraint guarantee holds per design, not
   for the blend (a deviation from plain gain scheduling); status / slack / cost bound are
   the worst over the blended solves;
4. the soft-constrained GCMPC problem is solved (penalizing the change of the force command from
   the previous step); Fyf_des = (-K_0 x0 + v_0) s_F [N]; a failed solve uses the library's
   fallback (saturated -K_0 x0);
5. delta = atan((vy + a r)/vx) - F_bar_f^{-1}(Fyf_des), the inverse on the monotone branch
   |alpha_f| <= robust front peak slip (force clipped to |F_bar_f| there).

"nominal" runs the same code with the nominal tire (zero-width box): no uncertainty, no margins,
nominal peak slips and friction in the bounds.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.afi import reference_step
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement, register_controller
from gcmpc_fmu.envelope import tracking_cost
from gcmpc_fmu.gcmpc import GCMPC
from gcmpc_fmu.schedule import DesignSpec, GainSchedule, GridPoint, load_schedule
from gcmpc_fmu.uncertain_tire import ZERO_BOX
from gcmpc_fmu.vehicle import VehicleParams

_SPEC_FIELDS = {f.name for f in fields(DesignSpec)}
_STATUS_RANK = {"optimal": 0, "soft": 1, "infeasible": 2, "fallback": 3}


class GCMPCController:
    """Scheduled GCMPC steering controller (implements ``SteeringController``).

    ``spec``: the offline designs (:class:`DesignSpec`); ``vx_min`` [m/s]: pass-through speed;
    ``path``: "socp" (exact 2-norm bounds, Clarabel) or "qp" (1-norm bounds, OSQP);
    ``soft``: soft constraints with per-row, per-step slacks (default True; without a terminal
    set hard constraints are not recursively feasible); ``cache_dir`` / ``use_cache``: the disk
    cache of the schedule; ``blend_vx`` [m/s] / ``blend_alpha_deg`` [deg]: half-widths of the
    bands around schedule-cell boundaries where the force commands of the two (or four)
    neighbouring designs are blended linearly (0: nearest design only); ``name``: the
    registered name.
    """

    def __init__(self, spec: DesignSpec | None = None, *, name: str = "gcmpc",
                 vx_min: float = 3.0, path: str = "socp", soft: bool = True,
                 cache_dir: str | Path | None = None, use_cache: bool = True,
                 slack_weights: tuple[float, float] = (1e5, 1e3),
                 blend_vx: float = 0.0, blend_alpha_deg: float = 0.0,
                 schedule: GainSchedule | None = None) -> None:
        if not (math.isfinite(vx_min) and vx_min > 0.0):
            raise ValueError(f"vx_min must be > 0 m/s, got {vx_min!r}")
        if path not in ("socp", "qp"):
            raise ValueError(f"path must be 'socp' or 'qp', got {path!r}")
        if not (blend_vx >= 0.0 and blend_alpha_deg >= 0.0):
            raise ValueError(f"blend bands must be >= 0, got {blend_vx!r}, {blend_alpha_deg!r}")
        self.name = name
        self.blend_vx = float(blend_vx)
        self.blend_alpha = math.radians(blend_alpha_deg)
        self.spec = spec if spec is not None else DesignSpec()
        self.vx_min = float(vx_min)
        self.path = path
        self.soft = bool(soft)
        self.slack_weights = slack_weights
        self.schedule = (schedule if schedule is not None else
                         load_schedule(self.spec, Path(cache_dir) if cache_dir else None,
                                       use_cache))
        self.front = self.schedule.front
        p = self.spec.params
        self._p = p
        cost = tracking_cost(self.spec.weights, self.spec.force_scale)
        self._du_weight = float(cost.du_weight[0, 0])
        self._cost_scale = cost.cost_scale
        self._mpcs: dict[int, GCMPC] = {}
        self._ref_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.reset()

    # ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero the reference state and forget the previous command."""
        self._xref = np.zeros(2)
        self._u_prev: np.ndarray | None = None

    def _mpc(self, gp: GridPoint) -> GCMPC:
        key = id(gp)
        mpc = self._mpcs.get(key)
        if mpc is None:
            assert gp.design is not None  # the schedule only hands out feasible points
            mpc = GCMPC.from_design(gp.design, soft=self.soft, path=self.path,
                                    du_weight=self._du_weight,
                                    slack_weights=self.slack_weights)
            self._mpcs[key] = mpc
        return mpc

    def _reference_matrices(self, vx: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(vx, 2)  # 1 cm/s speed quantization of the reference model
        m = self._ref_cache.get(key)
        if m is None:
            m = reference_step(self._p, key, self.spec.Ts)
            if len(self._ref_cache) > 4096:
                self._ref_cache.clear()
            self._ref_cache[key] = m
        return m

    def prepare(self) -> None:
        """Set up every grid point's online problem now (otherwise lazily on first use)."""
        for row in self.schedule.points:
            for gp in row:
                if gp.design is not None:
                    self._mpc(gp)

    # ------------------------------------------------------------------------------------
    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        """One 20 ms control period; see the module docstring."""
        t0 = time.perf_counter()
        vx, vy, r = float(meas.vx), float(meas.vy), float(meas.r)
        dd = float(delta_driver)
        if not all(math.isfinite(v) for v in (vx, vy, r, dd)):
            raise ValueError(f"non-finite measurement or driver request: vx={vx}, vy={vy}, "
                             f"r={r}, delta_driver={dd}")
        p = self._p
        if vx < self.vx_min:
            self._xref = np.array([vy, r])
            self._u_prev = None
            return SteeringCommand(delta=dd, status="passthrough-low-speed",
                                   solve_time=time.perf_counter() - t0)
        x0 = np.array([self._xref[0], self._xref[1], dd, vy, r, 1.0])
        alpha_r = math.atan((vy - p.b * r) / vx)
        s_F = self.spec.force_scale
        Fyf, status, slack, cb = 0.0, "optimal", 0.0, 0.0
        cons = None
        for gp, w in self.schedule.blend(vx, alpha_r, self.blend_vx, self.blend_alpha):
            cons = gp.constraints
            sol = self._mpc(gp).solve(x0, o=cons.o_at(vx), u_prev=self._u_prev)
            u = float(sol.u[0])
            if not math.isfinite(u):  # cannot happen with the library's fallback; stay safe
                u, sol.status = 0.0, "fallback"
            Fyf += w * u * s_F
            status = max(status, sol.status, key=lambda s: _STATUS_RANK.get(s, 3))
            slack = max(slack, float(sol.slack))
            cb = max(cb, float(sol.cost_bound))
        assert cons is not None
        bounds = cons.bounds(vx)
        Fyf = float(np.clip(Fyf, -cons.Fyf_max, cons.Fyf_max))
        alpha_f = float(self.front.inverse_F_bar(Fyf))
        delta = math.atan((vy + p.a * r) / vx) - alpha_f
        self._u_prev = np.array([Fyf / s_F])
        Fd, Gd = self._reference_matrices(vx)
        self._xref = Fd @ self._xref + Gd[:, 0] * dd
        cb *= self._cost_scale
        return SteeringCommand(delta=delta, Fyf_des=Fyf, status=status,
                               slack=slack, r_max=bounds.r_max,
                               alpha_r_max=bounds.alpha_r_max, Fyf_max=bounds.Fyf_max,
                               cost_bound=cb, solve_time=time.perf_counter() - t0)


def _split_config(config: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    spec_kw = {k: v for k, v in config.items() if k in _SPEC_FIELDS}
    ctl_kw = {k: v for k, v in config.items() if k not in _SPEC_FIELDS}
    return spec_kw, ctl_kw


def make_gcmpc(vehicle: VehicleParams | None = None, **config: Any) -> GCMPCController:
    """Factory of "gcmpc": DesignSpec fields (e.g. ``box``, ``weights``, ``horizon``) and
    controller options (``vx_min``, ``path``, ``soft``, ``cache_dir``, ``use_cache``,
    ``spec``) as keywords; ``vehicle`` is the nominal vehicle (DesignSpec ``params``)."""
    spec_kw, ctl_kw = _split_config(config)
    if vehicle is not None:
        spec_kw.setdefault("params", vehicle)
    base = ctl_kw.pop("spec", None) or DesignSpec()
    return GCMPCController(replace(base, **spec_kw), name="gcmpc", **ctl_kw)


def make_nominal(vehicle: VehicleParams | None = None, **config: Any) -> GCMPCController:
    """Factory of "nominal": as "gcmpc" with the nominal tire (zero box, no uncertainty)."""
    spec_kw, ctl_kw = _split_config(config)
    if vehicle is not None:
        spec_kw.setdefault("params", vehicle)
    spec_kw.update(box=ZERO_BOX, uncertain=False)
    base = ctl_kw.pop("spec", None) or DesignSpec()
    return GCMPCController(replace(base, **spec_kw), name="nominal", **ctl_kw)


register_controller("gcmpc", make_gcmpc, takes_vehicle=True)
register_controller("nominal", make_nominal, takes_vehicle=True)
