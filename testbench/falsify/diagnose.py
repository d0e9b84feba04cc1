"""Why a worst run has its score: the sample of its smallest margin, read from its replayed time
series and summary, against the conditions of the GCMPC's guarantee.

The guarantee (``docs/guarantee.md``) bounds the state at step k + 1 from the model of step k:
the constraint rows of the problem solved at t_k (bounds re-evaluated at the measured speed
vx_k, held over the horizon) hold at t_{k+1} when (a) the plant's next state lies in the model's
one-step prediction set (``summary["model_validity"]``), (b) the problem's slack is zero,
(c) the step used an in-time solution (status not ``fallback``); the scheduled design's
blend of neighbouring designs near a cell boundary is guaranteed per design only (design
switches are not in the time series). The bench judges sample k + 1 against the limit
at vx_{k+1} (``testbench.limits``). For the sample ``k`` where the objective's smallest margin
is reached, :func:`diagnose` reports:

- ``t``, ``vx``: time [s] and speed [m/s] of the sample; ``margin``: ``1 - |x_k| / L_k``;
- ``margin_vs_previous_limit``: ``1 - |x_k| / L_{k-1}`` (the limit at the speed the controller
  planned with; with a ``*_ctrl`` column, the controller's own bound of step k - 1): positive
  while the margin is negative means the constraint the controller enforced held, and the
  excess comes from the limit moving between the two samples (the speed changed);
- ``planned_by``: status, slack and the controller's bound of the command of t_{k-1}, which
  produced x_k;
- ``model_validity``: the run's one-step prediction set check (steps outside / checked);
- ``can``: the rack's rules over the run, for a run on the CAN path.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from testbench.results import read_timeseries
from testbench.robustness import MARGINS, margin_signal

# margin -> the controller's own bound column (the bound its problem enforced at that step)
CONTROLLER_BOUND = {"yaw_rate/robust": "r_max_ctrl", "rear_slip/robust": "alpha_r_max_ctrl",
                    "front_force/robust": "Fyf_max_ctrl"}


def _f(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def diagnose(run_dir: Path, margin: str, summary: dict[str, Any]) -> dict[str, Any] | None:
    """The diagnosis of ``margin`` in the run replayed into ``run_dir`` (its
    ``timeseries.csv``); None without a time series or for a margin that is not a signal."""
    ts_path = Path(run_dir) / "timeseries.csv"
    if margin not in MARGINS or not ts_path.exists():
        return None
    ts = read_timeseries(ts_path)
    sig, lim = MARGINS[margin]
    if sig not in ts or lim not in ts:
        return None
    x, limit = np.asarray(ts[sig], dtype=float), np.asarray(ts[lim], dtype=float)
    m = margin_signal(x, limit)
    if not np.isfinite(m).any():
        return None
    k = int(np.nanargmin(m))
    out: dict[str, Any] = {"margin": margin, "index": k, "t": _f(ts["t"][k]),
                           "vx": _f(ts["vx"][k]), "value": _f(x[k]), "limit": _f(limit[k]),
                           "margin_value": _f(m[k])}
    if k > 0:
        bound_col = CONTROLLER_BOUND.get(margin)
        prev = limit[k - 1]
        if bound_col and bound_col in ts and math.isfinite(_f(ts[bound_col][k - 1])):
            prev = _f(ts[bound_col][k - 1])
        prev = _f(prev)
        out["previous_limit"] = prev
        out["margin_vs_previous_limit"] = float((prev - abs(x[k])) / prev) if prev > 0 \
            else math.nan
        status = ts.get("status")
        out["planned_by"] = {"t": _f(ts["t"][k - 1]),
                             "status": str(status[k - 1]) if status is not None else None,
                             "slack": _f(ts["slack"][k - 1]) if "slack" in ts else math.nan}
    mv = summary.get("model_validity")
    if mv:
        out["model_validity"] = {"steps_outside": mv.get("steps_outside"),
                                 "steps": mv.get("steps"), "max_ratio": mv.get("max_ratio")}
    statuses = summary.get("status_counts") or {}
    out["status_counts"] = dict(statuses)
    out["slack_steps"] = (summary.get("slack") or {}).get("steps_with_slack")
    can = summary.get("can")
    if can:
        out["can"] = {"rack_cycles": (can.get("rack") or {}).get("cycles"),
                      "faults": (can.get("faults") or {}).get("counts")}
    return out


def describe(d: dict[str, Any]) -> str:
    """One Markdown paragraph of a diagnosis."""
    parts = [f"smallest margin `{d['margin']}` {d['margin_value']:.6f} at t = {d['t']:.2f} s "
             f"(vx {d['vx']:.2f} m/s, |x| = {abs(d['value']):.6g} against the limit "
             f"{d['limit']:.6g})"]
    if "margin_vs_previous_limit" in d:
        pb = d["planned_by"]
        parts.append(f"against the bound the command of t = {pb['t']:.2f} s was planned with "
                     f"({d['previous_limit']:.6g}): {d['margin_vs_previous_limit']:.6f}; that "
                     f"command: status {pb['status']}, slack {pb['slack']:.3g}")
    mv = d.get("model_validity")
    if mv:
        parts.append(f"model validity: {mv['steps_outside']} of {mv['steps']} steps outside the "
                     f"one-step prediction set (max ratio {mv['max_ratio']:.3g})")
    if d.get("slack_steps") is not None:
        parts.append(f"steps with slack {d['slack_steps']}, statuses {d['status_counts']}")
    if d.get("can"):
        parts.append(f"rack rules {d['can']['rack_cycles']}")
    return "; ".join(parts) + "."
