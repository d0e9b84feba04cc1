"""The inputs a controller is stepped with, recorded to replay them into other controllers.

    with recorded_inputs(ctrl) as calls:
        run_scenario(setup, out_dir, controller=ctrl)
    # calls: [(vx, vy, r, delta_driver), ...], one per step

Each entry is the measured longitudinal and lateral speed [m/s], the yaw rate [rad/s] and the
driver's road-wheel request [rad] (ISO 8855, as :class:`gcmpc_fmu.controller.VehicleMeasurement`)
of one ``step`` call, as floats, in call order. The benchmarks and tests that compare two
controllers on the same inputs (``testbench/perf``) record them here.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["Inputs", "recorded_inputs"]

Inputs = list[tuple[float, float, float, float]]


@contextmanager
def recorded_inputs(controller: Any) -> Iterator[Inputs]:
    """Within the block, every ``controller.step(meas, delta_driver)`` appends its inputs to
    the yielded list (and returns the controller's own command); the controller's ``step`` is
    put back when the block ends, also on an error."""
    calls: Inputs = []
    step = controller.step

    def recorder(meas: Any, delta_driver: float) -> Any:
        calls.append((float(meas.vx), float(meas.vy), float(meas.r), float(delta_driver)))
        return step(meas, delta_driver)

    controller.step = recorder
    try:
        yield calls
    finally:
        controller.step = step
