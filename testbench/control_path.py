"""The seam between the co-simulation master and whatever computes the steering command.

Every step (the run setup's, 20 ms in the bundled scenarios) the master hands the control path
what the car's sensors and the driver produce, and gets back the road-wheel angle to apply to the
plant FMU's steering input. ``DirectPath`` calls the
controller in-process; the CAN path (``testbench.can_path``) carries the same exchange over a
python-can bus (handwheel frame -> ECU -> command frame -> rack actuator), so the master does not
know which one it drives. Units: SI, ISO 8855 signs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from gcmpc_fmu.controller import SteeringCommand, SteeringController, VehicleMeasurement


@dataclass(frozen=True)
class SensorFrame:
    """Everything the car side publishes at one control instant."""

    meas: VehicleMeasurement  # motion sensor: vx, vy, r
    ay: float  # m/s^2, lateral acceleration (sensor unit)
    delta_driver: float  # rad, driver's road-wheel angle request (handwheel / steering ratio)
    handwheel_angle: float  # rad, handwheel angle as the driver holds it (steering ratio x request)
    handwheel_rate: float  # rad/s, of the handwheel
    delta_actual: float  # rad, actual road-wheel angle (rack actuator feedback)


@dataclass
class PathResult:
    """What the control path returns: the road-wheel angle to apply and the ECU's view."""

    delta_applied: float  # rad, what the rack actuator applies to the plant
    command: SteeringCommand  # the controller's output (as decoded on the car side, for CAN)
    info: dict[str, float | str] = field(default_factory=dict)  # e.g. ECU mode, E2E counters


class ControlPath(Protocol):
    """One exchange per control period; ``close`` releases buses and log files."""

    def exchange(self, t: float, frame: SensorFrame) -> PathResult: ...

    def close(self) -> None: ...


class DirectPath:
    """The controller called in-process, no bus: the reference for every other path."""

    def __init__(self, controller: SteeringController) -> None:
        self.controller = controller

    def exchange(self, t: float, frame: SensorFrame) -> PathResult:
        cmd = self.controller.step(frame.meas, frame.delta_driver)
        return PathResult(delta_applied=cmd.delta, command=cmd)

    def close(self) -> None:
        return None
