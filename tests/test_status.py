"""The solver-status vocabulary: read from the DBC; every status the DAS emits survives the bus."""

from __future__ import annotations

import re

import pytest

from gcmpc_fmu import das, status
from gcmpc_fmu.can import ecu
from gcmpc_fmu.can.dbc import MSG_STATUS, FrameCodec, load_dbc
from gcmpc_fmu.controller import PassThrough, VehicleMeasurement


def test_enum_is_the_dbc_value_table() -> None:
    sig = load_dbc().get_message_by_name(MSG_STATUS).get_signal_by_name("St_SolverStatus")
    table = {int(k): str(v) for k, v in sig.choices.items()}
    assert {int(s): status.name_of(s) for s in status.SolverStatus} == table
    assert max(table) <= sig.maximum  # every code is inside the signal's range


@pytest.mark.parametrize("name", sorted(set(das.STATUSES) | {"passthrough"}))
def test_every_emitted_status_survives_encode_decode(name: str) -> None:
    assert re.fullmatch(r"[a-z-]+", name)
    assert status.code_of(name) != int(status.SolverStatus.OTHER), name  # named on the bus
    codec = FrameCodec(MSG_STATUS)
    data, clamped = codec.encode({"St_SolverStatus": status.code_of(name)})
    assert clamped == []
    dec = codec.decode(data)
    assert dec.out_of_range == ()
    assert ecu.SOLVER_NAMES[int(dec.signals["St_SolverStatus"])] == name


def test_unknown_names_map_to_other_and_back() -> None:
    assert status.name_of(status.code_of("no-such-status")) == "other"


def test_low_speed_status_is_the_vocabularys(tmp_path) -> None:
    ctl = das.make_gcmpc(cache_dir=tmp_path, vx_grid=(10.0,), alpha_grid_deg=(0.0,))
    cmd = ctl.step(VehicleMeasurement(t=0.0, vx=1.0, vy=0.0, r=0.0), 0.05)
    assert cmd.status == "passthrough-low-speed" and cmd.status in das.STATUSES
    assert PassThrough().step(VehicleMeasurement(0.0, 20.0, 0.0, 0.0), 0.1).status == "passthrough"
