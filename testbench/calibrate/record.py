"""Record one-step transitions of a plant FMU driven by an excitation program.

Each segment is a fresh plant instance started at the segment's initial speed (interface
roles ``vx0, vy0 = 0, r0 = 0``) and stepped every ``h`` s. A transition k holds the measured
state at t_k (vx, vy, r [m/s, m/s, rad/s]), the road-wheel command held over [t_k, t_k + h)
[rad], the traction demand [m/s^2], and the measured (vy, r) at t_k + h; where the plant
reports its actual road-wheel angle (interface output role ``delta``), that angle at t_k and
t_k + h (the steering actuator's state; NaN otherwise). ``delta_tire`` is the angle the tire
sees over the step as the controller's model takes it: the command, or with an identified
actuator its step average (:meth:`Transitions.with_actuator`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.actuator import SteeringActuator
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
    delta_act: np.ndarray | None = None  # rad, the plant's actual angle at t_k (NaN: unknown)
    delta_act_next: np.ndarray | None = None  # rad, ... at t_k + h
    delta_tire: np.ndarray | None = None  # rad, the angle in force over the step (the model's)

    def __post_init__(self) -> None:
        nan = np.full(self.vx.shape, math.nan)
        if self.delta_act is None:
            self.delta_act = nan
        if self.delta_act_next is None:
            self.delta_act_next = nan.copy()
        if self.delta_tire is None:
            self.delta_tire = np.array(self.delta, dtype=float)

    def __len__(self) -> int:
        return int(self.vx.size)

    def select(self, mask: np.ndarray) -> Transitions:
        return Transitions(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    def with_actuator(self, act: SteeringActuator | None, h: float) -> Transitions:
        """The transitions with ``delta_tire`` the step average of the actuator ``act`` from
        the recorded actual angle under the held command (None: the command itself, no
        actuator)."""
        if act is None:
            return replace(self, delta_tire=np.array(self.delta, dtype=float))
        avg = np.array([act.average(float(d0), float(c), h)
                        for d0, c in zip(self.delta_act, self.delta, strict=True)])
        return replace(self, delta_tire=avg)


def record(plant_path: Path, interface: PlantInterface, program: list[Segment], h: float,
           kind: str = "auto", progress: Any = None) -> tuple[Transitions, dict[str, str]]:
    """Run every segment of ``program`` on the plant; return the transitions and the plant's
    info (model name, GUID / instantiation token, ...). ``progress``: a tqdm bar advanced by
    one per step (or None)."""
    keys = [f.name for f in fields(Transitions) if f.name != "delta_tire"]
    cols: dict[str, list[float]] = {k: [] for k in keys}
    has_delta = "delta" in interface.outputs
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
                                 ("r_next", y2["r"]), ("segment", float(i)),
                                 ("delta_act", y["delta"] if has_delta else math.nan),
                                 ("delta_act_next", y2["delta"] if has_delta else math.nan)):
                    cols[key].append(val)
                y = y2
                if progress is not None:
                    progress.update(1)
        finally:
            plant.close()
    arrays = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    arrays["segment"] = arrays["segment"].astype(int)
    return Transitions(**arrays), info
