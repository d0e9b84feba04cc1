"""What a controller's offline design could not do on its uncertainty set: the schedule cells
(speed, rear linearization slip) whose GCMPC design is infeasible, with the library's reason.
The schedule then uses the nearest feasible cell there (:mod:`gcmpc_fmu.schedule`); the run's
summary lists them (``summary.json["design"]``)."""

from __future__ import annotations

import math
from typing import Any


def infeasible_cells(ctrl: Any) -> dict[str, Any] | None:
    """``{"cells": N, "infeasible": [...]}`` of a scheduled controller, None for others."""
    sched = getattr(ctrl, "schedule", None)
    points = getattr(sched, "points", None)
    if points is None:
        return None
    bad = [{"vx_m_s": gp.vx, "alpha_hat_r_deg": round(math.degrees(gp.alpha_hat_r), 3),
            "error": gp.error[:200]}
           for row in points for gp in row if getattr(gp, "design", None) is None]
    return {"cells": sum(len(r) for r in points), "infeasible": bad}
