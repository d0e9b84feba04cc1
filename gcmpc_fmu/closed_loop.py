"""Closed loop of a steering controller with the Python reference plant (:mod:`gcmpc_fmu.vehicle`).

Used by the controller tests and benchmark (the FMU bench is separate). The plant is integrated
by classical RK4 with ``substeps`` steps per control period Ts [s]; the command is held over the
period (zero-order hold). Driver: ``delta_driver(t)`` [rad]; traction ``ax_cmd(t)`` [m/s^2].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcmpc_fmu.controller import SteeringCommand, SteeringController, VehicleMeasurement
from gcmpc_fmu.vehicle import NOMINAL_SCALES, TireScales, VehicleParams, derivatives, slip_angles


@dataclass
class ClosedLoopLog:
    """Per control step: time [s], plant state [X,Y,psi,vx,vy,r,delta], rear slip [rad],
    driver request [rad] and the controller's commands."""

    t: np.ndarray
    x: np.ndarray
    alpha_r: np.ndarray
    delta_driver: np.ndarray
    commands: list[SteeringCommand]

    @property
    def r(self) -> np.ndarray:
        return self.x[:, 5]

    @property
    def delta(self) -> np.ndarray:
        return np.array([c.delta for c in self.commands])


def rk4_step(x: np.ndarray, delta_cmd: float, ax_cmd: float, p: VehicleParams, s: TireScales,
             h: float) -> np.ndarray:
    """One RK4 step of length h [s] of the nonlinear single-track model."""
    k1 = derivatives(x, delta_cmd, ax_cmd, p, s)
    k2 = derivatives(x + 0.5 * h * k1, delta_cmd, ax_cmd, p, s)
    k3 = derivatives(x + 0.5 * h * k2, delta_cmd, ax_cmd, p, s)
    k4 = derivatives(x + h * k3, delta_cmd, ax_cmd, p, s)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def run_closed_loop(controller: SteeringController, delta_driver: Callable[[float], float],
                    duration: float, vx0: float, p: VehicleParams | None = None,
                    ax_cmd: Callable[[float], float] = lambda t: 0.0,
                    scales: TireScales | Callable[[float], TireScales] = NOMINAL_SCALES,
                    Ts: float = 0.02, substeps: int = 4) -> ClosedLoopLog:
    """Simulate ``duration`` [s] from straight driving at vx0 [m/s]; returns the log."""
    if duration <= 0 or Ts <= 0 or substeps < 1 or vx0 < 0:
        raise ValueError(f"bad run: duration={duration}, Ts={Ts}, substeps={substeps}, vx0={vx0}")
    p = p or VehicleParams()
    prepare = getattr(controller, "prepare", None)
    if callable(prepare):  # set up every online problem before the loop, as the bench does
        prepare()
    controller.reset()
    n = round(duration / Ts)
    x = np.array([0.0, 0.0, 0.0, vx0, 0.0, 0.0, 0.0])
    ts, xs, ars, dds, cmds = [], [], [], [], []
    h = Ts / substeps
    for k in range(n):
        t = k * Ts
        dd = float(delta_driver(t))
        cmd = controller.step(VehicleMeasurement(t=t, vx=x[3], vy=x[4], r=x[5]), dd)
        ts.append(t)
        xs.append(x.copy())
        ars.append(slip_angles(x[3], x[4], x[5], cmd.delta, p)[1])
        dds.append(dd)
        cmds.append(cmd)
        s = scales(t) if callable(scales) else scales
        a = float(ax_cmd(t))
        for _ in range(substeps):
            x = rk4_step(x, cmd.delta, a, p, s, h)
    return ClosedLoopLog(np.array(ts), np.array(xs), np.array(ars), np.array(dds), cmds)
