"""The friction figure panel: the online estimate, its bound and the plant's true friction over
time, from a bench run's files.

The bench's estimator (:class:`gcmpc_fmu.friction.FrictionEstimator`, the run's
``summary.json["friction_estimate"]``) is replayed on the run's ``timeseries.csv`` with the
setup the summary records (the controller's vehicle and box, the step): the same inputs the bench
gave it (vx, vy, r, ay and the plant's road-wheel angle ``delta`` at t_k, else the previous
applied command). The true friction per axle is ``mu x mu_{f,r}_scale`` of the tire in force
(the run's vehicle ``mu``: the friction level applied).

    python -m testbench.calibrate.friction_figure RUN_DIR [RUN_DIR ...] --out FILE.png
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.friction import FrictionEstimator, summarize_estimates
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.results import read_timeseries


def replay(run_dir: Path) -> dict[str, np.ndarray]:
    """Per step of the run: t, estimate, bound lo / hi, true front / rear mu (arrays)."""
    s = json.loads((run_dir / "summary.json").read_text())
    setup = s["setup"]
    b = setup["uncertainty_box"]
    est = FrictionEstimator(VehicleParams(**setup["controller_vehicle"]),
                            UncertaintyBox(C=b["C"], mu=b["mu"], R_mu=b["Rmu"]),
                            float(setup["step_s"]))
    mu = float(setup["vehicle"]["mu"])
    ts = read_timeseries(run_dir / "timeseries.csv")
    col = {k: np.asarray(ts[k], dtype=float) for k in ("t", "vx", "vy", "r", "ay",
                                                       "delta_applied")}
    delta = (np.asarray(ts["delta"], dtype=float) if "delta" in ts else None)
    fs = {k: np.asarray(ts.get(k, np.ones(col["t"].size)), dtype=float)
          for k in ("mu_f_scale", "mu_r_scale")}
    out: dict[str, list[float]] = {k: [] for k in ("t", "est", "lo", "hi", "tf", "tr")}
    prev = 0.0
    for k in range(col["t"].size):
        d = float(delta[k]) if delta is not None and math.isfinite(delta[k]) else prev
        est.update(float(col["vx"][k]), float(col["vy"][k]), float(col["r"][k]),
                   float(col["ay"][k]), d)
        lo, hi = est.bound
        for key, val in (("t", col["t"][k]), ("est", est.estimate), ("lo", lo), ("hi", hi),
                         ("tf", mu * fs["mu_f_scale"][k]), ("tr", mu * fs["mu_r_scale"][k])):
            out[key].append(float(val))
        prev = float(col["delta_applied"][k])
    return {k: np.asarray(v) for k, v in out.items()}


def replay_summary(run_dir: Path) -> dict[str, Any]:
    """:func:`gcmpc_fmu.friction.summarize_estimates` of the replay (the summary's figures)."""
    r = replay(run_dir)
    return summarize_estimates(list(r["t"]), list(r["est"]), list(r["lo"]), list(r["hi"]),
                               list(r["tf"]), list(r["tr"]))


def friction_panel(ax: Any, run_dir: Path, title: str = "") -> None:
    """Draw the panel of ``run_dir`` into the matplotlib axes ``ax``."""
    r = replay(run_dir)
    ax.fill_between(r["t"], r["lo"], r["hi"], color="C0", alpha=0.2, lw=0,
                    label="estimator bound")
    ax.plot(r["t"], r["est"], color="C0", lw=1.2, label="estimate")
    ax.plot(r["t"], 0.5 * (r["tf"] + r["tr"]), color="k", lw=1.0, label="true mu (axle mean)")
    ax.plot(r["t"], np.minimum(r["tf"], r["tr"]), color="k", lw=0.6, ls=":")
    ax.plot(r["t"], np.maximum(r["tf"], r["tr"]), color="k", lw=0.6, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("road friction mu [-]")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title, fontsize=9)


def friction_figure(run_dirs: list[Path], out_png: Path, titles: list[str] | None = None,
                    ncols: int = 3) -> Path:
    """One friction panel per run, in a grid, into ``out_png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(run_dirs)
    cols = min(ncols, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False,
                             sharey=True)
    for i, d in enumerate(run_dirs):
        friction_panel(axes.flat[i], d, (titles or [d.name] * n)[i])
    for j in range(n, rows * cols):
        axes.flat[j].axis("off")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dirs", nargs="+")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    png = friction_figure([Path(d) for d in args.run_dirs], Path(args.out))
    print(f"written {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
