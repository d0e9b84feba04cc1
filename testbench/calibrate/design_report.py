"""What a controller's offline design could not do on its uncertainty set.

- the schedule cells (speed, rear linearization slip) whose GCMPC design is infeasible, with the
  library's reason (the schedule then uses the nearest feasible cell there,
  :mod:`gcmpc_fmu.schedule`);
- with an additive channel (the box's ``add_vy``, ``add_r``): per feasible cell the constant
  part of the tightening (``margins.const``: what the additive bound alone takes off every
  envelope row, at every predicted step) against the row's bound. Where it reaches the bound
  (ratio >= 1) the row has no feasible point at any state: the online problem runs on its
  slack only. The ratio says by how much the additive channel is too large for that row (the
  constant scales with W: the design is nonempty for a bound smaller by about that factor).

The run's summary lists both (``summary.json["design"]``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcmpc_fmu.envelope import ROW_NAMES


def infeasible_cells(ctrl: Any) -> dict[str, Any] | None:
    """``{"cells": N, "infeasible": [...], "additive": ...}`` of a scheduled controller (the
    additive part: :func:`additive_tightening`, None without an additive channel), None for
    others."""
    sched = getattr(ctrl, "schedule", None)
    points = getattr(sched, "points", None)
    if points is None:
        return None
    bad = [{"vx_m_s": gp.vx, "alpha_hat_r_deg": round(math.degrees(gp.alpha_hat_r), 3),
            "error": gp.error[:200]}
           for row in points for gp in row if getattr(gp, "design", None) is None]
    return {"cells": sum(len(r) for r in points), "infeasible": bad,
            "additive": additive_tightening(points)}


def additive_tightening(points: list[list[Any]]) -> dict[str, Any] | None:
    """The additive channel's constant tightening against the bounds, over the feasible cells:
    ``cells_empty`` (cells with a row whose constant reaches its bound), ``worst`` (cell, row,
    predicted step, constant, bound, ratio) and per row name the largest ratio. None when no
    design has an additive constant."""
    worst: dict[str, Any] | None = None
    per_row: dict[str, float] = {}
    empty = n = 0
    for row in points:
        for gp in row:
            d = getattr(gp, "design", None)
            const = None if d is None else getattr(d.margins, "const", None)
            if const is None or not np.any(const):
                continue
            n += 1
            o = np.asarray(d.o, dtype=float)
            with np.errstate(divide="ignore"):
                ratio = np.where(o > 0, const / o[None, :], np.inf)
            k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            empty += int(ratio[k, i] >= 1.0)
            for j in range(ratio.shape[1]):
                name = ROW_NAMES[j] if j < len(ROW_NAMES) else f"row {j}"
                per_row[name] = max(per_row.get(name, 0.0), float(ratio[:, j].max()))
            if worst is None or ratio[k, i] > worst["ratio"]:
                worst = {"vx_m_s": gp.vx, "alpha_hat_r_deg": round(math.degrees(gp.alpha_hat_r), 3),
                         "row": ROW_NAMES[i] if i < len(ROW_NAMES) else f"row {i}",
                         "step": int(k), "const": float(const[k, i]), "bound": float(o[i]),
                         "ratio": float(ratio[k, i])}
    if n == 0:
        return None
    return {"cells_with_additive": n, "cells_empty": empty, "worst": worst,
            "max_ratio_by_row": per_row}


def additive_message(rep: dict[str, Any], add: tuple[float, float]) -> str:
    """One sentence of :func:`additive_tightening`'s figures for a warning or an error."""
    w = rep["worst"]
    return (f"the additive channel (vy {add[0]:.4g} m/s, r {add[1]:.4g} rad/s per step) takes "
            f"{w['ratio']:.2f} x the {w['row']} bound off at predicted step {w['step']} "
            f"({w['vx_m_s']:g} m/s, {w['alpha_hat_r_deg']:g} deg); {rep['cells_empty']} of "
            f"{rep['cells_with_additive']} cells have an envelope row with no feasible point "
            "(largest ratio per row: " + ", ".join(f"{k} {v:.2f}" for k, v in
                                                   rep["max_ratio_by_row"].items()) + ")")
