"""The exporter: a designed DAS controller's online data as C data (one function reads it).

:func:`export_controller` takes a :class:`gcmpc_fmu.das.GCMPCController` (the Python objects the
controller builds: its gain schedule, every design's DAQP problem as the "daqp" backend sets it
up, the condensed data the solution check and the cost bound read, the front tire's tables, the
rate table, the driver-reference table) and returns :class:`ControllerData`: named numpy arrays
and scalars, nothing recomputed. :func:`emit_c` writes them as C99 initializers of the structs
in ``c/gcmpc_das_data.h``. The C per-step algorithm (``c/gcmpc_das.c``) consumes exactly these
arrays; a change of the Python per-step math therefore changes either the exported data or the
step, and ``tests/test_controller_fmu.py`` (C against Python, step by step) fails.

Scope (refused with a ``ValueError`` naming it): one input (m = 1), the "daqp" backend with
DAQP's native soft rows, no blend bands, no backup solver (``backup=None``,
:data:`C_SETTINGS`: the Python backup re-solves a failed DAQP step with Clarabel; the C
controller takes the saturated fallback there), ``front_angle`` "mid-step" or "start", any
``ax_max``, the additive channel's constant margins (``b0``), ``terminal="none"``, a rate
limit (``rate_fraction`` set) or none, either ``qp_norm`` ("1-norm" or "polygon": the C step
reads the epigraphs' norm-bound rows as data and its switch warm start takes each epigraph
block as ``nsig / nt`` rows, whatever they are; ``tests/test_controller_fmu_polygon.py``).

Units as in the Python controller: SI, ISO 8855; the QP in the designs' scaled units
(input u = Fyf / force_scale).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcmpc_fmu import das, steering_limits
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.gcmpc.backend_daqp import PIVOT_TOL, screen_settings
from gcmpc_fmu.gcmpc.condensed import O_CLIP
from gcmpc_fmu.gcmpc.time_limits import TIME_LIMIT_FLOOR

__all__ = ["C_SETTINGS", "ControllerData", "emit_c", "export_controller", "over_c_settings",
           "token_of"]

DAQP_INF = 1e30  # DAQP's infinity (the backend's _INF)
RUNTIME_DEFAULTS = ("deadline", "deadline_on")  # settable at run time, not in the digest
# the DasSettings values the C step implements where it does not implement them all (a
# controller with another value is refused by name): no backup solver, no terminal set (its
# extra rows are not checked against the C step)
C_SETTINGS: dict[str, Any] = {"backup": None, "terminal": "none"}


def over_c_settings(settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """:data:`C_SETTINGS` with ``settings`` merged in (e.g. ``{"horizon": 7}``); a ValueError
    naming the keys of C_SETTINGS that ``settings`` gives another value (the C step implements
    those values only), before any design is computed (:func:`export_controller` would refuse
    the controller too, after)."""
    settings = dict(settings or {})
    clash = sorted(k for k, v in C_SETTINGS.items() if k in settings and settings[k] != v)
    if clash:
        raise ValueError(f"{clash} are not available in the C controller: it implements "
                         f"{ {k: C_SETTINGS[k] for k in clash} } only (the Python controller "
                         "'gcmpc' has them)")
    return {**settings, **C_SETTINGS}


@dataclass
class ControllerData:
    """The exported online data: ``scalars`` {name: float|int}, ``arrays`` {name: ndarray}
    (global), ``designs`` one {name: ndarray|int} per feasible grid design (index = C design
    index), ``strings`` {name: str} for the model description."""

    scalars: dict[str, float | int] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    designs: list[dict[str, Any]] = field(default_factory=list)
    strings: dict[str, str] = field(default_factory=dict)

    def digest(self) -> str:
        """SHA-256 of every exported number (the data's fingerprint) except the compute
        budget's default (a run-time parameter of the C controller and of the FMU)."""
        h = hashlib.sha256()
        for k in sorted(set(self.scalars) - set(RUNTIME_DEFAULTS)):
            h.update(f"{k}={self.scalars[k]!r};".encode())
        for k in sorted(self.arrays):
            h.update(k.encode())
            h.update(np.ascontiguousarray(self.arrays[k]).tobytes())
        for d in self.designs:
            for k in sorted(d):
                h.update(k.encode())
                h.update(np.ascontiguousarray(np.asarray(d[k])).tobytes())
        return h.hexdigest()


def _refuse(msg: str) -> None:
    raise ValueError(f"controller export: {msg}")


def export_controller(ctrl: das.GCMPCController) -> ControllerData:
    """The per-design online data of ``ctrl`` (prepared here) for the C controller."""
    if not isinstance(ctrl, das.GCMPCController):
        _refuse(f"needs a GCMPCController, got {type(ctrl).__name__}")
    st, spec, sched = ctrl.settings, ctrl.spec, ctrl.schedule
    if st.backend != "daqp":
        _refuse(f"backend {st.backend!r}: the C controller solves with DAQP only")
    if st.blend_vx > 0 or st.blend_alpha_deg > 0:
        _refuse("blend bands are not exported (blend_vx = blend_alpha_deg = 0 only)")
    if st.front_angle not in ("mid-step", "start"):
        _refuse(f"front_angle={st.front_angle!r} is not mirrored in C ('mid-step', 'start')")
    if st.actuator_tau is not None:  # the actuator-aware command (issue #14) is Python-only
        _refuse(f"actuator_tau={st.actuator_tau!r} is not mirrored in C (None only)")
    if st.qp_norm not in ("1-norm", "polygon"):  # both compared (test_controller_fmu_polygon)
        _refuse(f"qp_norm={st.qp_norm!r} is not mirrored in C ('1-norm', 'polygon')")
    if st.switch_rule != "nearest":  # the C step has no hold rule: it always takes the nearest
        _refuse(f"switch_rule={st.switch_rule!r} is not mirrored in C ('nearest' only)")
    for k, v in C_SETTINGS.items():
        if getattr(st, k) != v:
            _refuse(f"{k}={getattr(st, k)!r} is not mirrored in C (it implements {k}={v!r} "
                    f"only: make_controller('gcmpc', **C_SETTINGS))")
    ctrl.prepare()
    out = ControllerData()
    # ---- schedule: grids and the nearest-feasible table -----------------------------------
    feas: list[Any] = []
    index: dict[int, int] = {}
    for row in sched.points:
        for gp in row:
            if gp.design is not None:
                index[id(gp)] = len(feas)
                feas.append(gp)
    ni, nj = len(sched.points), len(sched.points[0])
    nearest = np.array([[index[id(sched._nearest(i, j))] for j in range(nj)] for i in range(ni)],
                       dtype=np.int32)
    gv, ga = sched._grid_lists()
    out.arrays["vx_grid"] = np.array(gv)
    out.arrays["alpha_grid"] = np.array(ga)
    out.arrays["nearest"] = nearest.ravel()
    # ---- the front tire: F_bar table and its inverse on the monotone branch -----------------
    fr = ctrl.front
    out.arrays["tire_alpha"] = np.asarray(fr.alpha, dtype=float)
    out.arrays["tire_F_bar"] = 0.5 * (fr.F_sup + fr.F_inf)  # exactly what F_bar interpolates
    out.arrays["inv_force"] = np.asarray(fr._inv_force, dtype=float)
    out.arrays["inv_alpha"] = np.asarray(fr._inv_alpha, dtype=float)
    out.scalars["F_bar_max"] = float(fr.F_bar_max)
    out.scalars["alpha_inv_max"] = float(fr.alpha_inv_max)
    # ---- rate limit, ranges, vehicle geometry ---------------------------------------------
    p = spec.params
    out.scalars.update(
        a=float(p.a), b=float(p.b), g=float(p.g), Ts=float(spec.Ts),
        force_scale=float(spec.force_scale), vx_min=float(st.vx_min),
        rate_on=int(st.rate_fraction is not None),
        rate_fraction=float(st.rate_fraction or 0.0),
        front_mid=int(st.front_angle == "mid-step"),
        dv=float(ctrl._dv),
        max_abs_vx=float(st.max_abs_vx), max_abs_vy=float(st.max_abs_vy),
        max_abs_r=float(st.max_abs_r), max_abs_delta=float(st.max_abs_delta),
        angle_max=float(steering_limits.ANGLE_MAX), vx_ref_max=float(ctrl._vx_ref_max),
        o_clip=float(O_CLIP), daqp_inf=DAQP_INF,
        deadline=float(st.deadline) if st.deadline is not None else 0.0,
        deadline_on=int(st.deadline is not None),
        cost_scale=float(ctrl._cost_scale),
        feas_tol=float(ctrl._lib.feas_tol),
        du_weight=float(ctrl._lib.du_weight),
    )
    out.arrays["rate_vx"] = np.array(st.rate_vx)
    out.arrays["rate_max"] = np.array(st.rate_max)
    daqp_opts = dict(ctrl._lib.options_of("daqp"))
    daqp_opts.pop("library", None)  # the Python side's DAQP build (CDaqpModel): not C data
    bad = sorted(set(daqp_opts) - {"iter_limit", "time_limit", "pivot_tol", "screen_keep",
                                    "screen_slack"})
    if bad:
        _refuse(f"DAQP options {bad} are not exported (iter_limit, time_limit, pivot_tol, "
                "screen_keep, screen_slack only)")
    out.scalars["iter_limit"] = int(daqp_opts.get("iter_limit", 0))
    # the backend's pivot tolerance (backend_daqp.PIVOT_TOL unless set): bounds an iteration's work
    out.scalars["pivot_tol"] = float(daqp_opts.get("pivot_tol", PIVOT_TOL))
    # the backend's row screening (backend_daqp.screen_settings: the one validation)
    keep, slack = screen_settings(daqp_opts)
    out.scalars["screen_keep"] = keep
    out.scalars["screen_slack"] = slack
    # DAQP's time limit as a fraction of the deadline on each clock: the Python rule
    # (DasSettings.library_settings) evaluated at a 1 s deadline; the C controller applies it
    # to the deadline it is given at run time
    for clock in ("cpu", "wall"):
        unit = dataclasses.replace(st, deadline=1.0, deadline_clock=clock)
        lib = unit.library_settings(float(ctrl._lib.du_weight))
        out.scalars[f"time_limit_{clock}"] = float(lib.options_of("daqp").get("time_limit", 0.0))
    # the second solve's deadline rule (time_limits.second_solve_limit with das' instants), as
    # fractions of the deadline (DasSettings.backup_room / solvers_room at a 1 s deadline): the
    # cold restart starts only before (1 - restart_room) D after the step's start, its limit
    # cut to end at solvers_end D after it
    unit = dataclasses.replace(st, deadline=1.0)
    out.scalars["restart_room"] = float(unit.backup_room)
    out.scalars["solvers_end"] = float(unit.solvers_room)
    out.scalars["time_limit_floor"] = float(TIME_LIMIT_FLOOR)
    # ---- driver-reference model, tabulated at 1 cm/s as the controller's cache -------------
    k_lo, k_hi = round(st.vx_min * 100), round(ctrl._vx_ref_max * 100)
    if k_lo > k_hi:
        raise ValueError(f"vx_min = {st.vx_min:g} m/s is above the schedule's top speed "
                         f"{ctrl._vx_ref_max:g} m/s: the controller would never assist")
    ref = np.zeros((k_hi - k_lo + 1, 6))
    for k in range(k_lo, k_hi + 1):
        f00, f01, g0, f10, f11, g1 = ctrl._reference_coefficients(k / 100.0, in_step=False)
        ref[k - k_lo] = [f00, f01, f10, f11, g0, g1]
    out.scalars["ref_k0"] = int(k_lo)
    out.arrays["ref_table"] = ref.ravel()
    # ---- status and reason codes (the DBC's vocabulary, das.REASONS) ------------------------
    S = vocabulary.SolverStatus
    for name in ("OPTIMAL", "SOFT", "INFEASIBLE", "FALLBACK", "PASSTHROUGH_LOW_SPEED"):
        out.scalars[f"status_{name.lower()}"] = int(getattr(S, name))
    out.strings["reasons"] = ",".join(das.REASONS)
    # ---- every feasible design's online problem -------------------------------------------
    for gp in feas:
        out.designs.append(_export_design(ctrl, gp))
    shapes = {(d["nx"], d["mr"]) for d in out.designs}
    out.scalars["n_designs"] = len(feas)
    out.scalars["same_shape"] = int(len(shapes) == 1)
    out.strings["schedule_key"] = spec.key()
    out.strings["data_sha256"] = out.digest()
    return out


def _export_design(ctrl: das.GCMPCController, gp: Any) -> dict[str, Any]:
    mpc = ctrl._mpc(gp)
    b = mpc.backend_of("daqp")
    form, cd, d = b.form, mpc.cd, mpc.design
    if cd.m != 1:
        _refuse(f"m = {cd.m}: one input only")
    if b._ns or (form.soft and not b._soft):
        _refuse("explicit slack variables (native_soft=False) are not exported")
    T = cd.T
    if np.count_nonzero(T - np.diag(np.diag(T))):
        _refuse("T is not diagonal")
    cons = gp.constraints
    rows = mpc._input_rows
    nrm = cons.row_scale.size
    win = cons.window
    e: dict[str, Any] = dict(
        nv=cd.nv, nt=cd.nt, nsd=form.nsd, nx=b._nx, nrows=form.nrows, nsig=form.nsig,
        ndu=form.ndu, mr=b.A.shape[0], N=cd.N, q=mpc._q, n=cd.n, nr=nrm,
        soft=int(b._soft), n_in=int(rows.size),
        H=b.H.ravel(), A=b.A.ravel(), f0=form.f0.copy(), blo=b.blo.copy(),
        sense=b.sense.astype(np.int32),
        rho=b._rho.copy() if b._soft else np.zeros(0),
        wsoft=b._w.copy() if b._soft else np.zeros(0),
        rows_i=cd.rows_i.astype(np.int32), rs=cd.rs.copy(), Cx=cd.Cx.ravel(),
        neg_SX=form._neg_SX.ravel(), du_lin_coef=float(form._du_lin_coef[0, 0]),
        K0=d.K[0][0].copy(), inv_tn=form._inv_tn.copy(), tn0=float(form.tn[0]),
        Dg=form.Dg.ravel(), Dp=form.Dp[:, 0].copy(), Dj=form.Dj.astype(np.int32),
        T_diag=np.diag(T).copy(), Cw=cd.Cw.ravel(), coef_rs=mpc._coef_rs.ravel(),
        Yx=mpc._Yx.ravel(), Yv=mpc._Yv.ravel(), P0=mpc._P0.ravel(),
        cost_coef=mpc._cost_coef.ravel(),
        in_rows=rows.astype(np.int32), in_a=d.Mu[rows, 0].copy(),
        row_scale=cons.row_scale.copy(), alpha_r_max=float(cons.alpha_r_max),
        mu_min=float(cons.mu_min), Fyf_max=float(cons.Fyf_max),
        r_factor=_r_factor(cons), window_on=int(win is not None),
        win_lo=float(win[0]) if win is not None else 0.0,
        win_hi=float(win[1]) if win is not None else 0.0,
        o_extra=cd.o_extra.copy(), b0=form.b0.copy(),
        F3=np.asarray(d.system.F[3], dtype=float).copy(),
        F4=np.asarray(d.system.F[4], dtype=float).copy(),
        G3=float(d.system.G[3, 0]), G4=float(d.system.G[4, 0]),
    )
    if form.b0.size != form.nrows + form.nsig + form.ndu:
        _refuse("unexpected size of the constant right-hand side b0")
    if form.kind != "qp" or mpc._has_extra != bool(cd.o_extra.size):
        _refuse("unexpected formulation")
    if nrm != (8 if win is not None else 6):
        _refuse(f"{nrm} envelope rows: the C bounds know 6 (+2 window rows)")
    return e


def _r_factor(cons: Any) -> float:
    """The factor yaw_rate_limit multiplies mu g / vx by (1 for "sustainable")."""
    if cons.r_max_form == "sustainable":
        return 1.0
    p = cons.params
    a, b = p.a, p.b
    return (a * b + max(a, b) ** 2) / (min(a, b) * (a + b))


def token_of(data: ControllerData) -> str:
    """The FMUs' GUID / instantiationToken: the data's SHA-256 in GUID form."""
    h = data.strings["data_sha256"]
    return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


# ---- C emission ---------------------------------------------------------------------------

def _num(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return float(x).hex()  # exact (C99 hexadecimal floating constant)


def _arr(name: str, a: np.ndarray, ctype: str = "double") -> str:
    a = np.asarray(a).ravel()
    if a.size == 0:
        return f"static const {ctype} {name}[1] = {{0}};\n"
    if ctype == "double":
        body = ",".join(_num(float(v)) for v in a)
    else:
        body = ",".join(str(int(v)) for v in a)
    return f"static const {ctype} {name}[{a.size}] = {{{body}}};\n"


_INT_ARRAYS = {"nearest", "sense", "rows_i", "Dj", "in_rows"}
_DESIGN_INTS = ("nv", "nt", "nsd", "nx", "nrows", "nsig", "ndu", "mr", "N", "q", "n", "nr",
                "soft", "window_on", "n_in")
_DESIGN_SCALARS = ("du_lin_coef", "tn0", "alpha_r_max", "mu_min", "Fyf_max", "r_factor",
                   "win_lo", "win_hi", "G3", "G4")


def emit_c(data: ControllerData, name: str = "GCMPC_DAS_DATA") -> str:
    """C99 source defining ``const gcmpc_das_data <name>`` (see ``c/gcmpc_das_data.h``)."""
    parts = ["/* Generated by fmu_build.controller.export from a designed schedule: do not edit.\n"
             f" * schedule key {data.strings['schedule_key']}\n"
             f" * data sha256 {data.strings['data_sha256']} */\n",
             "#include <math.h>\n#include \"gcmpc_das_data.h\"\n\n"]
    for k, a in data.arrays.items():
        parts.append(_arr(f"g_{k}", a, "int" if k in _INT_ARRAYS else "double"))
    design_inits = []
    for i, dsg in enumerate(data.designs):
        fields = []
        for k, v in dsg.items():
            if k in _DESIGN_INTS:
                fields.append(f".{k} = {int(v)}")
            elif k in _DESIGN_SCALARS:
                fields.append(f".{k} = {_num(float(v))}")
            elif isinstance(v, np.ndarray):
                ct = "int" if k in _INT_ARRAYS else "double"
                parts.append(_arr(f"d{i}_{k}", v, ct))
                fields.append(f".{k} = d{i}_{k}")
        design_inits.append("  {" + ", ".join(fields) + "}")
    parts.append("static const gcmpc_das_design g_designs[] = {\n" + ",\n".join(design_inits)
                 + "\n};\n\n")
    sc = data.scalars
    top = [f".n_designs = {len(data.designs)}", ".designs = g_designs",
           f".n_vx = {data.arrays['vx_grid'].size}", f".n_alpha = {data.arrays['alpha_grid'].size}",
           f".n_tire = {data.arrays['tire_alpha'].size}",
           f".n_inv = {data.arrays['inv_force'].size}",
           f".n_rate = {data.arrays['rate_vx'].size}",
           f".n_ref = {data.arrays['ref_table'].size // 6}"]
    for k in data.arrays:
        top.append(f".{k} = g_{k}")
    for k, v in sc.items():
        if k in ("n_designs",):
            continue
        top.append(f".{k} = {int(v)}" if isinstance(v, int) else f".{k} = {_num(float(v))}")
    top.append(f".schedule_key = \"{data.strings['schedule_key']}\"")
    top.append(f".data_sha256 = \"{data.strings['data_sha256']}\"")
    top.append(f".token = \"{token_of(data)}\"")
    parts.append(f"const gcmpc_das_data {name} = {{\n  " + ",\n  ".join(top) + "\n};\n")
    return "".join(parts)
