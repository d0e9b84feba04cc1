"""Where the ECU's rate limiter starts after Init: only from a usable, consistent feedback frame.

A CRC-correct feedback frame is not evidence of the rack's angle (SBW_RackFeedback may be
spoofed, and in Init its E2E state machine has not validated it). The start is the rack's
angle only when the frame is usable (E2E valid, fresh, a rack status that measures) and
consistent (inside the rack's angle limit at the speed and inside the steady-state envelope
angle of the driver's request); otherwise the driver's request clipped to the envelope angle.
Deterministic: no random inputs. Angles in deg on the bus, left positive; speeds in m/s.
"""

from __future__ import annotations

import math

import pytest
from test_can_ecu import PERIOD, Harness

from gcmpc_fmu.can.dbc import MSG_FEEDBACK, MSG_HANDWHEEL, MSG_STATUS
from gcmpc_fmu.can.ecu import EcuMode
from gcmpc_fmu.can.safe_state import envelope_angle

TOL = 0.006  # deg, the encoding's quantum 0.01 deg / 2 plus rounding


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def _env_deg(h: Harness, vx: float) -> float:
    return math.degrees(envelope_angle(h.ecu.vehicle, h.ecu.box, vx,
                                       h.config.monitor.angle_max))


def _step_deg(h: Harness, vx: float) -> float:
    return math.degrees(h.ecu.monitor.rate_limit(vx) * PERIOD)


def test_spoofed_feedback_at_start_up_does_not_steer(h: Harness) -> None:
    # the review's r8 reproducer on one bus: feedback frames of 35 deg with a correct CRC and
    # counter (what a keyless sender produces), the driver at 0 deg, 20 m/s. Before the fix the
    # ECU commanded 35, 34, 33, ... deg.
    cmds = []
    for _ in range(10):
        h.inputs(0.0, vx=20.0, actual_deg=35.0)
        h.cycle()
        cmds.append(h.cmd_deg)
    assert h.mode == EcuMode.ACTIVE
    assert max(abs(c) for c in cmds) <= TOL, cmds  # Init commands included
    assert h.ecu.start_source == "driver"


def test_inconsistent_feedback_starts_from_the_clipped_driver_request(h: Harness) -> None:
    # driver 10 deg at 20 m/s (beyond the 3.47 deg envelope); the rack reports 30 deg, outside
    # its own range there (14 deg) and 20 deg from the request
    env, step = _env_deg(h, 20.0), _step_deg(h, 20.0)
    for _ in range(2):
        h.inputs(10.0, vx=20.0, actual_deg=30.0)
        h.cycle()
    assert h.mode == EcuMode.ACTIVE
    # the first command: one rate step from the request clipped to the envelope (not 30 - step)
    assert h.cmd_deg == pytest.approx(env + step, abs=TOL)
    assert h.ecu.start_source == "driver"


def test_consistent_feedback_is_the_start(h: Harness) -> None:
    # 20 m/s, driver 2 deg, the rack at 4 deg: within 3.47 deg of the request and 14 deg
    step = _step_deg(h, 20.0)
    for _ in range(2):
        h.inputs(2.0, vx=20.0, actual_deg=4.0)
        h.cycle()
    assert h.mode == EcuMode.ACTIVE
    assert h.cmd_deg == pytest.approx(4.0 - step, abs=TOL)  # no jump from the rack's angle
    assert h.ecu.start_source == "feedback"


@pytest.mark.parametrize("rack_status", [4, 5])  # Fault, SecondSenderLatched
def test_feedback_with_a_bad_rack_status_is_not_the_start(h: Harness, rack_status: int) -> None:
    # 5 m/s: 20 deg would be consistent (envelope 35 deg), but the rack reports no valid rule
    for _ in range(2):
        h.inputs(0.0, vx=5.0, skip=(MSG_FEEDBACK,))
        h.send(MSG_FEEDBACK, {"Fb_RoadWheelAngle": 20.0, "Fb_Status": rack_status})
        h.cycle()
    assert h.mode == EcuMode.ACTIVE
    assert h.cmd_deg == pytest.approx(0.0, abs=TOL)
    assert h.ecu.start_source == "driver"


def test_stale_feedback_is_not_the_start(h: Harness) -> None:
    # feedback (20 deg, consistent at 5 m/s) only in the first two cycles, the handwheel only
    # from the tenth: the frame is 8 cycles old (> feedback_fresh_cycles = 5) at the start
    for _ in range(2):
        h.inputs(0.0, vx=5.0, actual_deg=20.0, skip=(MSG_HANDWHEEL,))
        h.cycle()
    for _ in range(6):
        h.inputs(0.0, vx=5.0, skip=(MSG_HANDWHEEL, MSG_FEEDBACK))
        h.cycle()
        assert h.mode == EcuMode.INIT
    for _ in range(5):  # the handwheel's E2E state machine validates it after a few frames
        h.inputs(0.0, vx=5.0, skip=(MSG_FEEDBACK,))
        h.cycle()
        if h.mode != EcuMode.INIT:
            break
    assert h.mode == EcuMode.ACTIVE
    assert h.ecu.inbox.by_name[MSG_FEEDBACK].age > h.config.feedback_fresh_cycles
    assert h.cmd_deg == pytest.approx(0.0, abs=TOL)
    assert h.ecu.start_source == "driver"
    assert h.out[MSG_STATUS]["St_SafeState"] == 0
