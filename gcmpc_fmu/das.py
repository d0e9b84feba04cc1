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

Road-wheel rate (``rate_fraction``, default 0.9, of the rack's limit
:func:`gcmpc_fmu.steering_limits.rate_limit` at the measured vx, the table the ECU's monitor
uses): with the previous command delta_p and h = rate Ts, the command must satisfy
|delta - delta_p| <= h, i.e. the front slip alpha_f = beta_f - delta (beta_f = atan((vy + a r)/vx)
at the current measurement) must lie in [beta_f - delta_p - h, beta_f - delta_p + h]. F_bar_f is
strictly decreasing on the monotone branch, so this is exactly a force interval
[F_lo, F_hi] = [F_bar(alpha_hi), F_bar(alpha_lo)] (a side beyond the branch end is open: the
inverse never commands a slip beyond it). The MPC gets the largest symmetric bound around the
previous force inside it, du_max = min(u_prev - F_lo, F_hi - u_prev) / s_F (u_prev first moved
into the interval if the state drifted out of it), through ``solve(..., u_prev=, du_max=)``;
the blend of such solutions keeps it (convex). These are secants of F_bar, not the local slope
(``C_bar_f * h`` in the notes): the slope is not sound near the peak, where F_bar flattens
(slope -> 0 at the peak, and a linearization overestimates the allowed force change toward it),
and C_bar_f is the midpoint of the stiffness bounds, not -dF_bar/dalpha. As a last guard the
angle is clamped to [delta_p - h, delta_p + h] (counted in :attr:`GCMPCController.rate_stats`;
it acts only when the MPC used its rate slack, fell back, or the previous force was outside the
interval), so the ECU's monitor (at the full limit) never binds. Design switches no longer jump:
every design sees the same rate bound.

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

from gcmpc_fmu import steering_limits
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
    ``path``: "qp" (default: the sound 1-norm outer bound of the disturbance norms, DAQP; a
    step on which DAQP fails, e.g. cycles, is re-solved on the exact path) or "socp" (exact
    2-norm bounds, Clarabel, about 4 times slower); ``backup_path``: the path that re-solves a
    failed step ("socp" by default for "qp"; None: straight to the saturated fallback);
    ``soft``: soft constraints with per-row, per-step slacks (default True; without a terminal
    set hard constraints are not recursively feasible); ``cache_dir`` / ``use_cache``: the disk
    cache of the schedule; ``blend_vx`` [m/s] / ``blend_alpha_deg`` [deg]: half-widths of the
    bands around schedule-cell boundaries where the force commands of the two (or four)
    neighbouring designs are blended linearly (0: nearest design only); ``name``: the
    registered name; ``rate_fraction`` in (0, 1]: the command's road-wheel rate is kept under
    this fraction of the rack's limit (None: no rate limit, the behaviour before); ``rate_vx``
    [m/s] / ``rate_max`` [rad/s]: the limit table (default :mod:`gcmpc_fmu.steering_limits`,
    the ECU monitor's); ``du_slack_weights``: penalty of the MPC's rate slack (default 100 times
    the row slacks': the guard enforces the rate anyway, so the plan should give on the envelope
    rows first, where the margins are); ``rate_horizon``: the same bound on the plan's nominal
    input changes of steps 1..5 (library ``du_horizon``; True: the whole horizon, 0: none;
    without it the plan assumes a free input after the first step and misses the yaw-rate
    bound on the bench slalom).

    ``rate_stats`` (since the last :meth:`reset`): ``steps`` rate-limited steps, ``guard``
    steps where the last-guard clamp moved the angle by more than ``GUARD_TOL`` rad,
    ``guard_max`` the largest such move [rad], ``du_slack`` steps where the MPC used its rate
    slack, ``empty`` steps whose allowed force interval was empty (the previous angle is more
    than h from the branch of the inverse).
    """

    GUARD_TOL = 1e-6  # rad (solver round-off is ~1e-10 rad; the CAN LSB is 1.7e-4 rad)

    def __init__(self, spec: DesignSpec | None = None, *, name: str = "gcmpc",
                 vx_min: float = 3.0, path: str = "qp", soft: bool = True,
                 backup_path: str | None = "socp",
                 cache_dir: str | Path | None = None, use_cache: bool = True,
                 slack_weights: tuple[float, float] = (1e5, 1e3),
                 blend_vx: float = 0.0, blend_alpha_deg: float = 0.0,
                 schedule: GainSchedule | None = None, rate_fraction: float | None = 0.9,
                 rate_vx: tuple[float, ...] = steering_limits.RATE_VX,
                 rate_max: tuple[float, ...] = steering_limits.RATE_MAX,
                 du_slack_weights: tuple[float, float] | None = (1e7, 1e5),
                 rate_horizon: bool | int = 5) -> None:
        if not (math.isfinite(vx_min) and vx_min > 0.0):
            raise ValueError(f"vx_min must be > 0 m/s, got {vx_min!r}")
        if path not in ("socp", "qp"):
            raise ValueError(f"path must be 'socp' or 'qp', got {path!r}")
        if backup_path not in (None, "socp", "qp"):
            raise ValueError(f"backup_path must be None, 'socp' or 'qp', got {backup_path!r}")
        self.backup_path = backup_path
        if not (blend_vx >= 0.0 and blend_alpha_deg >= 0.0):
            raise ValueError(f"blend bands must be >= 0, got {blend_vx!r}, {blend_alpha_deg!r}")
        if rate_fraction is not None and not (0.0 < rate_fraction <= 1.0):
            raise ValueError(f"rate_fraction must be in (0, 1] or None, got {rate_fraction!r}")
        steering_limits.rate_limit(0.0, tuple(rate_vx), tuple(rate_max))  # validates the table
        if any(not (r > 0 and math.isfinite(r)) for r in rate_max):
            raise ValueError(f"rate_max entries must be positive and finite, got {rate_max}")
        self.rate_fraction = None if rate_fraction is None else float(rate_fraction)
        self.rate_vx, self.rate_max = tuple(rate_vx), tuple(rate_max)
        self.du_slack_weights = du_slack_weights
        self.rate_horizon = rate_horizon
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
        """Zero the reference state, forget the previous command and the solvers' warm starts,
        zero ``rate_stats``: a reset controller behaves as a new one."""
        for mpc in getattr(self, "_mpcs", {}).values():
            mpc.reset()
        self._xref = np.zeros(2)
        self._u_prev: np.ndarray | None = None
        self._delta_prev: float | None = None
        self._last_model: tuple[GridPoint, np.ndarray, np.ndarray] | None = None
        self.rate_stats = {"steps": 0, "guard": 0, "guard_max": 0.0, "du_slack": 0, "empty": 0}

    def rate_step(self, vx: float) -> float:
        """The largest road-wheel change per period [rad] the controller allows at vx [m/s]
        (inf when the rate limit is off)."""
        if self.rate_fraction is None:
            return math.inf
        lim = steering_limits.rate_limit(vx, self.rate_vx, self.rate_max)
        return self.rate_fraction * lim * self.spec.Ts

    def _force_bound(self, beta_f: float, h: float, s_F: float,
                     u_prev: np.ndarray | None) -> tuple[np.ndarray, float]:
        """(u_ref, du_max) [scaled force] for |delta - delta_prev| <= h (see module doc)."""
        assert self._delta_prev is not None
        a0 = beta_f - self._delta_prev  # front slip if the angle were held [rad]
        a_inv = self.front.alpha_inv_max
        a_lo, a_hi = a0 - h, a0 + h
        if u_prev is None:  # e.g. after pass-through: the force of the held angle
            u_prev = np.array([float(self.front.F_bar(np.clip(a0, -a_inv, a_inv))) / s_F])
        if a_lo > a_inv or a_hi < -a_inv:  # no commandable slip within the rate: the nearest
            self.rate_stats["empty"] += 1  # end of the branch (the guard clamps the angle)
            return np.array([float(self.front.F_bar(np.clip(a0, -a_inv, a_inv))) / s_F]), \
                np.zeros(1)
        f_lo = float(self.front.F_bar(a_hi)) / s_F if a_hi < a_inv else -math.inf
        f_hi = float(self.front.F_bar(a_lo)) / s_F if a_lo > -a_inv else math.inf
        u_ref = np.clip(u_prev, f_lo, f_hi)
        return u_ref, np.array([max(min(u_ref[0] - f_lo, f_hi - u_ref[0]), 0.0)])

    def _mpc(self, gp: GridPoint) -> GCMPC:
        key = id(gp)
        mpc = self._mpcs.get(key)
        if mpc is None:
            assert gp.design is not None  # the schedule only hands out feasible points
            mpc = GCMPC.from_design(gp.design, soft=self.soft, path=self.path,
                                    backup_path=self.backup_path,
                                    du_weight=self._du_weight,
                                    slack_weights=self.slack_weights,
                                    du_slack_weights=self.du_slack_weights,
                                    du_horizon=(self.rate_horizon
                                                if self.rate_fraction is not None else False))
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

    def one_step_model(self) -> dict[str, Any] | None:
        """The model of the last step's prediction (None after a pass-through step or reset):
        the uncertain system of the design used (the largest blend weight's), F, G, H, Ex, Eu
        (state SI, input u = Fyf / force_scale), the state x0 and the applied input u, and the
        measured rows (vy, r): the plant's next state should lie in
        {F x + G u + H d : |d_i| <= |(Ex x + Eu u)_i|} (checked by the bench,
        ``testbench.model_validity``). Cheap: references, no copies."""
        if self._last_model is None:
            return None
        gp, x, u = self._last_model
        assert gp.design is not None
        s = gp.design.system
        return {"F": s.F, "G": s.G, "H": s.H, "Ex": s.Ex, "Eu": s.Eu, "x": x, "u": u,
                "rows": (3, 4), "names": ("vy", "r")}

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
            self._delta_prev = dd
            self._last_model = None
            return SteeringCommand(delta=dd, status="passthrough-low-speed",
                                   solve_time=time.perf_counter() - t0)
        x0 = np.array([self._xref[0], self._xref[1], dd, vy, r, 1.0])
        alpha_r = math.atan((vy - p.b * r) / vx)
        beta_f = math.atan((vy + p.a * r) / vx)
        s_F = self.spec.force_scale
        h = self.rate_step(vx) if self._delta_prev is not None else math.inf
        u_ref, du_max = self._u_prev, None
        if math.isfinite(h):
            self.rate_stats["steps"] += 1
            u_ref, du_max = self._force_bound(beta_f, h, s_F, self._u_prev)
        Fyf, status, slack, cb = 0.0, "optimal", 0.0, 0.0
        du_slack = 0.0
        cons = None
        gp_main, w_main = None, -1.0
        for gp, w in self.schedule.blend(vx, alpha_r, self.blend_vx, self.blend_alpha):
            cons = gp.constraints
            if w > w_main:
                gp_main, w_main = gp, w
            sol = self._mpc(gp).solve(x0, o=cons.o_at(vx), u_prev=u_ref, du_max=du_max)
            du_slack = max(du_slack, float(sol.du_slack))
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
        delta = beta_f - alpha_f
        if math.isfinite(h):  # last guard: the angle rate itself
            assert self._delta_prev is not None
            lo, hi = self._delta_prev - h, self._delta_prev + h
            if du_slack > 0.0:
                self.rate_stats["du_slack"] += 1
            if delta < lo or delta > hi:
                moved = max(lo - delta, delta - hi)
                delta = min(max(delta, lo), hi)
                if moved > self.GUARD_TOL:
                    self.rate_stats["guard"] += 1
                    self.rate_stats["guard_max"] = max(self.rate_stats["guard_max"], moved)
                    # the force the intermediary tire gives at the applied slip
                    Fyf = float(np.clip(self.front.F_bar(beta_f - delta),
                                        -cons.Fyf_max, cons.Fyf_max))
        self._delta_prev = delta
        self._u_prev = np.array([Fyf / s_F])
        self._last_model = (gp_main, x0, self._u_prev)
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
    ``spec``, ``rate_fraction``, ``rate_vx``, ``rate_max``, ``blend_*``) as keywords;
    ``vehicle`` is the nominal vehicle (DesignSpec ``params``)."""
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
