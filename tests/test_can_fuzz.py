"""Hypothesis fuzzing of the receive paths: random identifiers, lengths and payloads (raw and with
a correct E2E CRC) never crash a node and never put NaN or out-of-range values on the bus.

Derandomized (the examples are a function of the test, the same on every run: no test passes or
fails by the draw; Hypothesis prints the failing example). The large run (>= 100,000 frames) is
``python -m testbench.perf can -- --fuzz-frames N``."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_can_ecu import Harness

from gcmpc_fmu import steering_limits
from gcmpc_fmu.can.dbc import MSG_FEEDBACK, MSG_HANDWHEEL, MSG_MOTION, load_dbc
from gcmpc_fmu.can.e2e import protect
from gcmpc_fmu.can.secoc import SecOcConfig
from gcmpc_fmu.can.transport import BusConfig, make_bus
from testbench.can_nodes import RackActuator
from testbench.perf.can import fuzz

DB = load_dbc()
DATA_IDS = {m.frame_id: int(m.dbc.attributes["E2EDataID"].value) for m in DB.messages
            if "E2EDataID" in m.dbc.attributes}
KNOWN = list(DATA_IDS)

frame_ids = st.one_of(st.sampled_from(KNOWN), st.integers(0, 0x7FF))
payloads = st.binary(min_size=0, max_size=8)
raw_frame = st.tuples(frame_ids, payloads, st.just(False))
# frames that pass the CRC: random content, correct data ID, random counter
protected_frame = st.tuples(
    st.sampled_from(KNOWN), st.binary(min_size=8, max_size=8), st.just(True)
)
cycles = st.lists(st.lists(st.one_of(raw_frame, protected_frame), max_size=12), min_size=1,
                  max_size=6)


def _payload(fid: int, data: bytes, protected: bool) -> bytes:
    if protected:
        d = bytearray(data)
        protect(d, DATA_IDS[fid], d[1] % 15)
        data = bytes(d)
    return data


@settings(max_examples=120, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(cycles, st.booleans())
def test_ecu_survives_random_traffic(traffic, with_good_inputs: bool) -> None:
    h = Harness()
    try:
        for frames in traffic:
            if with_good_inputs:
                h.inputs(1.0)
            for fid, data, prot in frames:
                h.raw(fid, _payload(fid, data, prot))
            out = h.cycle()  # asserts CRC, range and finiteness of everything the ECU sends
            assert abs(math.radians(h.cmd_deg)) <= h.config.monitor.angle_max + 1e-9
            assert out
        s = h.ecu.inbox.stats
        assert s.frames >= sum(len(f) for f in traffic)
    finally:
        h.close()


@settings(max_examples=80, deadline=None, derandomize=True, database=None)
@given(cycles)
def test_rack_survives_random_traffic(traffic) -> None:
    cfg = BusConfig().resolved()
    rack_bus, car = make_bus(cfg), make_bus(cfg)
    rack = RackActuator(rack_bus, DB)
    measured = 0.0
    try:
        for frames in traffic:
            for fid, data, prot in frames:
                if fid not in (DB.get_message_by_name(n).frame_id
                               for n in (MSG_FEEDBACK, MSG_MOTION, MSG_HANDWHEEL)) or prot:
                    car.send(can.Message(arbitration_id=fid, data=_payload(fid, data, prot),
                                         is_extended_id=False))
            rack.poll()
            angle = rack.update(measured)
            assert math.isfinite(angle)
            assert abs(angle) <= steering_limits.ANGLE_MAX + 1e-12  # the rack's own limit
            step = steering_limits.rate_limit(0.0) * rack.period  # the largest of the table
            assert abs(angle - measured) <= step + 1e-12  # no jump, whatever arrived
            measured = angle
            rack.send_feedback(angle)
    finally:
        rack_bus.shutdown()
        car.shutdown()


@pytest.mark.parametrize("authenticated", [False, True])
def test_hostile_traffic_fixed_seed(authenticated: bool) -> None:
    """The benchmark's fuzz (every frame family: random IDs / DLCs / payloads, bad CRC, counter
    repeats and jumps, stale cycles, floods, extended / remote / error / FD frames) on a small,
    fixed-seed draw; its assertions are inside ``fuzz``. The >= 100,000-frame run is
    ``python -m testbench.perf can -- --fuzz-frames 200000``."""
    secoc = SecOcConfig(bytes(range(16))) if authenticated else None
    r = fuzz(2500, seed=11, secoc=secoc)
    assert r["frames"] >= 2500 and r["ecu_frames_checked"] > 0
    # with a key every message the ECU receives is authenticated (the rack feedback too), so no
    # unauthenticated frame reaches the range check: out-of-range values only on classic CAN
    assert r["ecu_unknown_id"] > 0 and (authenticated or r["ecu_out_of_range"] > 0)
    if authenticated:
        assert r["ecu_auth_failed"] > 0
