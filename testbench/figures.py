"""The paper's Figure 3 from a run's time series, optionally with a baseline run overlaid.

Six panels: (a) vx, (b) vy, (c) yaw rate with its bounds, (d) rear slip angle with its bounds,
(e) desired front force with its bounds, (f) commanded vs driver steering angle. Angles are shown
in degrees, forces in kN; bounds are the robust limits (dashed) and the limits of the tire in
force (dotted), both computed by the bench.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from testbench.results import read_timeseries


def _series(ts: dict[str, Any], key: str) -> np.ndarray:
    v = ts.get(key)
    return np.asarray(v, dtype=float) if v is not None else np.full(len(ts["t"]), np.nan)


def figure3(run_dir: Path, out_png: Path, baseline_dir: Path | None = None,
            labels: tuple[str, str] = ("run", "baseline"), title: str = "") -> Path:
    """Draw Figure 3 for ``run_dir`` (and ``baseline_dir`` overlaid) into ``out_png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [(read_timeseries(run_dir / "timeseries.csv"), labels[0], "C0", "-")]
    if baseline_dir is not None:
        runs.append((read_timeseries(baseline_dir / "timeseries.csv"), labels[1], "C3", "--"))
    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    ax = axes.ravel(order="F")
    deg = np.degrees
    main = runs[0][0]
    if not main:
        raise ValueError(f"{run_dir}: empty time series, nothing to plot")
    t = _series(main, "t")
    for ts, label, color, ls in runs:
        tt = _series(ts, "t")
        ax[0].plot(tt, _series(ts, "vx"), color=color, ls=ls, label=label)
        ax[1].plot(tt, _series(ts, "vy"), color=color, ls=ls, label=label)
        ax[2].plot(tt, _series(ts, "r"), color=color, ls=ls, label=label)
        ax[3].plot(tt, deg(_series(ts, "alpha_r")), color=color, ls=ls, label=label)
        ax[4].plot(tt, _series(ts, "Fyf_des") / 1e3, color=color, ls=ls,
                   label=f"{label} desired")
        ax[4].plot(tt, _series(ts, "Fyf") / 1e3, color=color, ls=":", lw=0.8,
                   label=f"{label} actual")
        ax[5].plot(tt, deg(_series(ts, "delta_cmd")), color=color, ls=ls,
                   label=f"{label} command")
    ax[1].plot(t, _series(main, "vy_ref"), color="0.5", lw=0.8, label="driver intent")
    ax[2].plot(t, _series(main, "r_ref"), color="0.5", lw=0.8, label="driver intent")
    ax[5].plot(t, deg(_series(main, "delta_driver")), color="k", lw=0.8, label="driver")
    bounds = [
        (ax[2], "r_max_robust", "r_max_true", 1.0),
        (ax[3], "alpha_r_peak_robust", "alpha_r_peak_true", 180 / np.pi),
        (ax[4], "Fyf_peak_robust", "Fyf_peak_true", 1e-3),
    ]
    for (a, robust, true, k), key in zip(bounds, ("r", "alpha_r", "Fyf_des"), strict=True):
        rb, tb = _series(main, robust) * k, _series(main, true) * k
        # with a baseline, scale to the main run and its limits: a baseline that spins out
        # would otherwise squash them into a line (its excursion leaves the frame)
        top = np.nanmax(np.abs(np.concatenate([_series(main, key) * k, tb, rb])))
        if baseline_dir is not None and np.isfinite(top) and top > 0:
            a.set_ylim(-1.6 * top, 1.6 * top)
        a.plot(t, rb, "k--", lw=0.9, label="robust limit")
        a.plot(t, -rb, "k--", lw=0.9)
        a.plot(t, tb, "g:", lw=0.9, label="limit in force")
        a.plot(t, -tb, "g:", lw=0.9)
    titles = ["(a) longitudinal speed [m/s]", "(b) lateral speed [m/s]", "(c) yaw rate [rad/s]",
              "(d) rear slip angle [deg]", "(e) front lateral force [kN]",
              "(f) road-wheel angle [deg]"]
    for a, ttl in zip(ax, titles, strict=True):
        a.set_title(ttl, fontsize=10)
        a.grid(True, lw=0.3)
        a.legend(fontsize=7, loc="upper left")
    for a in (ax[2], ax[5]):
        a.set_xlabel("t [s]")
    plant = _plant_label(run_dir)  # what the run was against: name, FMI version, kind
    if title or plant:
        fig.suptitle(" | ".join(x for x in (title, plant) if x))
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def _plant_label(run_dir: Path) -> str:
    """``plant <name> FMI <version> <kind>`` from the run's summary.json ("" when absent)."""
    import json

    try:
        p = json.loads((run_dir / "summary.json").read_text()).get("plant") or {}
    except (OSError, ValueError):
        return ""
    if not p:
        return ""
    return f"plant {p.get('model_name', '?')} FMI {p.get('fmi_version', '?')} " \
        f"{p.get('kind', 'co-simulation')}"
