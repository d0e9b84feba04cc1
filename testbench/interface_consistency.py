"""Kinematic consistency of a plant's outputs as the plant interface maps them.

The bench works in ISO 8855 (x forward, y left, z up; yaw rate, heading and road-wheel angle
positive counter-clockwise / to the left) and SI. A plant interface can flip the sign or change
the unit of every role on its own, so a half-done mapping (an FMU whose yaw axis is SAE, mapped
with ``r ... sign = -1`` while its ``vy``, ``alpha_r``, ``beta`` and ``ay`` are left as they are)
passes every check of the variables' names, types and units, and the run "completes" with the
controller fighting a yaw rate of the wrong sign. The plant's own outputs give that away: several
of them are tied to each other by kinematics, whatever the plant's tires, mass or solver. This
module checks those ties at every communication point of a run (a few ``math`` calls per step)
and stops the run with an :class:`~testbench.plant_interface.InterfaceError` that names the
identity, the roles, the numbers and, where one exists, the single sign flip that would make the
identity hold. A failing slip or pose identity is reported ``GRACE_S`` = 0.2 s after its first
failure (at the latest at the run's last step): a role is named only if its flip makes the
identity hold on every step of that time, which tells a sign error from a wrong ``[vehicle]``
geometry or unit (at a single step a wrong ``b`` can look like a flipped ``alpha_r``). The
initial state, the ``ay`` window and the steering are reported at once.

The identities (each one only when every role it needs is bound; ``a``, ``b`` are the CG-to-axle
distances of the run's vehicle, i.e. the interface's ``[vehicle]``):

=============  =====================================================================  ==========
name           identity (ISO 8855, SI)                                                 kind
=============  =====================================================================  ==========
initial state  ``vx, vy, r`` at the first output = the ``vx0, vy0, r0`` the bench set  t0
beta           ``beta = atan(vy / vx)``                                                each step
alpha_r        ``alpha_r = atan((vy - b r) / vx)``                                     each step
alpha_f        ``alpha_f = atan((vy + a r) / vx) - delta``                             each step
psi            ``psi(t+h) - psi(t) = h (r(t) + r(t+h)) / 2``                           each step
X, Y           ``dX/dt = vx cos psi - vy sin psi``, ``dY/dt = vx sin psi + vy cos psi``  each step
               (trapezoid over the step, like psi)
ay             ``vy(t+T) - vy(t) = int (ay - vx r) dt`` over a window of ``T = 0.2 s``   window
steering       the wheel turns the way it is commanded: ``sum delta(t+h) u(t)`` over the run
               is not negative (``u`` the steering input held over the step)             run
=============  =====================================================================  ==========

A step passes an identity when ``|lhs - rhs| <= abs_tol + rel_tol * scale``, ``scale`` the sum
of the magnitudes of the identity's terms (e.g. ``|alpha_r| + |vy|/vx + b|r|/vx``). A sign error
in one role turns its term ``t`` into ``-t`` and the residual into ``2|t|``, i.e. up to the
whole scale; a mismatch of the kinematics alone stays far below it. Below ``V_CHECK`` = 5 m/s
nothing is checked: the slip angles and the sideslip of a plant use its own low-speed
regularization there (the bundled ones divide by ``max(vx, vx_min)``, ``vx_min`` = 1 m/s).

Tolerances, and why they hold for the bundled plants (figures: ``docs/plants.md``, last section):

- ``beta``, ``alpha_r``, ``alpha_f``: ``abs_tol`` 1e-3 rad, ``rel_tol`` 0.1. SingleTrack computes
  exactly these formulas (residual ~1e-16). TwoTrack's axle slip is the mean of its two wheels',
  ``atan(u / (vx -+ r t/2))``: the mean differs from the single-track ``atan(u / vx)`` by at most
  ``rho^2 / (1 - rho^2)`` of ``|atan(u / vx)|``, ``rho = |r| t / (2 vx)`` (second order: the
  first-order terms of the two wheels cancel); with the bundled track 1.5 m and ``vx >= 5 m/s``
  that is below 0.1 up to ``|r| = 2 rad/s``, and below 2e-3 at the yaw rates the bundled
  maneuvers reach (measured: 7e-4 of the scale). Its front wheels steer by the same ``delta``.
  ``beta`` is ``atan2(vy, max(vx, vx_min))`` in both.
- ``psi``, ``X``, ``Y``: ``abs_tol`` = 5e-3 rad/s x h resp. 0.05 m/s x h, ``rel_tol`` 0.1. These
  are the planar kinematics every vehicle model integrates; the trapezoid's own error over a
  20 ms step is ``h^3/12`` times the second derivative of the rate (measured: 4e-5 rad, 6e-5 m).
- ``ay``: ``rel_tol`` 0.5 over a 0.2 s window with a mean ``|ay| + |vx r|`` of at least
  0.5 m/s^2, and only after the identity failed on 0.2 s of consecutive windows. ``ay`` is the
  body's lateral acceleration at the CG (``dvy/dt + vx r``, exact in both plants), but an input
  that changes at a communication point makes ``ay`` jump there (the SingleTrack's front force
  follows the steering without lag) and the trapezoid over the step misses half the jump; over a
  window those errors of opposite signs mostly cancel (measured: at most 0.15 of the scale, i.e.
  0.3 of the tolerance; a
  sign error in ``ay`` or ``r`` gives up to 1). A single large jump late in one window can still
  reach the tolerance, which is why a failure must last 0.2 s.
- ``steering``: no tolerance; a lag or a rate limit of the actuator (TwoTrack: 50 ms, 1 rad/s)
  lowers the gain (measured 0.70-0.98) but cannot reverse it. Judged once the command's energy
  ``sum u^2 h`` reached ``(0.01 rad)^2 x 0.5 s``.
- initial state: 1e-6 + 1e-3 of the value (an FMU starts at the state it is given).

An interface whose ``[vehicle]`` ``a``, ``b`` are not the plant's fails the slip identities by
``|db| |r| / vx``: refused from an error of ``b`` of about 20-25 % on the slalom and the sine
with dwell (a smaller one passes: this is a check of signs and units, not an identification of
the geometry); the message then says that no sign flip explains it.

A plant whose outputs are correct but follow another convention than these identities (a sensor
``ay`` away from the CG, a transient tire whose slip lags the kinematic one by more than the
tolerance) is not a half-done mapping, but is refused the same way: the message says which
identity and by how much; such a plant needs an interface that maps it to what the roles mean.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from testbench.plant_interface import InterfaceError

V_CHECK = 5.0  # m/s: the identities are checked at vx >= V_CHECK only
SLIP_ABS, SLIP_REL = 1e-3, 0.1  # rad, -: beta, alpha_r, alpha_f
POSE_RATE_ABS = {"psi": 5e-3, "X": 0.05, "Y": 0.05}  # rad/s, m/s (times h: per step)
POSE_REL = 0.1
AY_WINDOW_S, AY_REL, AY_FLOOR = 0.2, 0.5, 0.5  # s, -, m/s^2 (mean |ay| + |vx r| of a window)
STEER_ENERGY = 0.01 ** 2 * 0.5  # rad^2 s: the steering check is judged from here on
INIT_ABS, INIT_REL = 1e-6, 1e-3
# the ay window names a role as the likely cause when, with that role's sign flipped, it holds
# within this fraction of its tolerance (and every slip identity holds): a true flip leaves the
# bundled plants' own residual (at most 0.3 of the tolerance); the slip and pose identities
# decide over the GRACE_S after their first failure instead (a single step can mislead: with a
# wrong [vehicle] b, alpha_r of the opposite sign fits some steps by chance)
AY_HINT = 0.6
GRACE_S = 0.2  # s: a failing slip or pose identity is reported this long after it first failed

_UNITS = {"vx": "m/s", "vy": "m/s", "r": "rad/s", "ay": "m/s2", "alpha_f": "rad",
          "alpha_r": "rad", "beta": "rad", "delta": "rad", "psi": "rad", "X": "m", "Y": "m",
          "steering": "rad"}


def _wrap(angle: float) -> float:
    """``angle`` in (-pi, pi] (a plant may wrap its heading)."""
    return math.atan2(math.sin(angle), math.cos(angle))


# algebraic identities: name -> (roles, formula, f(y, a, b) -> (lhs, rhs, scale))
def _beta(y: Mapping[str, float], a: float, b: float) -> tuple[float, float, float]:
    vx = y["vx"]
    return y["beta"], math.atan(y["vy"] / vx), abs(y["beta"]) + abs(y["vy"]) / vx


def _alpha_r(y: Mapping[str, float], a: float, b: float) -> tuple[float, float, float]:
    vx, vy, r = y["vx"], y["vy"], y["r"]
    return (y["alpha_r"], math.atan((vy - b * r) / vx),
            abs(y["alpha_r"]) + (abs(vy) + b * abs(r)) / vx)


def _alpha_f(y: Mapping[str, float], a: float, b: float) -> tuple[float, float, float]:
    vx, vy, r, d = y["vx"], y["vy"], y["r"], y["delta"]
    return (y["alpha_f"], math.atan((vy + a * r) / vx) - d,
            abs(y["alpha_f"]) + (abs(vy) + a * abs(r)) / vx + abs(d))


ALGEBRAIC: dict[str, tuple[tuple[str, ...], str, Callable[..., tuple[float, float, float]]]] = {
    "beta": (("vx", "vy", "beta"), "beta = atan(vy/vx)", _beta),
    "alpha_r": (("vx", "vy", "r", "alpha_r"), "alpha_r = atan((vy - b r)/vx)", _alpha_r),
    "alpha_f": (("vx", "vy", "r", "delta", "alpha_f"), "alpha_f = atan((vy + a r)/vx) - delta",
                _alpha_f),
}


# pose identities over one step (trapezoid): name -> (roles, formula, f(y0, y1, h))
def _psi(y0: Mapping[str, float], y1: Mapping[str, float], h: float
         ) -> tuple[float, float, float]:
    d = _wrap(y1["psi"] - y0["psi"])
    return d, 0.5 * h * (y0["r"] + y1["r"]), abs(d) + 0.5 * h * (abs(y0["r"]) + abs(y1["r"]))


def _xy(which: str) -> Callable[..., tuple[float, float, float]]:
    def f(y0: Mapping[str, float], y1: Mapping[str, float], h: float
          ) -> tuple[float, float, float]:
        rate = size = 0.0
        for y in (y0, y1):
            c, s = math.cos(y["psi"]), math.sin(y["psi"])
            u, v = (y["vx"] * c, -y["vy"] * s) if which == "X" else (y["vx"] * s, y["vy"] * c)
            rate += u + v
            size += abs(u) + abs(v)
        d = y1[which] - y0[which]
        return d, 0.5 * h * rate, abs(d) + 0.5 * h * size
    return f


POSE: dict[str, tuple[tuple[str, ...], str, Callable[..., tuple[float, float, float]]]] = {
    "psi": (("r", "psi"), "dpsi/dt = r", _psi),
    "X": (("vx", "vy", "psi", "X"), "dX/dt = vx cos(psi) - vy sin(psi)", _xy("X")),
    "Y": (("vx", "vy", "psi", "Y"), "dY/dt = vx sin(psi) + vy cos(psi)", _xy("Y")),
}
AY_ROLES = ("vx", "vy", "r", "ay")
AY_FORMULA = "vy(t+T) - vy(t) = integral of (ay - vx r) dt"


def _ay_window(ys: list[Mapping[str, float]], hs: list[float]) -> tuple[float, float, float,
                                                                        float]:
    """(lhs, rhs, scale, mean |ay| + |vx r|) of the ay identity over the samples ``ys``."""
    rhs = size = 0.0
    for y0, y1, h in zip(ys, ys[1:], hs, strict=False):
        rhs += 0.5 * h * ((y0["ay"] - y0["vx"] * y0["r"]) + (y1["ay"] - y1["vx"] * y1["r"]))
        size += 0.5 * h * (abs(y0["ay"]) + abs(y0["vx"] * y0["r"]) + abs(y1["ay"])
                           + abs(y1["vx"] * y1["r"]))
    lhs = ys[-1]["vy"] - ys[0]["vy"]
    return lhs, rhs, abs(lhs) + size, size / max(sum(hs), 1e-300)


class InterfaceConsistency:
    """The checks of one run: :meth:`start` with the role parameters the plant was started
    with, :meth:`command` with each steering input (SI), :meth:`check` with the outputs (SI, by
    role) at every communication point, in order, ``h`` the step that led to them.

    ``roles``: the plant's bound output roles; ``a``, ``b``: the vehicle's CG-to-axle distances
    [m]; ``where``: the interface, for the messages."""

    def __init__(self, roles: set[str] | frozenset[str] | list[str], a: float, b: float,
                 where: str = "the plant interface") -> None:
        self.roles = frozenset(roles)
        self.a, self.b, self.where = float(a), float(b), where
        self.algebraic = [n for n, (need, _, _) in ALGEBRAIC.items() if self.roles >= set(need)]
        self.pose = [n for n, (need, _, _) in POSE.items() if self.roles >= set(need)]
        self.ay = self.roles >= set(AY_ROLES)
        self.steering = "delta" in self.roles
        names = [*self.algebraic, *self.pose] + (["ay"] if self.ay else []) + (
            ["steering"] if self.steering else [])
        self.stats: dict[str, list[float]] = {n: [0, 0.0] for n in names}  # steps, max ratio
        self._alg = [(n, *ALGEBRAIC[n], self.stats[n]) for n in self.algebraic]
        self._pose = [(n, *POSE[n], self.stats[n]) for n in self.pose]
        self._init: dict[str, float] = {}
        self._prev: Mapping[str, float] | None = None
        self._t = 0.0
        # the ay window: (outputs, step that led to them, its trapezoid of ay - vx r, of
        # |ay| + |vx r|); the sums over the window's steps (the first entry's step not counted)
        self._window: deque[tuple[Mapping[str, float], float, float, float]] = deque()
        self._win_sums = [0.0, 0.0, 0.0]  # duration, rhs, size
        self._ay_failing = 0.0  # s of consecutive failing windows
        self._u: float | None = None  # the steering input (SI) held over the current step
        self._steer = [0.0, 0.0, 0.0]  # sum delta(t+h) u(t) h, sum u^2 h, sum delta^2 h
        self.initial_checked = False
        self.t_last = math.inf  # the time of the run's last outputs (a failure is raised there
        self._pending: dict[str, Any] | None = None  # at the latest)

    # inputs from the run
    def start(self, t0: float, role_parameters: Mapping[str, float]) -> None:
        self._t = t0
        self._init = {k: float(role_parameters[k + "0"]) for k in ("vx", "vy", "r")
                      if k + "0" in role_parameters}

    def command(self, steering: float) -> None:
        """The steering input (SI) set for the next step."""
        self._u = float(steering)

    def check(self, y: Mapping[str, float], h: float | None) -> None:
        """The identities at the outputs ``y`` reached by a step of ``h`` (None: the first
        outputs after the start). Raises :class:`InterfaceError` on a failure."""
        if h is None:
            self._initial(y)
        else:
            self._t += h
        vx = y["vx"]
        fast = math.isfinite(vx) and vx >= V_CHECK
        if fast:
            a, b = self.a, self.b
            for name, need, formula, f, st in self._alg:
                lhs, rhs, scale = f(y, a, b)
                err, tol = abs(lhs - rhs), SLIP_ABS + SLIP_REL * scale
                if err <= tol:
                    st[0] += 1
                    if err > st[1] * tol:
                        st[1] = err / tol
                elif math.isfinite(err + tol):  # (a non-finite output is the plant's failure,
                    st[0] += 1  # not the interface's: the bench names it elsewhere)
                    st[1] = max(st[1], err / tol)
                    self._fail(name, formula, need, y, (lhs, rhs, scale), SLIP_ABS, SLIP_REL,
                               lambda z, f=f: f(z, a, b))
        prev = self._prev
        if h is not None and prev is not None:
            if fast and prev["vx"] >= V_CHECK:
                for name, need, formula, g, st in self._pose:
                    lhs, rhs, scale = g(prev, y, h)
                    atol = POSE_RATE_ABS[name] * h
                    err, tol = abs(lhs - rhs), atol + POSE_REL * scale
                    if err <= tol:
                        st[0] += 1
                        if err > st[1] * tol:
                            st[1] = err / tol
                    elif math.isfinite(err + tol):
                        st[0] += 1
                        st[1] = max(st[1], err / tol)
                        self._fail(name, formula, need, y, (lhs, rhs, scale), atol, POSE_REL,
                                   lambda z, zp, g=g: g(zp, z, h), prev=prev)
            if self.ay:
                self._ay(y, h, fast)
            if self.steering and self._u is not None:
                self._steering(y, h)
        if self._pending is not None:
            self._follow(y, prev if h is not None else None)
        self._prev = y

    def summary(self) -> dict[str, Any]:
        """The checks made: per identity the steps judged and the largest residual in units of
        its tolerance (1 = at the tolerance)."""
        out: dict[str, Any] = {
            "identities": {n: {"steps": int(st[0]), "max_ratio": st[1]}
                           for n, st in self.stats.items()},
            "initial_state_checked": self.initial_checked,
            "not_exercised": [n for n, st in self.stats.items() if st[0] == 0],
        }
        if self.steering:
            num, den, _ = self._steer
            out["identities"]["steering"]["gain"] = num / den if den > 0 else None
        return out

    # the checks
    def _initial(self, y: Mapping[str, float]) -> None:
        problems = []
        for k, v0 in self._init.items():
            v = y.get(k)
            if v is None:
                continue
            self.initial_checked = True
            if abs(v - v0) > INIT_ABS + INIT_REL * abs(v0):
                hint = " (of the opposite sign: check the sign of the output or of the " \
                       "parameter)" if v0 != 0 and abs(v + v0) <= INIT_ABS + INIT_REL * abs(v0) \
                    else ""
                problems.append(f"output {k} = {v:.6g} {_UNITS[k]} at the start, but the bench "
                                f"set {k}0 = {v0:.6g} {_UNITS[k]}{hint}")
        if problems:
            raise InterfaceError(
                f"plant outputs inconsistent with the parameters through {self.where} at "
                f"t = {self._t:g} s: " + "; ".join(problems)
                + ". Check the unit and sign of these [outputs] and [parameters] entries.")

    def _fail(self, name: str, formula: str, need: tuple[str, ...], y: Mapping[str, float],
              parts: tuple[float, float, float], abs_tol: float, rel_tol: float,
              again: Callable[..., tuple[float, float, float]],
              prev: Mapping[str, float] | None = None) -> None:
        """Identity ``name`` fails at ``y`` (``parts``: its lhs, rhs and scale; ``again``: the
        identity at other values, to try each role's sign flip). The first failure is kept and
        the run goes on for ``GRACE_S`` (at most to its last step) to tell the causes apart:
        a role is named when its flip makes the identity hold on every step of that time."""
        pend = self._pending
        if pend is not None:
            if pend["name"] == name:
                pend["failing"] += 1
            else:
                pend["others"].add(name)
            return
        lhs, rhs, scale = parts
        err, tol = abs(lhs - rhs), abs_tol + rel_tol * scale
        values = ", ".join(f"{k} = {y[k]:.6g} {_UNITS[k]}" for k in need)
        if prev is not None:
            values += "; a step earlier: " + ", ".join(f"{k} = {prev[k]:.6g}" for k in need)
        geometry = {"alpha_r": f", b = {self.b:g} m", "alpha_f": f", a = {self.a:g} m"}
        self._pending = {
            "name": name, "t": self._t, "failing": 1, "steps": 0, "others": set(),
            "flips": [r for r in need if r != "vx"], "need": need, "again": again,
            "pose": prev is not None, "abs_tol": abs_tol, "rel_tol": rel_tol,
            "text": (name, formula, values + geometry.get(name, ""), lhs, rhs, err, tol,
                     abs_tol, rel_tol, scale),
        }

    def _follow(self, y: Mapping[str, float], prev: Mapping[str, float] | None) -> None:
        """One step of the grace time of a failure: drop the roles whose flip does not make
        the failing identity hold here; raise when the time is over."""
        pend = self._pending
        if y["vx"] >= V_CHECK and (not pend["pose"] or (prev is not None
                                                        and prev["vx"] >= V_CHECK)):
            pend["steps"] += 1
            keep = []
            for role in pend["flips"]:
                z = {**y, role: -y[role]}
                if pend["pose"]:
                    lz, rz, sz = pend["again"](z, {**prev, role: -prev[role]})
                else:
                    lz, rz, sz = pend["again"](z)
                if abs(lz - rz) <= pend["abs_tol"] + pend["rel_tol"] * sz and \
                        self._explains(role, y):
                    keep.append(role)
            pend["flips"] = keep
        if self._t < pend["t"] + GRACE_S - 1e-9 and self._t < self.t_last - 1e-9:
            return
        name, formula, values, lhs, rhs, err, tol, abs_tol, rel_tol, scale = pend["text"]
        flips = pend["flips"] if pend["steps"] > 0 else []
        also = (f" Until t = {self._t:g} s it failed on {pend['failing']} of {pend['steps']} "
                f"steps" + (f"; also failing: {', '.join(sorted(pend['others']))}"
                            if pend["others"] else "") + ".")
        raise InterfaceError(self._message(name, formula, values, lhs, rhs, err, tol, abs_tol,
                                           rel_tol, scale, flips, t=pend["t"]) + also)

    def _explains(self, role: str, y: Mapping[str, float]) -> bool:
        """Whether every slip / sideslip identity holds at ``y`` with ``role`` read with the
        opposite sign (``vx`` never: it is checked positive, against ``vx0``)."""
        if role == "vx":
            return False
        z = {**y, role: -y[role]}
        for name in self.algebraic:
            _, _, f = ALGEBRAIC[name]
            lhs, rhs, scale = f(z, self.a, self.b)
            if y["vx"] >= V_CHECK and abs(lhs - rhs) > SLIP_ABS + SLIP_REL * scale:
                return False
        return True

    def _message(self, name: str, formula: str, values: str, lhs: float, rhs: float,
                 err: float, tol: float, abs_tol: float, rel_tol: float, scale: float,
                 flips: list[str], t: float | None = None) -> str:
        if flips:
            cause = (f" It holds with {' or '.join(flips)} of the opposite sign (here and on "
                     f"every step of the next {GRACE_S:g} s): a sign in the "
                     f"interface is likely wrong (an SAE axis mapped only in part? ISO 8855: "
                     "y left, z up, yaw rate and steer positive to the left; every lateral "
                     "role of an SAE plant needs sign = -1).")
        else:
            cause = (" No single sign flip explains it: check the units and signs of these "
                     "roles in the interface and, for the slip angles, that the interface's "
                     "[vehicle] a, b are the plant's.")
        return (f"plant outputs are not kinematically consistent through {self.where} at "
                f"t = {self._t if t is None else t:g} s: {formula} fails ({name}): "
                f"{lhs:.6g} vs {rhs:.6g}, "
                f"|difference| {err:.3g} > tolerance {tol:.3g} ({abs_tol:g} + {rel_tol:g} x "
                f"{scale:.3g}); {values}.{cause}")

    def _ay(self, y: Mapping[str, float], h: float, fast: bool) -> None:
        win, sums = self._window, self._win_sums
        if not fast or self._prev["vx"] < V_CHECK:
            win.clear()
            sums[:] = [0.0, 0.0, 0.0]
            self._ay_failing = 0.0
            return
        y0 = self._prev
        f0, f1 = y0["ay"] - y0["vx"] * y0["r"], y["ay"] - y["vx"] * y["r"]
        m0 = abs(y0["ay"]) + abs(y0["vx"] * y0["r"])
        m1 = abs(y["ay"]) + abs(y["vx"] * y["r"])
        if not win:
            win.append((y0, 0.0, 0.0, 0.0))
        inc = (y, h, 0.5 * h * (f0 + f1), 0.5 * h * (m0 + m1))
        win.append(inc)
        sums[0] += h
        sums[1] += inc[2]
        sums[2] += inc[3]
        while len(win) > 2 and sums[0] - win[1][1] >= AY_WINDOW_S - 1e-9:
            win.popleft()  # the new first entry's step leaves the window
            _, h1, r1, m1_ = win[0]
            sums[0] -= h1
            sums[1] -= r1
            sums[2] -= m1_
        duration, rhs, size = sums
        if duration < AY_WINDOW_S - 1e-9:
            return
        lhs = y["vy"] - win[0][0]["vy"]
        scale, level = abs(lhs) + size, size / duration
        if level < AY_FLOOR:
            self._ay_failing = 0.0
            return
        err, tol = abs(lhs - rhs), AY_REL * scale
        if not math.isfinite(err + tol):
            return
        st = self.stats["ay"]
        st[0] += 1
        if err > st[1] * tol:
            st[1] = err / tol
        if err <= tol:
            self._ay_failing = 0.0
            return
        self._ay_failing += h
        if self._ay_failing < AY_WINDOW_S - 1e-9:
            return
        ys = [e[0] for e in win]
        hs = [e[1] for e in list(win)[1:]]
        flips = []
        for role in AY_ROLES:
            lz, rz, sz, _ = _ay_window([{**s, role: -s[role]} for s in ys], hs)
            if abs(lz - rz) <= AY_HINT * AY_REL * sz and self._explains(role, y):
                flips.append(role)
        values = (f"over the {sum(hs):g} s before: vy {ys[0]['vy']:.6g} -> {ys[-1]['vy']:.6g} "
                  f"m/s, mean |ay| + |vx r| {level:.3g} m/s2, now ay = {y['ay']:.6g} m/s2, "
                  f"vx r = {y['vx'] * y['r']:.6g} m/s2; failing for {self._ay_failing:g} s")
        raise InterfaceError(self._message("ay", AY_FORMULA, values, lhs, rhs, err, tol, 0.0,
                                           AY_REL, scale, flips) + self._pending_note())

    def _steering(self, y: Mapping[str, float], h: float) -> None:
        u, d = self._u, y["delta"]
        if not (math.isfinite(u) and math.isfinite(d)):
            return
        acc = self._steer
        acc[0] += d * u * h
        acc[1] += u * u * h
        acc[2] += d * d * h
        if acc[1] < STEER_ENERGY:
            return
        st = self.stats["steering"]
        st[0] += 1
        if acc[0] >= 0.0:
            return
        gain = acc[0] / acc[1]
        st[1] = max(st[1], 1.0 + abs(gain))
        raise InterfaceError(
            f"plant outputs are not consistent with the steering input through {self.where} at "
            f"t = {self._t:g} s: the road wheel turns against the command (the actual angle "
            f"'delta' over the steering input 'steering', least squares over the run: gain "
            f"{gain:.3g}; now steering = {u:.6g} rad, delta = {d:.6g} rad). One of the two has "
            "the wrong sign in the interface (ISO 8855: steer positive to the left)."
            + self._pending_note())

    def _pending_note(self) -> str:
        """A failure still in its grace time, for another identity's message."""
        pend = self._pending
        if pend is None:
            return ""
        flips = pend["flips"] if pend["steps"] > 0 else []
        return (f" Also failing since t = {pend['t']:g} s: {pend['text'][1]}"
                + (f" (it holds with {' or '.join(flips)} of the opposite sign)" if flips
                   else "") + ".")


class CheckedPlant:
    """The run's plant with :class:`InterfaceConsistency` on its outputs: every attribute is the
    plant's; ``start``, ``set_input``, ``step`` and ``outputs`` also feed the check (each output
    state is checked once, at its first read); ``close`` writes the checks' summary into the
    run summary's ``interface_consistency`` before closing the plant."""

    def __init__(self, plant: Any, check: InterfaceConsistency, summary: dict[str, Any]) -> None:
        self._plant, self._check, self._summary = plant, check, summary
        self.set_inputs = plant.set_inputs  # (called every step: no __getattr__ detour)
        self._h: float | None = None
        self._fresh = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def start(self, t0: float = 0.0, role_parameters: Mapping[str, float] | None = None) -> None:
        self._plant.start(t0, role_parameters)
        self._check.start(t0, dict(role_parameters or {}))
        self._h, self._fresh = None, True

    def set_input(self, role: str, value_si: float) -> None:
        self._plant.set_input(role, value_si)
        if role == "steering":
            self._check.command(value_si)

    def step(self, t: float, h: float) -> None:
        self._plant.step(t, h)
        self._h, self._fresh = h, True

    def outputs(self) -> dict[str, float]:
        y = self._plant.outputs()
        if self._fresh:
            self._fresh = False
            self._check.check(y, self._h)
        return y

    def report_into(self, summary: dict[str, Any]) -> None:
        """Write the checks' summary into ``summary`` (at close) instead of the one given."""
        self._summary = summary

    def close(self) -> None:
        self._summary["interface_consistency"] = self._check.summary()
        self._plant.close()


def watch(plant: Any, setup: Any, summary: dict[str, Any]) -> CheckedPlant:
    """``plant`` (opened for ``setup``) with its outputs checked at every step against the
    kinematic identities its bound roles allow (``setup.vehicle``'s ``a``, ``b``); the checks'
    summary goes to ``summary["interface_consistency"]`` when the plant is closed. A failure is
    an :class:`InterfaceError` from ``plant.outputs()``: the master ends the run on it like on
    any plant error (``completed`` false, ``error`` names it, the rows before stay on disk)."""
    iface = getattr(plant, "interface", None)
    where = (f"interface {iface.name!r} ({iface.source})" if iface is not None
             else "the plant interface")
    check = InterfaceConsistency(plant.output_roles, setup.vehicle.a, setup.vehicle.b, where)
    check.t_last = (setup.scenario.n_steps - 1) * setup.step  # the master's last outputs
    return CheckedPlant(plant, check, summary)
