"""The controller's one-step model at recorded transitions, and its prediction errors.

For a transition (vx, vy, r, delta) -> (vy+, r+) and a candidate box, the model is the one the
GCMPC uses (:func:`gcmpc_fmu.afi.augmented_system` of the design spec, with the envelopes of
:func:`gcmpc_fmu.uncertain_tire.axle_envelopes` over the box):

- at the **measured** speed vx (the model at the measured state, issue #11 item 1) and the rear
  linearization slip of the schedule: the grid slip nearest to the measured rear slip
  ``alpha_r = atan((vy - b r)/vx)``, clamped to the grid (the rule of
  :meth:`gcmpc_fmu.schedule.GainSchedule.select`);
- with the input the controller plans with, ``u = F_bar_f(beta_f - delta) / s_F``,
  ``beta_f = atan((vy + a r)/vx)``: the controller applies delta = beta_f - F_bar_f^-1(u s_F),
  so this is the u whose command the plant received; ``delta`` is the transition's
  ``delta_tire``: the command, or with an identified steering actuator the step average of the
  road-wheel angle (the angle a controller compensating the actuator plans for);
- the state x = [0, 0, 0, vy, r, 1] (the reference states do not enter the rows vy, r), checked
  on the measured rows (vy, r).

Containment is judged by :func:`testbench.model_validity.prediction_ratio`, the bench's check.
For the search over boxes the same ratio is computed in closed form (:func:`decompose`): the
two rear channels share the column h_r of H, the front channel has h_f, and [h_r h_f] is
invertible on the rows (vy, r), so the residual has one explanation
``res = D_r h_r + D_f h_f`` and the LP's optimum is
``max(|D_r| / (b_0 + b_1), |D_f| / b_2)`` with b = |Ex x + Eu u| (a test checks the two agree).
D_r, D_f are the residual as equivalent held axle-force errors [in units of s_F, i.e. kN].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcmpc_fmu.afi import augmented_system, slip_window
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.uncertain_tire import UncertaintyBox, axle_envelopes
from testbench.calibrate.record import Transitions
from testbench.model_validity import OneStepModel, prediction_ratio

ROWS = (3, 4)  # vy, r in the augmented state
ROW_NAMES = ("vy", "r")


@dataclass
class Errors:
    """Per transition: the residual's explanation D (rear, front) [s_F units], the channel
    bounds b (rear = b_0 + b_1, front = b_2) [s_F units], and the ratio (inf: a nonzero
    residual on a channel with a zero bound)."""

    D_r: np.ndarray
    D_f: np.ndarray
    b_r: np.ndarray
    b_f: np.ndarray

    @property
    def ratio(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            rr = np.where(self.D_r == 0, 0.0, np.abs(self.D_r) / self.b_r)
            rf = np.where(self.D_f == 0, 0.0, np.abs(self.D_f) / self.b_f)
        return np.maximum(rr, rf)

    def excess(self, w_r: float = 0.0, w_f: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per-channel residual beyond the box plus an additive bound (w_r, w_f) [s_F units]."""
        return (np.maximum(np.abs(self.D_r) - self.b_r - w_r, 0.0),
                np.maximum(np.abs(self.D_f) - self.b_f - w_f, 0.0))


def one_step_models(spec: DesignSpec, box: UncertaintyBox, tr: Transitions
                    ) -> list[OneStepModel]:
    """The controller's one-step model of every transition (see the module docstring), with
    the box's additive channel (``box.add_vy``, ``box.add_r``: the model's ``W_box``, as the
    controller's :meth:`one_step_model` gives it) when the box has one."""
    p = spec.params
    front, rear = axle_envelopes(p, box)
    grid = np.radians(np.asarray(spec.alpha_grid_deg))
    d = None if spec.slip_window_deg is None else math.radians(spec.slip_window_deg)
    s_F = spec.force_scale
    out = []
    for vx, vy, r, delta in zip(tr.vx, tr.vy, tr.r, tr.delta_tire, strict=True):
        a_r = math.atan((vy - p.b * r) / vx)
        ah = float(grid[int(np.argmin(np.abs(grid - a_r)))])
        win = None if d is None else slip_window(rear, ah, d)
        sys_ = augmented_system(p, front, rear, float(vx), ah, spec.Ts, s_F, spec.rear_slip,
                                spec.uncertain, win, additive=box.additive)
        beta_f = math.atan((vy + p.a * r) / vx)
        u = np.array([float(front.F_bar(beta_f - delta)) / s_F])
        x = np.array([0.0, 0.0, 0.0, vy, r, 1.0])
        out.append(OneStepModel(sys_.F, sys_.G, sys_.H, sys_.Ex, sys_.Eu, x, u, ROWS,
                                ROW_NAMES, sys_.W_box))
    return out


def decompose(models: list[OneStepModel], tr: Transitions) -> Errors:
    """The closed-form explanation of every residual (module docstring)."""
    n = len(models)
    D_r, D_f, b_r, b_f = (np.empty(n) for _ in range(4))
    for i, m in enumerate(models):
        res = np.array([tr.vy_next[i], tr.r_next[i]]) - (m.F @ m.x + m.G @ m.u)[list(ROWS)]
        H2 = m.H[list(ROWS)][:, [0, 2]]
        D = np.linalg.solve(H2, res)
        b = np.abs(m.Ex @ m.x + m.Eu @ m.u)
        D_r[i], D_f[i] = D
        b_r[i], b_f[i] = b[0] + b[1], b[2]
    return Errors(D_r, D_f, b_r, b_f)


def ratios(models: list[OneStepModel], tr: Transitions) -> np.ndarray:
    """The bench's ratio (:func:`testbench.model_validity.prediction_ratio`) per transition."""
    return np.array([prediction_ratio(m.F, m.G, m.H, m.Ex, m.Eu, m.x, m.u,
                                      np.array([tr.vy_next[i], tr.r_next[i]]), m.rows, m.W_box)
                     for i, m in enumerate(models)])
