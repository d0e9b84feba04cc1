"""Figure of a calibration's residuals: what the tire box leaves of each recorded one-step
prediction error, and the fitted additive bound.

Per transition (training and held-out excitation) the smallest equivalent front force w [N]
of the additive channel that explains it with the fitted box
(:func:`testbench.calibrate.fit.needed_additive`; 0 where the box alone does), against
(a) the command's rate |delta_k - delta_{k-1}| / h [rad/s] (the steering actuator's lag grows
with it) and (b) the speed vx [m/s], with the fitted bound as a line. ``gcmpc-bench calibrate
... --figure FILE.png`` writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from testbench.calibrate.fit import needed_additive
from testbench.calibrate.record import Transitions


def command_rate(tr: Transitions, h: float) -> np.ndarray:
    """|delta_k - delta_{k-1}| / h within a segment [rad/s] (0 at a segment's first step)."""
    d = np.zeros(len(tr))
    same = tr.segment[1:] == tr.segment[:-1]
    d[1:] = np.where(same, np.abs(np.diff(tr.delta)) / h, 0.0)
    return d


def residual_figure(spec: DesignSpec, box: UncertaintyBox, w_fit: float, direction: np.ndarray,
                    train: Transitions, held: Transitions, out_png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for tr, label, color in ((train, "training", "C0"), (held, "held-out", "C1")):
        w = needed_additive(spec, box, tr, direction)
        out = w > w_fit
        ax[0].scatter(command_rate(tr, spec.Ts), w / 1e3, s=4, color=color, alpha=0.5,
                      label=f"{label} ({int(out.sum())} of {len(tr)} above the bound)")
        ax[1].scatter(tr.vx, w / 1e3, s=4, color=color, alpha=0.5, label=label)
    for a in ax:
        a.axhline(w_fit / 1e3, color="k", lw=1.0, ls="--", label="fitted bound")
        a.grid(True, lw=0.3)
    ax[0].set_xlabel("command rate |d delta / dt| [rad/s]")
    ax[1].set_xlabel("vx [m/s]")
    ax[0].set_ylabel("equivalent front force beyond the box [kN]")
    ax[0].legend(fontsize=7)
    fig.suptitle(f"residual beyond the box (C {box.C:g}, mu {box.mu:g}, Rmu {box.R_mu:g}); "
                 f"additive bound {w_fit / 1e3:.2f} kN = (vy {box.add_vy:.4f} m/s, "
                 f"r {box.add_r:.4f} rad/s) per step", fontsize=9)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
