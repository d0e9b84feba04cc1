"""Record one-step transitions of a plant FMU driven by an excitation program.

Each segment is a fresh plant instance started at the segment's initial speed (interface
roles ``vx0, vy0 = 0, r0 = 0``) and stepped every ``h`` s. A transition k holds the measured
state at t_k (vx, vy, r [m/s, m/s, rad/s]), the road-wheel command held over [t_k, t_k + h)
[rad], the traction demand [m/s^2], and the measured (vy, r) at t_k + h.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from testbench.calibrate.excitation import Segment
from testbench.plant import open_plant
from testbench.plant_interface import PlantInterface


@dataclass
class Transitions:
    """Recorded one-step transitions (arrays of equal length)."""

    vx: np.ndarray
    vy: np.ndarray
    r: np.ndarray
    delta: np.ndarray  # rad, applied road-wheel command
    ax_cmd: np.ndarray  # m/s^2
    vy_next: np.ndarray
    r_next: np.ndarray
    segment: np.ndarray  # index of the segment (speed) a transition belongs to

    def __len__(self) -> int:
        return int(self.vx.size)

    def select(self, mask: np.ndarray) -> Transitions:
        return Transitions(**{k: getattr(self, k)[mask] for k in self.__dataclass_fields__})


def record(plant_path: Path, interface: PlantInterface, program: list[Segment], h: float,
           kind: str = "auto", progress: Any = None) -> tuple[Transitions, dict[str, str]]:
    """Run every segment of ``program`` on the plant; return the transitions and the plant's
    info (model name, GUID / instantiation token, ...). ``progress``: a tqdm bar advanced by
    one per step (or None)."""
    cols: dict[str, list[float]] = {k: [] for k in Transitions.__dataclass_fields__}
    info: dict[str, str] = {}
    for i, seg in enumerate(program):
        plant = open_plant(plant_path, interface=interface, kind=kind)
        try:
            info = plant.info.as_dict()
            for role, v in seg.tires.scales(0.0).items():
                plant.set_input(role, v)
            plant.start(0.0, {"vx0": float(seg.v_ref[0]), "vy0": 0.0, "r0": 0.0})
            y = plant.outputs()
            for k in range(seg.steering.size):
                t = k * h
                delta = float(seg.steering[k])
                ax = seg.traction_demand(k, y["vx"])
                plant.set_input("steering", delta)
                plant.set_input("accel", ax)
                for role, v in seg.tires.scales(t).items():
                    plant.set_input(role, v)
                plant.step(t, h)
                y2 = plant.outputs()
                for key, val in (("vx", y["vx"]), ("vy", y["vy"]), ("r", y["r"]),
                                 ("delta", delta), ("ax_cmd", ax), ("vy_next", y2["vy"]),
                                 ("r_next", y2["r"]), ("segment", float(i))):
                    cols[key].append(val)
                y = y2
                if progress is not None:
                    progress.update(1)
        finally:
            plant.close()
    arrays = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    arrays["segment"] = arrays["segment"].astype(int)
    return Transitions(**arrays), info
