"""ISO 3888-2 obstacle avoidance: the cone course, the cone check, and a path-following driver.

Frames: global X along the course, Y to the left (ISO 8855), heading ``psi`` from X; SI units.

**Course** (:class:`Iso3888Course`, ISO 3888-2:2011 for a vehicle of width W): five sections
along X from ``x0``: 1 entry lane 12 m long, 1.1 W + 0.25 m wide; 2 lane change 13.5 m; 3 side
lane 11 m, W + 1 m wide, shifted to the left with a 1 m lateral offset between lane 1's left-hand
cone line and lane 3's right-hand line; 4 lane change 12.5 m; 5 exit lane 12 m, 1.3 W + 0.25 m
wide (at least 3 m), its right-hand line on lane 1's. Y = 0 is lane 1's centre line. The lane
layout is the bench's :class:`testbench.maneuvers.LaneChangeCourse`. The lane lines are the
track limits, tangent to the cones' base circles (ISO 3888-2:2011, 4.2): the cones stand just
outside the lines, by their base radius; a run touches no cone when no point of the vehicle's
footprint (a
rectangle of the vehicle's length and width about the CG, turned with the heading) is outside
the lane it is in (:meth:`Iso3888Course.clearance`; the lines are checked everywhere between the
lanes' first and last cones, which is stricter than checking only at the cones).

**Driver** (:class:`Iso3888Driver`): a robot driver in two parts.

1. Path (:func:`plan_path`, once per course, speed and vehicle): the CG path ``Y(X)`` on a
   0.25 m grid that minimises the largest curvature ``max |Y''|`` subject to (a) the footprint
   staying ``margin`` inside every lane, with the small-angle footprint ``Y + u Y' +- W/2`` for
   points ``u`` along the body (linear constraints, so the problem is a linear program, solved
   with scipy's HiGHS), (b) the curvature changing by at most its own bound over ``v tau_r``
   (the distance the car covers in the yaw-rate rise time ``tau_r``), (c) straight at the start
   and the end.
2. Tracking: a preview LQ controller on the linear bicycle (nominal tires, ``gcmpc_fmu.afi``) in
   path coordinates, states ``[e_y, e_psi, vy, r, delta_wheel]`` (lateral and heading error to
   the path, body lateral speed, yaw rate, and the road-wheel angle, modelled as following the
   request with the first-order lag ``lag_s``: the driver's allowance for whatever lies between
   it and the wheel, a controller or an actuator; the driver integrates that model itself, it does
   not measure the wheel): at every call it minimises, over ``horizon_s`` in steps of
   ``preview_step_s``, ``sum q_y e_y^2 + q_psi e_psi^2 + r_u delta^2 + r_du (d delta)^2`` with
   the path curvature ahead as a known input, and applies the first road-wheel angle (the
   unconstrained solution is a fixed linear law per speed, cached). The handwheel angle is the
   road-wheel angle times the vehicle's steering ratio.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from gcmpc_fmu.afi import linear_bicycle
from gcmpc_fmu.vehicle import VehicleParams
from testbench.maneuvers import LaneChangeCourse

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Iso3888Course:
    """ISO 3888-2:2011 track for a vehicle ``vehicle_width`` x ``vehicle_length`` [m]. The lane
    layout is the bench's :class:`testbench.maneuvers.LaneChangeCourse` (one definition of the
    course); this adds the vehicle's length, the cones and the footprint check."""

    vehicle_width: float = 1.70
    vehicle_length: float = 4.20
    x0: float = 10.0  # m, X of the first cones of section 1

    def __post_init__(self) -> None:
        if not (self.vehicle_width > 0 and self.vehicle_length > 0):
            raise ValueError("ISO 3888-2: vehicle width and length must be > 0")

    @property
    def layout(self) -> LaneChangeCourse:
        return LaneChangeCourse(vehicle_width=self.vehicle_width, x0=self.x0)

    @property
    def widths(self) -> tuple[float, float, float]:
        """Lane widths [m] of sections 1, 3, 5."""
        return self.layout.widths

    @property
    def length(self) -> float:
        return float(sum(LaneChangeCourse.LENGTHS))

    @property
    def x_end(self) -> float:
        return self.x0 + self.length

    def section_bounds(self) -> list[tuple[float, float]]:
        return self.layout.section_bounds()

    def lanes(self) -> list[tuple[float, float, float, float]]:
        """The three cone lanes as (x_start, x_end, y_right, y_left) [m]."""
        return self.layout.lanes()

    def cones(self, spacing: float = 3.0) -> Array:
        """The points (x, y) [m] at which the cones' bases touch the lane lines (the track
        limits are tangent to the base circles; each cone's centre is outside its line by the
        base radius, which the course does not need), ``spacing`` apart, with one at both ends
        of every line (for the figures)."""
        pts = []
        for xa, xb, yr, yl in self.lanes():
            n = max(2, math.ceil((xb - xa) / spacing) + 1)
            for x in np.linspace(xa, xb, n):
                pts += [(x, yr), (x, yl)]
        return np.array(pts)

    def footprint(self, X: Array, Y: Array, psi: Array, n_side: int = 22, n_end: int = 9
                  ) -> tuple[Array, Array]:
        """Points on the outline of the vehicle rectangle, shape (samples, points): (x, y)."""
        L2, W2 = self.vehicle_length / 2, self.vehicle_width / 2
        u_side = np.linspace(-L2, L2, n_side)
        v_end = np.linspace(-W2, W2, n_end)
        u = np.concatenate((u_side, u_side, np.full(n_end, L2), np.full(n_end, -L2)))
        v = np.concatenate((np.full(n_side, W2), np.full(n_side, -W2), v_end, v_end))
        c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
        return X[:, None] + c * u - s * v, Y[:, None] + s * u + c * v

    def clearance(self, X: Array, Y: Array, psi: Array) -> Array:
        """Per sample, the smallest distance [m] of the footprint's outline points inside a lane
        (by X) to that lane's cone lines; negative: a point is outside the lane (a cone hit);
        +inf where no point is inside a lane."""
        X, Y, psi = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (X, Y, psi))
        px, py = self.footprint(X, Y, psi)
        out = np.full(px.shape, np.inf)
        for xa, xb, yr, yl in self.lanes():
            inside = (px >= xa) & (px <= xb)
            out = np.where(inside, np.minimum(out, np.minimum(py - yr, yl - py)), out)
        return out.min(axis=1)


# ---------------------------------------------------------------------------------------------
# Path: the least-curvature CG path through the lanes (a linear program)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Path:
    """A CG path Y(X) on a uniform grid; heading and curvature by finite differences."""

    x: Array
    y: Array
    max_curvature: float  # 1/m, the LP's optimum

    def at(self, X: float | Array) -> tuple[Array, Array, Array]:
        """(Y, heading [rad], curvature [1/m]) at ``X`` (held constant outside the grid)."""
        dx = self.x[1] - self.x[0]
        yp = np.gradient(self.y, dx)
        ypp = np.gradient(yp, dx)
        Xc = np.clip(X, self.x[0], self.x[-1])
        y = np.interp(Xc, self.x, self.y)
        slope = np.interp(Xc, self.x, yp)
        kappa = np.interp(Xc, self.x, ypp / (1.0 + yp**2) ** 1.5)
        return y, np.arctan(slope), kappa


@lru_cache(maxsize=64)
def plan_path(course: Iso3888Course, speed: float, margin: float = 0.08,
              rise_time_s: float = 0.35, dx: float = 0.25, run_in: float = 10.0,
              run_out: float = 25.0) -> Path:
    """The least-curvature CG path through ``course`` for entry ``speed`` [m/s] (see the module
    docstring). The path starts at X = x0 - run_in (straight, Y = 0) and ends ``run_out`` after
    the course (straight)."""
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix

    x = np.arange(course.x0 - run_in, course.x_end + run_out + dx / 2, dx)
    n = len(x)
    nv = n + 1  # Y_0..Y_{n-1}, t (the curvature bound)
    rows: list[list[tuple[int, float]]] = []
    rhs: list[float] = []

    def le(coeffs: list[tuple[int, float]], b: float) -> None:
        rows.append(coeffs)
        rhs.append(b)

    T = n
    for i in range(1, n - 1):  # |Y''| <= t
        c = [(i - 1, 1 / dx**2), (i, -2 / dx**2), (i + 1, 1 / dx**2)]
        le([*c, (T, -1.0)], 0.0)
        le([(j, -v) for j, v in c] + [(T, -1.0)], 0.0)
    lr = max(speed * rise_time_s, dx)
    for i in range(1, n - 2):  # |Y'''| <= t / (v tau_r)
        c = [(i - 1, -1 / dx**3), (i, 3 / dx**3), (i + 1, -3 / dx**3), (i + 2, 1 / dx**3)]
        le([*c, (T, -1.0 / lr)], 0.0)
        le([(j, -v) for j, v in c] + [(T, -1.0 / lr)], 0.0)
    L2, W2 = course.vehicle_length / 2, course.vehicle_width / 2
    us = np.linspace(-L2, L2, 9)
    for i in range(1, n - 1):
        for u in us:
            for xa, xb, yr, yl in course.lanes():
                if not (xa <= x[i] + u <= xb):
                    continue
                # point at u along the body: Y + u Y' (Y' by central difference)
                c = [(i, 1.0), (i + 1, u / (2 * dx)), (i - 1, -u / (2 * dx))]
                le(c, yl - margin - W2)  # left side inside the left line
                le([(j, -v) for j, v in c], -(yr + margin + W2))  # right side
    A_ub = coo_matrix(([v for r in rows for _, v in r],
                       ([k for k, r in enumerate(rows) for _ in r],
                        [j for r in rows for j, _ in r])), shape=(len(rows), nv)).tocsr()
    # straight and centred at the start, straight at the end
    eq = [[(0, 1.0)], [(1, 1.0)], [(2, 1.0)], [(n - 1, 1.0), (n - 2, -1.0)],
          [(n - 2, 1.0), (n - 3, -1.0)]]
    A_eq = coo_matrix(([v for r in eq for _, v in r],
                       ([k for k, r in enumerate(eq) for _ in r], [j for r in eq for j, _ in r])),
                      shape=(len(eq), nv)).tocsr()
    cost = np.zeros(nv)
    cost[T] = 1.0
    bounds = [(None, None)] * n + [(0.0, None)]
    res = linprog(cost, A_ub=A_ub, b_ub=np.array(rhs), A_eq=A_eq, b_eq=np.zeros(len(eq)),
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"ISO 3888-2 path planning failed: {res.message}")
    return Path(x=x, y=np.asarray(res.x[:n]), max_curvature=float(res.x[T]))


# ---------------------------------------------------------------------------------------------
# Tracking: preview LQ on the linear bicycle in path coordinates
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=512)
def _preview_gains(p: VehicleParams, vx: float, hp: float, n: int, q_y: float, q_psi: float,
                   r_u: float, r_du: float, lag_s: float) -> tuple[Array, Array, float]:
    """First-move gains (K_x [5], K_kappa [n], K_u) of the unconstrained preview LQ at speed vx:
    delta = K_x x + K_kappa kappa_ahead + K_u delta_prev, x = [e_y, e_psi, vy, r, delta_wheel]
    (the road-wheel angle follows the request with the first-order lag ``lag_s``)."""
    A_l, B_l = linear_bicycle(p, vx)
    A = np.zeros((5, 5))
    A[0, 1], A[0, 2] = vx, 1.0  # de_y/dt = vy + vx e_psi
    A[1, 3] = 1.0  # de_psi/dt = r - vx kappa
    A[2:4, 2:4] = A_l
    A[2:4, 4] = B_l[:, 0]  # the bicycle is driven by the actual road-wheel angle
    A[4, 4] = -1.0 / lag_s
    B = np.zeros((5, 1))
    B[4, 0] = 1.0 / lag_s
    E = np.zeros((5, 1))
    E[1, 0] = -vx
    M = np.zeros((7, 7))
    M[:5, :5], M[:5, 5:6], M[:5, 6:7] = A, B, E
    Md = expm(M * hp)
    Ad, Bd, Ed = Md[:5, :5], Md[:5, 5], Md[:5, 6]
    Phi = np.zeros((5 * n, 5))
    Gam = np.zeros((5 * n, n))
    Lam = np.zeros((5 * n, n))
    powers = [np.eye(5)]
    for _ in range(n):
        powers.append(powers[-1] @ Ad)
    for k in range(n):  # x_{k+1} = Ad^{k+1} x0 + sum_j Ad^{k-j} (Bd u_j + Ed kappa_j)
        Phi[5 * k:5 * k + 5] = powers[k + 1]
        for j in range(k + 1):
            Gam[5 * k:5 * k + 5, j] = powers[k - j] @ Bd
            Lam[5 * k:5 * k + 5, j] = powers[k - j] @ Ed
    Q = np.kron(np.eye(n), np.diag([q_y, q_psi, 0.0, 0.0, 0.0]))
    D = np.eye(n) - np.eye(n, k=-1)  # u_j - u_{j-1}
    e1 = np.zeros(n)
    e1[0] = 1.0
    H = Gam.T @ Q @ Gam + r_u * np.eye(n) + r_du * D.T @ D
    Hinv = np.linalg.inv(H)
    Kx = -(Hinv @ Gam.T @ Q @ Phi)[0]
    Kk = -(Hinv @ Gam.T @ Q @ Lam)[0]
    Ku = float((Hinv @ (r_du * D.T @ e1))[0])
    return Kx, Kk, Ku


class Iso3888Driver:
    """Robot driver for the ISO 3888-2 course (see the module docstring). Needs the plant
    outputs X, Y, psi, vx, vy, r. ``entry_speed`` [m/s] sets the planned path (default: the speed
    seen at the first call). ``steering_ratio``: the run's vehicle's handwheel / road-wheel
    ratio (the driver registry passes it); the handwheel angle returned is that many times the
    road-wheel angle. ``vehicle``: the car the tracking law is designed for, the robot's own
    model (default: Table II, ``VehicleParams()``, the bundled plants' nominal vehicle); the
    registry does not pass it, so a scenario run tracks with Table II gains."""

    def __init__(self, vehicle_width: float = 1.70, vehicle_length: float = 4.20,
                 course_start: float = 10.0, entry_speed: float | None = None,
                 margin: float = 0.08, rise_time_s: float = 0.35, horizon_s: float = 1.6,
                 preview_step_s: float = 0.04, q_y: float = 10.0, q_psi: float = 1.0,
                 r_u: float = 0.1, r_du: float = 40.0, lag_s: float = 0.1,
                 max_deg: float = 30.0, *, steering_ratio: float,
                 vehicle: VehicleParams | None = None) -> None:
        if not (horizon_s > 0 and preview_step_s > 0 and margin >= 0 and max_deg > 0
                and lag_s > 0):
            raise ValueError("iso3888_2: horizon_s, preview_step_s, max_deg, lag_s must be > 0 "
                             "and margin >= 0")
        if not (isinstance(steering_ratio, int | float) and 0.0 < steering_ratio < math.inf):
            raise ValueError(f"iso3888_2: steering_ratio must be a finite number > 0, got "
                             f"{steering_ratio!r}")
        self.vehicle = vehicle if vehicle is not None else VehicleParams()
        self.steering_ratio = float(steering_ratio)
        self.course = Iso3888Course(vehicle_width, vehicle_length, course_start)
        self.entry_speed = entry_speed
        self.margin, self.rise_time_s = margin, rise_time_s
        self.hp = preview_step_s
        self.n = max(1, round(horizon_s / preview_step_s))
        self.weights = (q_y, q_psi, r_u, r_du, lag_s)
        self.max_rad = math.radians(max_deg)
        self.path: Path | None = None
        self._last: tuple[float, float] | None = None
        self._wheel = 0.0  # the driver's estimate of the road-wheel angle (its lag model)

    def _path(self, vx: float) -> Path:
        if self.path is None:
            v = self.entry_speed if self.entry_speed is not None else vx
            self.path = plan_path(self.course, round(float(v), 3), self.margin, self.rise_time_s)
        return self.path

    def handwheel(self, t: float, y: Mapping[str, float]) -> tuple[float, float]:
        try:
            X, Y, psi, vx, vy, r = (y[k] for k in ("X", "Y", "psi", "vx", "vy", "r"))
        except KeyError as exc:
            raise ValueError(f"iso3888_2 needs the plant output {exc} (X, Y, psi, vx, vy, r)"
                             ) from None
        path = self._path(vx)
        v = max(round(vx, 1), 1.0)
        y_p, psi_p, _ = path.at(X)
        e_psi = psi - float(psi_p)
        e_y = (Y - float(y_p)) * math.cos(float(psi_p))
        ahead = X + v * self.hp * (np.arange(self.n) + 0.5)
        _, _, kappa = path.at(ahead)
        Kx, Kk, Ku = _preview_gains(self.vehicle, v, self.hp, self.n, *self.weights)
        prev = self._last[1] / self.steering_ratio if self._last is not None else 0.0
        if self._last is not None:  # the road wheel followed the last request since then
            h = max(t - self._last[0], 0.0)
            self._wheel += (1.0 - math.exp(-h / self.weights[4])) * (prev - self._wheel)
        delta = float(Kx @ np.array([e_y, e_psi, vy, r, self._wheel]) + Kk @ kappa
                      + Ku * prev)
        delta = max(-self.max_rad, min(self.max_rad, delta))
        hw = self.steering_ratio * delta
        rate = 0.0
        if self._last is not None and t > self._last[0]:
            rate = (hw - self._last[1]) / (t - self._last[0])
        self._last = (t, hw)
        return hw, rate
