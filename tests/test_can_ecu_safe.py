"""The ECU's clamp safe states with requests beyond the envelope and beyond the rate.

Each test asks for more than the steady-state envelope angle and needs more than one rate step,
so that the clip and the slowest rate are both exercised (docs/can.md, ECU modes): the controller
fallback, EnvelopeClamp after a motion loss (the smallest envelope: the car may have sped up)
and HoldCommand. Deterministic: no random inputs. Angles in deg on the bus, left positive.
"""

from __future__ import annotations

import itertools
import math

import pytest
from test_can_ecu import PERIOD, Harness

from gcmpc_fmu.can.dbc import MSG_HANDWHEEL, MSG_MOTION, MSG_STATUS
from gcmpc_fmu.can.ecu import EcuMode, SafeState
from gcmpc_fmu.can.safe_state import envelope_angle
from gcmpc_fmu.controller import SteeringCommand, VehicleMeasurement

TOL = 0.006  # deg, the encoding's quantum 0.01 deg / 2 plus rounding


def _env_deg(h: Harness, vx: float) -> float:
    return math.degrees(envelope_angle(h.ecu.vehicle, h.ecu.box, vx,
                                       h.config.monitor.angle_max))


def _slowest_step_deg(h: Harness) -> float:
    return math.degrees(min(h.config.monitor.rate_max) * PERIOD)  # 35 deg/s: 0.7 deg/cycle


class BreaksAfter:
    """Passes the driver's request through for ``n`` steps, then fails (NaN or raises)."""

    name = "breaks-after"

    def __init__(self, n: int, failure: str) -> None:
        self.n, self.failure, self.k = n, failure, 0

    def reset(self) -> None: ...

    def step(self, meas: VehicleMeasurement, delta_driver: float) -> SteeringCommand:
        self.k += 1
        if self.k <= self.n:
            return SteeringCommand(delta=float(delta_driver), status="passthrough")
        if self.failure == "raise":
            raise RuntimeError("solver blew up")
        return SteeringCommand(delta=math.nan, Fyf_des=math.nan)


@pytest.mark.parametrize("failure", ["nan", "raise"])
def test_controller_fallback_clips_at_the_slowest_rate_and_is_reported(failure: str) -> None:
    # 20 m/s, the driver asks 10 deg (envelope 3.47 deg); the controller passes it for 40 cycles
    # (the command reaches 10 deg), then fails: the EnvelopeClamp command for each failed cycle,
    # from 10 deg down to 3.47 deg at 0.7 deg per cycle, reported in St_SafeState and the counts
    h = Harness(BreaksAfter(40, failure))
    try:
        env, step = _env_deg(h, 20.0), _slowest_step_deg(h)
        assert env < 10.0 - 3 * step
        for _ in range(41):
            h.inputs(10.0, vx=20.0)
            h.cycle()
        assert h.cmd_deg == pytest.approx(10.0)
        assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.NONE
        seen = [h.cmd_deg]
        n = 30
        for _ in range(n):
            h.inputs(10.0, vx=20.0)
            h.cycle()
            assert h.mode == EcuMode.ACTIVE
            assert h.out[MSG_STATUS]["St_SolverStatus"] == 4  # fallback
            assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.ENVELOPE_CLAMP
            seen.append(h.cmd_deg)
        assert seen[-1] == pytest.approx(env, abs=TOL)  # clipped
        steps = [abs(b - a) for a, b in itertools.pairwise(seen)]
        assert max(steps) <= step + TOL  # at the slowest rate ...
        assert steps[0] == pytest.approx(step, abs=TOL)  # ... and not slower
        assert h.ecu.stats.safe_states == {"ENVELOPE_CLAMP": n}
        assert h.ecu.stats.fallback_cycles == n
    finally:
        h.close()


def test_envelope_clamp_after_motion_loss_uses_the_smallest_envelope() -> None:
    # the review's r7 reproducer: motion lost at 10 m/s, the driver asks 20 deg. The last speed
    # allows 12.84 deg; past the motion window the ECU uses the smallest envelope (1.13 deg, the
    # 40 m/s one), as the rack does for the same loss
    h = Harness()
    try:
        for _ in range(3):
            h.inputs(0.0, vx=10.0)
            h.cycle()
        seen = []
        for _ in range(300):  # 6 s
            h.inputs(20.0, vx=10.0, skip=(MSG_MOTION,))
            h.cycle()
            if h.out[MSG_STATUS]["St_SafeState"] == SafeState.ENVELOPE_CLAMP:
                seen.append(h.cmd_deg)
        smallest = _env_deg(h, math.inf)
        assert smallest == pytest.approx(_env_deg(h, 40.0)) and smallest < _env_deg(h, 10.0)
        assert seen and h.mode == EcuMode.FAULT
        assert max(abs(c) for c in seen[40:]) <= smallest + TOL
        assert seen[-1] == pytest.approx(smallest, abs=TOL)
        steps = [abs(b - a) for a, b in itertools.pairwise(seen)]
        assert max(steps) <= _slowest_step_deg(h) + TOL
    finally:
        h.close()


def test_hold_command_clips_at_the_slowest_rate() -> None:
    # 10 m/s, the command at 6 deg (inside the 12.84 deg envelope there); the handwheel lost
    # (HoldDriverRequest keeps 6 deg), then the motion too: HoldCommand clips the held 6 deg to
    # the smallest envelope (1.13 deg), moving there at the slowest rate (0.7 deg per cycle)
    h = Harness()
    try:
        for _ in range(12):
            h.inputs(6.0, vx=10.0)
            h.cycle()
        assert h.mode == EcuMode.ACTIVE and h.cmd_deg == pytest.approx(6.0)
        for _ in range(h.config.handwheel_hold_cycles + 2):
            h.inputs(vx=10.0, skip=(MSG_HANDWHEEL,))
            h.cycle()
        assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.HOLD_DRIVER_REQUEST
        assert h.cmd_deg == pytest.approx(6.0)
        seen = [h.cmd_deg]
        for _ in range(h.config.motion_fresh_cycles + 30):
            h.inputs(skip=(MSG_MOTION, MSG_HANDWHEEL))
            h.cycle()
            if h.out[MSG_STATUS]["St_SafeState"] == SafeState.HOLD_COMMAND:
                seen.append(h.cmd_deg)
        assert h.out[MSG_STATUS]["St_SafeState"] == SafeState.HOLD_COMMAND
        step = _slowest_step_deg(h)
        smallest = _env_deg(h, math.inf)
        assert seen[-1] == pytest.approx(smallest, abs=TOL)  # clipped
        steps = [abs(b - a) for a, b in itertools.pairwise(seen)]
        assert max(steps) <= step + TOL  # at the slowest rate
        assert max(steps) == pytest.approx(step, abs=TOL)
    finally:
        h.close()
