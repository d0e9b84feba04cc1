"""The Python per-step path after the overhead cut of issue #12 (this file's reference copies are
the code of b5eb176 it replaced, verbatim): the same outputs, bit for bit.

Two controllers of one setting, one of them running the reference copies (installed on its
instances: the library's ``_solve_on``, its input checks, ``_finish``, the formulation's
``update`` / ``solved``, DAQP's ``active_set``, the DAS ``_step_model`` and ``step``), are
fed the same inputs: the
closed-loop slalom (the benchmark's scenario, the new controller's commands driving the plant)
and seeded random in-range states, jumps to the accepted box's corners, low speeds and rejected
measurements (seed printed). Every step's command (angle, force, status, slack, bounds, cost
bound, reason), the counters, the step's model, and every solve's Solution (u, status, cost
bound, slack, phi, v, margins, solver margins, slacks) must be the same floats (``repr``
equality: NaN equal to NaN, 0.0 and -0.0 told apart). Without a deadline, so that no solver
time limit makes the two runs differ."""



from __future__ import annotations

import math
import time
import types

import numpy as np
import pytest
from numpy.typing import NDArray

from fmu_build.controller.export import C_SETTINGS
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu import steering_limits
from gcmpc_fmu.closed_loop import run_closed_loop
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.das import (
    DEADLINE,
    FALLBACK,
    INFEASIBLE,
    LOW_SPEED,
    OPTIMAL,
    SOLVER_FAILED,
    GridPoint,
    _StepModel,
)
from gcmpc_fmu.gcmpc.backend_daqp import _ACTIVE, _LOWER, _SLACK_FIXED, DaqpBackend
from gcmpc_fmu.gcmpc.condensed import O_CLIP
from gcmpc_fmu.gcmpc.formulation import Formulation, PathResult, all_finite
from gcmpc_fmu.gcmpc.mpc import _LIMIT_REASON, Solution
from gcmpc_fmu.gcmpc.system import GCMPCError

SEED = 20261224
CORNER = dict(Cr=1.2, mu_r=0.9, Rmu_r=0.9, Cf=0.8, mu_f=0.9, Rmu_f=0.9)
SETTINGS = {  # (name: DasSettings overrides), deadline None in every one
    "c-settings": dict(C_SETTINGS),
    "defaults": {},
    "start-angle-hold-actuator": dict(front_angle="start", switch_rule="hold",
                                      actuator_tau=0.03),
}


# ---------------------------------------------------------------- reference copies (b5eb176)
# GCMPC._check_x0
def _old_check_x0(self, x0: object) -> np.ndarray:
    if type(x0) is np.ndarray and x0.dtype == np.float64 and x0.ndim == 1:
        x = x0  # the common case, without a copy
    else:
        x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (self.design.system.n,):
        raise GCMPCError(f"x0 has {x.size} entries, expected {self.design.system.n}")
    # a finite sum means finite entries (the exact test only when it is not, e.g. overflow)
    if not all_finite(x):
        raise GCMPCError("x0 contains NaN or Inf")
    return x


# GCMPC._check_du_max
def _old_check_du_max(self, du_max: object | None, up: np.ndarray | None) -> np.ndarray | None:
    if du_max is None:
        return None
    m = self._m
    if type(du_max) is np.ndarray and du_max.dtype == np.float64 and du_max.shape == (m,):
        dm = du_max
    else:
        dm = np.asarray(du_max, dtype=float).reshape(-1)
        if dm.size == 1 and m > 1:
            dm = np.full(m, dm[0])
    if dm.shape != (m,):
        raise GCMPCError(f"du_max has {dm.size} entries, expected 1 or {m}")
    lo = float(dm[0]) if m == 1 else float(dm.min())
    if not lo >= 0:  # negative or NaN
        raise GCMPCError(f"du_max must be >= 0 (inf: no bound), got {dm}")
    if lo == np.inf:
        return None
    if up is None:
        raise GCMPCError("du_max needs u_prev (the bound is on |u_0 - u_prev|)")
    return dm


# GCMPC._inputs
def _old_inputs(self, x0, o, u_prev, du_max):
    x = self._check_x0(x0)
    om = self._check_o(o)
    up = None
    if u_prev is not None:
        up = u_prev if (type(u_prev) is np.ndarray and u_prev.dtype == np.float64
                        and u_prev.ndim == 1) else \
            np.asarray(u_prev, dtype=float).reshape(-1)
        if up.shape != (self._m,) or not all_finite(up):
            raise GCMPCError(f"u_prev must be {self._m} finite numbers")
    return x, om, up, self._check_du_max(du_max, up)


# GCMPC._solve_on
def _old_solve_on(self, x0: object, o: object | None = None, u_prev: object | None = None,
              backend: str | None = None, du_max: object | None = None,
              screen: bool = False) -> Solution | None:
    """Solve from the measured state ``x0``; ``o`` overrides the constraint bounds for this
    solve, ``u_prev`` is the previously applied input (for ``du_weight`` and ``du_max``),
    ``du_max`` (scalar or (m,), >= 0, inf = none) bounds the first input's change:
    |u_0 - u_prev| <= du_max componentwise (hard, or with one slack when ``soft``; the
    fallback is saturated to the rate interval too where that is compatible with the input
    rows). Numerical trouble never raises: it yields status "fallback"."""
    t0 = time.perf_counter()
    x, om, up, dm = self._inputs(x0, o, u_prev, du_max)
    pname = backend or self.settings.backend
    b = self.backend_of(pname)
    form = b.form
    try:
        form.update(x, np.concatenate([om, self.cd.o_extra]) if self._has_extra else om,
                    up, dm)
        lim = self.settings.screen
        if screen and lim is not None and form.nrows and form.b_env.min() < -lim:
            return None  # (the caller solves on the backup)
        res: PathResult = b.solve()
    except Exception as exc:  # solver crash: never propagate numerical trouble
        return self._fallback(x, om, up, "fallback", f"solver error: {exc!r}", t0, 0, pname,
                              dm, "solver-failed")
    st = getattr(b, "solver_time", np.nan)
    if res.status == "infeasible":
        return self._fallback(x, om, up, "infeasible", res.raw_status, t0, res.iterations,
                              pname, dm, "infeasible", st)
    if res.status != "solved" or res.w is None or not all_finite(res.w):
        return self._fallback(x, om, up, "fallback", f"solver: {res.raw_status}", t0,
                              res.iterations, pname, dm,
                              _LIMIT_REASON.get(res.limit, "solver-failed"), st)
    return self._finish(x, om, up, res, t0, pname, dm, form, st)


# GCMPC._finish
def _old_finish(self, x, om, up, res: PathResult, t0: float, pname: str,
            dm: np.ndarray | None, form: Formulation, solver_time: float) -> Solution:
    cd = self.cd
    N, m = cd.N, self._m
    w = res.w
    # one product gives Cw w, A_env x, the disturbance arguments y and the first input
    xs = res.x
    if xs is None:  # a result built from its parts: x = [w, t, rate slacks]
        xs = np.zeros(form.nx)
        xs[:cd.nv], xs[cd.nv:cd.nv + cd.nt] = w, res.t
        if form.nsd:
            xs[cd.nv + cd.nt] = res.sd or 0.0
            if form.nsd == 2:
                xs[cd.nv + cd.nt + 1] = res.sd_plan or 0.0
    form.post(xs, x)
    if self._q:
        yy = np.square(form.y)
        phi = np.sqrt(yy.reshape(N, self._q).sum(axis=1))
    else:
        phi = np.zeros(N)
    me = np.dot(self._margin_cost, phi)  # [rs coef @ phi (nrows); cost_coef @ phi (N)]
    s = res.s
    if res.native_soft:  # the solver's soft rows: their excess at the solution
        s = np.subtract(form.Aenv_x, form.b_env)
        np.maximum(s, 0.0, out=s)
    # a-posteriori check with the TRUE phi (sound whatever bound the backend used):
    # rs (nominal + coef @ phi - o) - s <= feas_tol, i.e. Cw w + (rs coef) phi - b_env - s
    nr = cd.nrows
    if nr:
        viol = np.add(form.Cw_w, me[:nr])
        viol -= form.b_env
        if s is not None:
            viol -= s
        worst = float(np.maximum.reduce(viol))
        if not worst <= self.settings.feas_tol:  # NaN fails too
            return self._fallback(x, om, up, "fallback",
                                  f"solution fails the feasibility check by {worst:.3g}",
                                  t0, res.iterations, pname, dm, "check-failed", solver_time)
    u = form.u0.copy()
    sd = float(res.sd) if (res.sd is not None and dm is not None) else 0.0
    du_ex = 0.0
    if dm is not None:  # the rate rows, normalized as in the formulation
        if m == 1:
            ex = abs(float(u[0]) - float(up[0])) - float(dm[0])
            du_ex = max(ex, 0.0) if ex == ex else 0.0  # NaN (inf - inf): no bound
            nviol = ex / float(form.tn[0]) - sd if math.isfinite(ex) else 0.0
        else:
            du_ex = self._du_excess(u, up, dm)
            exv = np.abs(u - up) - dm
            fin = np.isfinite(exv)
            nviol = float(np.max(exv[fin] / form.tn[:m][fin])) - sd if fin.any() else 0.0
        if nviol > self.settings.feas_tol:
            return self._fallback(x, om, up, "fallback",
                                  f"solution fails the rate bound by {du_ex:.3g}", t0,
                                  res.iterations, pname, dm, "check-failed", solver_time)
    smax = float(np.maximum.reduce(s)) if (s is not None and s.size) else 0.0
    smax = max(smax, sd)
    status = "soft" if smax > self.settings.feas_tol else "optimal"
    slack = 0.0  # reported as a fraction of the bound it loosens
    if status == "soft":
        slack = self._slack_fraction(s, om, du_ex, dm)
    e = me[nr:]
    e += np.abs(w) if m == 1 else np.linalg.norm(w.reshape(N, m), axis=1)
    cb = float(x @ self._P0 @ x) + float(e @ e)
    if up is not None and self.settings.du_weight > 0:
        if m == 1:  # one input: du'du is the one product du0 * du0 (the same float)
            du0 = float(u[0]) - float(up[0])
            cb += self.settings.du_weight * (du0 * du0)
        else:
            du = u - up
            cb += self.settings.du_weight * float(du @ du)
    vf = np.dot(cd.T, w)
    return Solution(self, x, u, status, cb, slack, vf.reshape(N, m), phi, s, res.t,
                    solve_time=time.perf_counter() - t0, iterations=res.iterations,
                    path=pname, info=res.raw_status, du_slack=du_ex,
                    solver_time=solver_time,
                    extra={} if res.sd_plan is None else {"plan_slack": res.sd_plan})


# Formulation.update
def _old_update(self, x0: np.ndarray, o_ext: np.ndarray, u_prev: np.ndarray | None,
           du_max: np.ndarray | None) -> None:
    """Write f and b for measured state x0, bounds ``o_ext`` (the design's o, then the
    extra rows' bounds), previous input and rate bound (None: no rate bound).

    One product ``Z @ z`` (:meth:`_input_map`) when every entry is finite; otherwise (an
    infinite bound: "no constraint") block by block, :meth:`update_blocks` (the same
    vectors; ``tests/test_gcmpc_online.py`` checks that they agree)."""
    if o_ext.size != self.n_o:
        self._input_map(o_ext.size)
    z = self._z
    n, no, m = self.cd.n, self.n_o, self.cd.m
    z[:n] = x0
    z[n:n + no] = o_ext
    has_u = u_prev is not None
    z[n + no:n + no + m] = u_prev if has_u else 0.0
    z[n + no + m:n + no + 2 * m] = du_max if du_max is not None else 0.0
    z[-1] = 1.0
    if not math.isfinite(z.dot(z)) or (du_max is not None and not has_u):
        self.update_blocks(x0, o_ext, u_prev, du_max)
        return
    self.x0 = x0
    zb = np.dot(self.Z, z, out=self._zb)
    nb = self.b.size
    b = self.b
    np.minimum(zb[:nb], O_CLIP, out=b)  # a huge bound: "no constraint"
    if not has_u:
        self.f[:m] = 0.0
    elif self.du_weight > 0:
        self.f[:m] = zb[nb:]
    self.du_on = has_u and du_max is not None
    if not self.du_on:
        self.b_du.fill(O_CLIP)


# Formulation.solved
def _old_solved(self, x: np.ndarray, res: PathResult, slack_from: int | None) -> PathResult:
    """``res`` filled from a backend's solution ``x = [w, t, rate slacks, row slacks]``
    (views of ``x``): status "solved", the variables, the rate slacks and, where the backend
    carries explicit row slacks from index ``slack_from`` on, those."""
    nv, nt = self.cd.nv, self.cd.nt
    res.status = "solved"
    res.x = x[:self.nx]
    res.w, res.t = x[:nv], x[nv:nv + nt]
    if slack_from is not None:
        res.s = np.maximum(x[slack_from:], 0.0)
    if self.nsd:
        res.sd = max(float(x[nv + nt]), 0.0)
        if self.nsd == 2:
            res.sd_plan = max(float(x[nv + nt + 1]), 0.0)
    return res


# DaqpBackend.active_set
def _old_active_set(self) -> np.ndarray | None:
    """The sense flags of the last solve's working set (None before a successful solve)."""
    if self._lam is None:
        return None
    lam = self._lam
    s = self.sense.copy()
    s[lam > 0] |= _ACTIVE
    s[lam < 0] |= _ACTIVE | _LOWER
    if self._soft_w is not None:  # a soft row whose |multiplier| is within its weight
        s[self._soft_w & (lam != 0) & (np.abs(lam) <= self._w)] |= _SLACK_FIXED  # no slack
    return s


# GCMPCController._step_model
def _old_step_model(self, gp: GridPoint, x0: np.ndarray, vx: float, beta_f: float, h: float,
                ends: tuple[float, float, float] | None, d_act: float | None,
                mid: bool) -> _StepModel:
    """The quantities of this step that come from the design model of ``gp``: with
    ``front_angle="mid-step"`` (``mid``) the mid-step slip beta_f = atan((c0 + c1 u)/vx)
    of its nominal prediction (:meth:`_mid_coefficients`), and the rate bound's force
    interval (``ends``: :meth:`angle_interval`, None without a rate limit) computed with
    that slip. One helper for the scheduled design and for a held one
    (``switch_rule="hold"``), so that a step's solve, its angle and its model all come
    from one design."""
    model = _StepModel(beta_f, vx)
    if mid:  # beta_f at mid-step = atan((c0 + c1 u) / vx), affine in the planned force
        rows = self._mid_rows.get(id(gp))
        if rows is None:  # once per design: its rows, not indexed again every step
            assert gp.design is not None
            sysm = gp.design.system
            rows = (sysm.F[3], sysm.F[4], float(sysm.G[3, 0]), float(sysm.G[4, 0]))
            self._mid_rows[id(gp)] = rows
        F3, F4, model.G3, model.G4 = rows
        model.x3, model.x4 = float(x0[3]), float(x0[4])
        model.F3x, model.F4x = float(F3 @ x0), float(F4 @ x0)
        model.c0, model.c1 = self._mid_terms(model)
    if ends is None:
        model.u_ref = self._u_prev
        return model
    # with an actuator the rate range is centred on the held command's average (the wheel
    # keeps moving towards the previous command), not on the previous force
    model.u_ref, model.du_max, model.empty = self._force_interval(
        model, h, self.spec.force_scale, self._u_prev if d_act is None else None, mid,
        ends)
    return model


# GCMPCController.step
def _old_step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
    """One control period; see the module docstring. Never raises on a measurement: bad
    ones are rejected (status "fallback", reason "invalid-measurement")."""
    clock = self._clock
    t0 = clock()
    st = self.settings
    try:
        vx, vy, r = float(meas.vx), float(meas.vy), float(meas.r)
        dd = float(delta_driver)
    except (AttributeError, TypeError, ValueError):  # not a measurement at all
        return self._invalid(math.nan, math.nan, t0)
    if not (abs(vx) <= st.max_abs_vx and abs(vy) <= st.max_abs_vy and abs(r) <= st.max_abs_r
            and abs(dd) <= st.max_abs_delta):  # also False for NaN
        return self._invalid(vx, dd, t0)
    p = self._p
    if vx < st.vx_min:  # the driver, inside the rack's range and the rate guard
        self._xref = np.array([vy, r])
        self._u_prev = None
        delta = min(max(dd, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
        if self._delta_prev is not None:  # (9d89d1e: the pass-through's rate guard)
            h = self.rate_step(vx)
            delta = min(max(delta, self._delta_prev - h), self._delta_prev + h)
        self._delta_prev = delta
        self._advance_actuator(delta)
        self._last_model = None
        return SteeringCommand(delta=delta, status=LOW_SPEED, solve_time=clock() - t0)
    deadline = math.inf if st.deadline is None else t0 + st.deadline
    solvers_end = None if st.deadline is None else t0 + self._solvers_room
    x0 = self._x0
    x0[0], x0[1], x0[2], x0[3], x0[4], x0[5] = self._xref[0], self._xref[1], dd, vy, r, 1.0
    alpha_r = math.atan((vy - p.b * r) / vx)
    beta_f = math.atan((vy + p.a * r) / vx)
    s_F = self.spec.force_scale
    h = self.rate_step(vx) if self._delta_prev is not None else math.inf
    if st.blend_vx > 0.0 or self._blend_alpha > 0.0:
        blend = self.schedule.blend(vx, alpha_r, st.blend_vx, self._blend_alpha)
    else:  # the nearest design alone (O(1): bisection on the short grids, a table)
        blend = ((self.schedule.select(vx, alpha_r), 1.0),)
    # the largest blend weight's design: the model (the first of equal weights)
    gp_main = blend[0][0] if len(blend) == 1 else max(blend, key=lambda gw: gw[1])[0]
    mid = st.front_angle == "mid-step"
    d_act = self._actual_angle(dd)  # None without an actuator model
    ends = self.angle_interval(h, d_act) if math.isfinite(h) else None
    if ends is not None:
        self.rate_stats["steps"] += 1
    # the model's slip and the rate bound's force interval (every blended design gets
    # gp_main's); a hold replaces both with the held design's (_step_model)
    model = self._step_model(gp_main, x0, vx, beta_f, h, ends, d_act, mid)
    u_ref, du_max = model.u_ref, model.du_max
    Fyf, worst, slack, cb, du_slack, reason = 0.0, OPTIMAL, 0.0, 0.0, 0.0, ""
    cons = None
    for gp, w in blend:
        cons = gp.constraints
        mpc = self._mpcs.get(id(gp))
        if mpc is None or not mpc.ready:  # not prepared: set up here, counted (once)
            mpc = self._setup_in_step(gp)
        refused = id(gp) in self._refused
        last = self._last_mpc
        if last is not None and mpc is not last and not refused:  # a schedule switch:
            mpc.warm_start_from(last)  # start the new design from the last working set
        self._last_mpc = mpc
        o = cons.o_at(vx, self._dv)
        if clock() >= deadline:  # no time left for a solve: the certified fallback
            sol = mpc.fallback(x0, o=o, u_prev=u_ref, du_max=du_max, reason=DEADLINE)
        elif refused:  # its set-up was refused (_setup_in_step): no solve, the fallback
            sol = mpc.fallback(x0, o=o, u_prev=u_ref, du_max=du_max, reason=SOLVER_FAILED)
        else:
            sol = mpc.solve(x0, o=o, u_prev=u_ref, du_max=du_max,
                            deadline=deadline - self._backup_room, clock=clock,
                            solvers_end=solvers_end)
            self._count_cold_restart(sol)
            if clock() > deadline:  # the answer came too late: not used
                sol = self._late(mpc, sol, x0, o, u_ref, du_max)
        held_gp = self._last_gp
        if (sol.status == INFEASIBLE and st.switch_rule == "hold" and len(blend) == 1
                and last is not None and mpc is not last and held_gp is not None
                and id(held_gp) not in self._refused):
            # the held design's own slip and force interval: its solve, the angle and the
            # step's model all come from it if it is used
            held_model = self._step_model(held_gp, x0, vx, beta_f, h, ends, d_act, mid)
            held = self._hold_previous(last, vx, x0, held_model.u_ref, held_model.du_max,
                                       deadline, solvers_end)
            if held is not None:
                sol, gp, mpc = held, held_gp, last
                cons, gp_main, model = gp.constraints, gp, held_model
                self._last_mpc = last
        self._last_gp = gp
        du_slack = max(du_slack, float(sol.du_slack))
        u = float(sol.u[0])
        s_status = sol.status
        if not math.isfinite(u):  # cannot happen with the library's fallback; stay safe
            u, s_status = 0.0, FALLBACK
        Fyf += w * u * s_F
        if vocabulary.severity(s_status) > vocabulary.severity(worst):
            worst = s_status
        reason = reason or sol.reason
        slack = max(slack, float(sol.slack))
        cb = max(cb, float(sol.cost_bound))
    assert cons is not None
    if model.empty:  # the force interval of the model the step used was empty
        self.rate_stats["empty"] += 1
    beta_of = model.beta_of  # the slip under a planned force, of the model used
    beta_ref = beta_f
    bounds = cons.bounds(vx)
    Fyf = min(max(Fyf, -cons.Fyf_max), cons.Fyf_max)
    branch_moved = False
    if mid:  # the slip at mid-step of the planned force, the body force Fyf = F cos(delta)
        beta_ref = beta_of(Fyf / s_F)
        delta = self._mid_angle(Fyf, beta_ref)
        # the slip at the step's start and end inside the monotone branch too (the mid
        # slip is the force's; the plant passes through the others)
        beta_end = model.beta_at(Fyf / s_F, 1.0, p.a)  # gp_main's model (_beta_mid)
        a_inv = self.front.alpha_inv_max
        lo_b = max(beta_f, beta_end) - a_inv
        hi_b = min(beta_f, beta_end) + a_inv
        if lo_b <= hi_b and not lo_b <= delta <= hi_b:
            delta = min(max(delta, lo_b), hi_b)
            branch_moved = True
    else:
        alpha_f = self._inverse(Fyf)
        delta = beta_ref - alpha_f
    Fyf_planned = Fyf
    if ends is not None:  # last guard: the angle rate itself (the averages it reaches)
        lo, hi = ends[0], ends[2]
        if du_slack > 0.0:
            self.rate_stats["du_slack"] += 1
        if delta < lo or delta > hi:
            moved = max(lo - delta, delta - hi)
            delta = min(max(delta, lo), hi)
            if moved > self.GUARD_TOL:
                self.rate_stats["guard"] += 1
                self.rate_stats["guard_max"] = max(self.rate_stats["guard_max"], moved)
                # the (body) force the intermediary tire gives at the applied slip
                cd = math.cos(delta) if mid else 1.0
                Fyf = min(max(self._F_bar(beta_ref - delta) * cd,
                              -cons.Fyf_max), cons.Fyf_max)
    if branch_moved and Fyf == Fyf_planned:  # the force of the slip kept on the branch
        Fyf = min(max(self._F_bar(beta_ref - delta) * math.cos(delta),
                      -cons.Fyf_max), cons.Fyf_max)
    if d_act is not None:  # delta is the step average the force needs: its command
        delta = self._actuator_command(d_act, delta, h)
    # the rack's absolute range (only reached from extreme measured states)
    delta = min(max(delta, -steering_limits.ANGLE_MAX), steering_limits.ANGLE_MAX)
    self._delta_prev = delta
    self._advance_actuator(delta, d_act)
    self._u_prev = np.array([Fyf / s_F])
    self._last_model = (gp_main, x0.copy(), self._u_prev)
    # the driver-intent model at the speed clamped to the schedule's range (where the
    # designs are clamped too), tabulated by prepare(): no model is computed per step
    f00, f01, g0, f10, f11, g1 = self._reference_coefficients(min(vx, self._vx_ref_max))
    xr0, xr1 = float(self._xref[0]), float(self._xref[1])
    self._xref = np.array([f00 * xr0 + f01 * xr1 + g0 * dd, f10 * xr0 + f11 * xr1 + g1 * dd])
    self._count(reason)
    return SteeringCommand(delta=delta, Fyf_des=Fyf, status=worst,
                           slack=slack, r_max=bounds.r_max,
                           alpha_r_max=bounds.alpha_r_max, Fyf_max=bounds.Fyf_max,
                           cost_bound=cb * self._cost_scale, solve_time=clock() - t0,
                           reason=reason)


# EnvelopeConstraints.raw_o
def _old_raw_o(self, vx: float, dv: float = 0.0) -> NDArray[np.float64]:
    """Unnormalized bounds (m/s, rad/s, input units) valid at every speed of
    [vx - dv, vx + dv] [m/s] (dv = 0: at vx): each row's bound is its smallest over that
    interval, the slip rows' (v tan(alpha_r_max)) at the low end, the yaw rows' (mu g / v)
    at the high end."""
    if not dv > 0.0:
        v_lo = v_hi = vx
    else:
        v_lo, v_hi = max(vx - dv, 0.5 * vx), vx + dv
    bd = self.bounds(v_hi)
    s = v_lo * math.tan(bd.alpha_r_max)
    u = bd.Fyf_max / self.force_scale
    o = [s, s, bd.r_max, bd.r_max, u, u]
    if self.window is not None:
        lo, hi = self.window
        th, tl = math.tan(hi), -math.tan(lo)
        o += [(v_lo if th >= 0.0 else v_hi) * th, (v_lo if tl >= 0.0 else v_hi) * tl]
    return np.array(o)



# ---------------------------------------------------------------- the comparison
def _old_controller(ctl):
    """``ctl`` (prepared) with the reference copies on its instances."""
    ctl.step = types.MethodType(_old_step, ctl)
    ctl._step_model = types.MethodType(_old_step_model, ctl)
    for mpc in ctl._mpcs.values():
        mpc._check_x0 = types.MethodType(_old_check_x0, mpc)
        mpc._check_du_max = types.MethodType(_old_check_du_max, mpc)
        mpc._inputs = types.MethodType(_old_inputs, mpc)
        mpc._solve_on = types.MethodType(_old_solve_on, mpc)
        mpc._finish = types.MethodType(_old_finish, mpc)
        for form in mpc._forms.values():
            form.update = types.MethodType(_old_update, form)
            form.solved = types.MethodType(_old_solved, form)
        for b in mpc._backends.values():
            if isinstance(b, DaqpBackend):
                b.active_set = types.MethodType(_old_active_set, b)
    return ctl


def _r(v) -> str:
    if isinstance(v, np.ndarray):
        return repr(v.dtype) + repr(v.shape) + v.tobytes().hex()
    return repr(v)


def _record_solves(ctl, out: list) -> None:
    for mpc in ctl._mpcs.values():
        def solve(*a, _real=mpc.solve, **k):
            s = _real(*a, **k)
            out.append(tuple(_r(v) for v in (
                s.status, s.u, s.cost_bound, s.slack, s.du_slack, s.reason, s.iterations, s.path,
                s.info, s.phi, s.v, s.margins, s.solver_margins, s.slacks, sorted(s.extra))))
            return s
        mpc.solve = solve


FIELDS = ("delta", "Fyf_des", "status", "slack", "r_max", "alpha_r_max", "Fyf_max", "cost_bound",
          "reason")


def _state(ctl) -> tuple:
    m = ctl.one_step_model()
    return (_r(ctl._xref), _r(ctl._u_prev), _r(ctl._delta_prev), _r(ctl._delta_act),
            repr(ctl.rate_stats), repr(sorted(ctl.reasons.items())), ctl.cold_restarts,
            ctl.holds, None if m is None else (_r(m["x"]), _r(m["u"])))


class _Pair:
    """Steps the new and the reference controller with the same inputs, checks each step and
    returns the new one's command (the closed loop runs on it)."""

    def __init__(self, name: str) -> None:
        kw = dict(SETTINGS[name], deadline=None)
        self.new = make_controller("gcmpc", **kw)
        self.old = make_controller("gcmpc", **kw)
        for c in (self.new, self.old):
            c.prepare(solvers=True)
        _old_controller(self.old)
        self.sol_new: list = []
        self.sol_old: list = []
        _record_solves(self.new, self.sol_new)
        _record_solves(self.old, self.sol_old)
        self.name, self.period, self.steps = name, self.new.period, 0

    def reset(self) -> None:
        self.new.reset()
        self.old.reset()

    def prepare(self) -> None:
        pass

    def step(self, meas, dd):
        cn = self.new.step(meas, dd)
        co = self.old.step(meas, dd)
        assert isinstance(cn, SteeringCommand)
        got = tuple(_r(getattr(cn, f)) for f in FIELDS)
        ref = tuple(_r(getattr(co, f)) for f in FIELDS)
        assert got == ref, (self.name, self.steps, meas, dd, got, ref)
        assert _state(self.new) == _state(self.old), (self.name, self.steps)
        assert self.sol_new == self.sol_old, (self.name, self.steps)
        self.sol_new.clear()
        self.sol_old.clear()
        self.steps += 1
        return cn


def _states(rng, st, n: int):
    """In-range states (uniform, corners of the accepted box every other one), low speeds,
    states just outside the box and non-finite measurements."""
    lim = (st.max_abs_vx, st.max_abs_vy, st.max_abs_r, st.max_abs_delta)
    for k in range(n):
        kind = k % 10
        if kind in (0, 2, 4):
            x = [float(rng.choice([-1.0, 1.0])) * m for m in lim]
        else:
            x = [rng.uniform(-m, m) for m in lim]
        x[0] = abs(x[0])
        if kind == 6:
            x[0] = rng.uniform(0.0, 2.0 * st.vx_min)  # low speed (pass-through) and just above
        elif kind == 8:
            j = int(rng.integers(4))
            x[j] = float(rng.choice([math.nan, math.inf, 1.01 * lim[j] + 1e-3]))
        yield x


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_per_step_results_are_those_of_the_old_code(name: str) -> None:
    print(f"seed {SEED}, settings {name}: {SETTINGS[name]}")
    pair = _Pair(name)
    amp = math.radians(10.0)
    from gcmpc_fmu.vehicle import TireScales

    run_closed_loop(pair, lambda t: amp * math.sin(math.pi * t), 8.0, 10.0,
                    ax_cmd=lambda t: 1.0, scales=TireScales(**CORNER))
    assert pair.steps == 400
    rng = np.random.default_rng(SEED)
    pair.reset()
    n = 600
    for x in _states(rng, pair.new.settings, n):
        pair.step(VehicleMeasurement(0.0, x[0], x[1], x[2]), x[3])
    assert pair.steps == 400 + n
    # the states reached the paths in question: solves, switches, the rate bound's steps
    assert pair.new.reasons.get("invalid-measurement", 0) > 0
    assert pair.new.rate_stats["steps"] > 0


def test_active_set_flags_are_those_of_the_old_code() -> None:
    """DAQP's working-set flags from random multipliers (zeros, both signs, NaN, -0.0, at and
    near the soft rows' weight) on a design's backend, soft and hard."""
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    ctl = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    mpc = ctl._mpc(ctl.schedule.select(20.0, 0.0))
    b = mpc.backend_of("daqp")
    assert b._soft_w is not None
    n = b.sense.size
    wmax = float(np.max(b._w))
    for k in range(3000):
        lam = rng.standard_normal(n) * (rng.random(n) < 0.3) * wmax * rng.choice([0.3, 1.0, 3.0])
        for val in (math.nan, -0.0, wmax, -wmax, np.nextafter(wmax, 2 * wmax)):
            lam[rng.random(n) < 0.03] = val
        b._lam = lam
        got, ref = b.active_set(), _old_active_set(b)
        assert got.dtype == ref.dtype == np.int32 and np.array_equal(got, ref), k
        soft_w = b._soft_w
        b._soft_w = None  # a backend without soft rows
        try:
            assert np.array_equal(b.active_set(), _old_active_set(b)), k
        finally:
            b._soft_w = soft_w
    b._lam = None
    assert b.active_set() is None


def test_solve_inputs_errors_and_edge_cases_are_those_of_the_old_code() -> None:
    """The library's solve on bad and edge inputs (NaN / inf state, NaN and infinite bounds,
    bad u_prev / du_max, wrong sizes, lists, entries whose squares overflow): the same error
    (type and message) or the same Solution as the reference ``_solve_on`` / ``_inputs``,
    although the new path tests finiteness once for all inputs and the old one per input."""
    from gcmpc_fmu.gcmpc import GCMPC

    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    ctl = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    gp = ctl.schedule.select(20.0, 0.0)
    new = GCMPC.from_design(gp.design, ctl._lib)
    old = GCMPC.from_design(gp.design, ctl._lib)
    for name in ("_check_x0", "_check_du_max", "_inputs", "_solve_on", "_finish"):
        setattr(old, name, types.MethodType(globals()[f"_old_{name.lstrip('_')}"], old))
    for form in old._forms.values():
        form.update = types.MethodType(_old_update, form)
        form.solved = types.MethodType(_old_solved, form)
    o0 = gp.constraints.o_at(20.0, 0.4)
    x_ok = np.array([0.1, 0.02, 0.01, 0.2, 0.05, 1.0])
    cases = []
    for bad in (math.nan, math.inf, -math.inf, 1e200):
        for j in (0, 3, 5):
            x = x_ok.copy()
            x[j] = bad
            cases.append(dict(x0=x, o=o0, u_prev=[0.3], du_max=[0.2]))
    for bad in (math.nan, math.inf, -math.inf, 1e200):
        o = o0.copy()
        o[int(rng.integers(o.size))] = bad
        cases.append(dict(x0=x_ok, o=o, u_prev=[0.3], du_max=[0.2]))
    for up in ([math.nan], [math.inf], [1e200], [0.3, 0.1], 0.3, None):
        cases.append(dict(x0=x_ok, o=o0, u_prev=up, du_max=[0.2]))
        cases.append(dict(x0=x_ok, o=o0, u_prev=up, du_max=None))
    for dm in ([-0.1], [math.nan], [math.inf], [0.0], 0.2, [0.2, 0.1], [1e200]):
        cases.append(dict(x0=x_ok, o=o0, u_prev=[0.3], du_max=dm))
    cases += [dict(x0=list(x_ok), o=list(o0), u_prev=[0.3], du_max=[0.2]),
              dict(x0=x_ok[:5], o=o0, u_prev=[0.3], du_max=[0.2]),
              dict(x0=x_ok, o=o0[:-1], u_prev=[0.3], du_max=[0.2]),
              dict(x0=x_ok, o=None, u_prev=None, du_max=None),
              dict(x0=x_ok * 1e3, o=o0, u_prev=[50.0], du_max=[0.01])]
    for k in range(40):  # random in-range states, with and without the rate bound
        x = x_ok * rng.uniform(-8.0, 8.0, 6)
        x[5] = 1.0
        cases.append(dict(x0=x, o=o0, u_prev=[rng.uniform(-3, 3)],
                          du_max=[rng.uniform(0, 1)] if k % 2 else None))
    kinds = {"raised": 0, "solved": 0}
    for k, c in enumerate(cases):
        out = []
        for mpc in (new, old):
            try:
                with np.errstate(all="ignore"):  # (the overflowing cases warn on both paths)
                    s = mpc.solve(**c)
                out.append(tuple(_r(v) for v in (s.status, s.u, s.cost_bound, s.slack,
                                                 s.du_slack, s.reason, s.info, s.phi, s.v,
                                                 s.margins, s.slacks, s.iterations)))
            except Exception as exc:  # compared, not handled
                out.append((type(exc).__name__, str(exc)))
        assert out[0] == out[1], (k, c, out)
        kinds["raised" if len(out[0]) == 2 else "solved"] += 1
    print(kinds)
    assert kinds["raised"] >= 10 and kinds["solved"] >= 40


def test_envelope_bounds_are_those_of_the_old_code() -> None:
    """``EnvelopeConstraints.raw_o`` (which no longer builds the bounds record) against the
    reference copy: every grid design's rows, with and without the slip window, at random
    speeds and speed ranges (0 and NaN included)."""
    import dataclasses

    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    ctl = make_controller("gcmpc", deadline=None, **C_SETTINGS)
    conss = [gp.constraints for row in ctl.schedule.points for gp in row]
    conss += [dataclasses.replace(c, window=(-0.05, 0.04)) for c in conss[:3]]
    conss += [dataclasses.replace(c, window=(0.01, 0.06)) for c in conss[:3]]
    for k in range(4000):
        c = conss[k % len(conss)]
        vx = float(rng.uniform(0.5, 60.0))
        dv = float(rng.choice([0.0, math.nan, -1.0, rng.uniform(0.0, 3.0), 2.0 * vx]))
        got, ref = c.raw_o(vx, dv), _old_raw_o(c, vx, dv)
        assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes(), (k, vx, dv)
        if c.window is None:  # (the window copies above keep the design's 6 row scales)
            assert c.o_at(vx, dv).tobytes() == (ref / c.row_scale).tobytes()
