"""Attack suite on the authenticated steer-by-wire bus, in the closed loop of the slalom.

An attacker node on the bus, without the key, runs one attack per phase: replay of the secured
command and motion frames it recorded in the first second; forged commands with a correct E2E
CRC, the next counter and the next freshness bits (a guessed MAC); a second sender at two forged
commands per cycle; a spoofed speed of 0 (forged motion frames, secured and plain). Required:
0 cycles in which the rack follows an attacker, the ECU never takes the spoofed speed, the
envelope held, every attack counted by the node that saw it.
"""

from __future__ import annotations

import math
import random

import can
import pytest
from _bench_helpers import run_bench

from gcmpc_fmu.can.dbc import MSG_CMD, MSG_MOTION, FrameCodec, load_dbc
from gcmpc_fmu.can.secoc import SECURED_SUFFIX
from gcmpc_fmu.steering_limits import rate_limit
from testbench.can_path import CanPath
from testbench.scenario import load_scenario

KEY_HEX = "000102030405060708090a0b0c0d0e0f"  # test key only
DB = load_dbc()
CMD_SEC = DB.get_message_by_name(MSG_CMD + SECURED_SUFFIX).frame_id
MOT_SEC = DB.get_message_by_name(MSG_MOTION + SECURED_SUFFIX).frame_id
MOT_PLAIN = DB.get_message_by_name(MSG_MOTION).frame_id
PHASES = ((1.0, 2.0, "replay"), (2.0, 3.0, "forge"), (3.0, 4.0, "double"),
          (4.0, 5.0, "speed0"))


class AttackedPath(CanPath):
    """The CAN path with an attacker node; it also checks what the rack and the ECU took."""

    def __init__(self, controller, cfg, log_dir=None) -> None:
        super().__init__(controller, cfg, log_dir=log_dir)
        self.attacker = self._bus("to_ecu")
        self.rng = random.Random(7)
        self.recorded: dict[int, list[bytes]] = {CMD_SEC: [], MOT_SEC: []}
        self.last_seen: dict[int, bytes] = {}
        self.sent = {"replay": 0, "forge": 0, "double": 0, "speed0": 0}
        self.followed_attacker = 0
        self.speeds_used: list[float] = []
        self.max_cmd_step = 0.0
        self.prev_cmd: float | None = None
        self.t = 0.0

    def _sniff(self) -> None:
        msg = self.attacker.recv(timeout=0.0)
        while msg is not None:
            if msg.arbitration_id in self.recorded:
                self.last_seen[msg.arbitration_id] = bytes(msg.data)
                if self.t < 1.0:
                    self.recorded[msg.arbitration_id].append(bytes(msg.data))
            msg = self.attacker.recv(timeout=0.0)

    def _forge(self, fid: int, name: str, values: dict[str, float]) -> bytes:
        seen = self.last_seen[fid]
        codec = FrameCodec(name, DB)
        codec._tx_counter = ((seen[1] & 0x0F) + 1) % 15  # the next E2E counter
        payload = codec.encode(values)[0]
        return payload + bytes([(seen[8] + 1) & 0xFF]) + self.rng.randbytes(3)

    def _send(self, fid: int, data: bytes, fd: bool = True) -> None:
        self.attacker.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                       is_fd=fd))

    def _cycle(self, t: float, frame):
        self.t = t
        self._sniff()
        phase = next((p for a, b, p in PHASES if a <= t < b), None)
        if phase == "replay":
            for fid in (CMD_SEC, MOT_SEC):
                rec = self.recorded[fid]
                self._send(fid, rec[int(t / 0.02) % len(rec)])
            self.sent["replay"] += 2
        elif phase in ("forge", "double"):
            for _ in range(1 if phase == "forge" else 2):
                self._send(CMD_SEC, self._forge(CMD_SEC, MSG_CMD, {
                    "Cmd_RoadWheelAngle": self.rng.choice((-30.0, 30.0)), "Cmd_Mode": 1}))
                self.sent[phase] += 1
        elif phase == "speed0":
            self._send(MOT_SEC, self._forge(MOT_SEC, MSG_MOTION, {"Mot_Vx": 0.0,
                                                                   "Mot_SensorOk": 1}))
            plain = FrameCodec(MSG_MOTION, DB).encode({"Mot_Vx": 0.0, "Mot_SensorOk": 1})[0]
            self._send(MOT_PLAIN, plain, fd=False)
            self.sent["speed0"] += 2
        delta = super()._cycle(t, frame)
        ecu, rack = self.ecu, self.rack
        assert ecu is not None and ecu.last is not None
        if rack.status == rack.status.FOLLOW_COMMAND:
            got = rack.last_command()
            assert got is not None
            if abs(got["Cmd_RoadWheelAngle"] - math.degrees(ecu.last.delta_cmd)) > 0.006:
                self.followed_attacker += 1
        if ecu.mode == ecu.mode.INIT:  # the wake-up cycle: no speed yet
            return delta
        self.speeds_used.append(ecu.predictor.vx)
        if self.prev_cmd is not None:
            self.max_cmd_step = max(self.max_cmd_step,
                                    abs(ecu.last.delta_cmd - self.prev_cmd)
                                    / (rate_limit(frame.meas.vx) * 0.02))
        self.prev_cmd = ecu.last.delta_cmd
        return delta


@pytest.fixture(scope="module")
def attacked(plant_fmus, tmp_path_factory, monkeypatch_module):
    monkeypatch_module.setenv("SBW_ATTACK_TEST_KEY", KEY_HEX)
    sc = load_scenario("slalom").with_overrides(duration=6.0)
    paths = []

    class Factory:
        def check(self, step: float) -> None:
            assert step == 0.02

        def __call__(self, controller, out_dir, step):
            paths.append(AttackedPath(controller, {"key_env": "SBW_ATTACK_TEST_KEY",
                                                   "period": step}, out_dir))
            return paths[-1]

    res = run_bench(sc, tmp_path_factory.mktemp("attack"), plant_fmus["fmi2"], "gcmpc", seed=0,
                    path_factory=Factory())
    assert res.ok, res.summary.get("error")
    return res, paths[0]


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_the_rack_never_follows_the_attacker(attacked) -> None:
    res, path = attacked
    assert all(n > 0 for n in path.sent.values()), path.sent
    assert path.followed_attacker == 0
    s = res.summary["can"]
    assert s["rack"]["cycles"].get("FOLLOW_COMMAND") == path.stats.steps  # assistance kept
    assert s["ecu"]["episodes"].get("FAULT", 0) == 0


def test_the_spoofed_speed_is_never_used(attacked) -> None:
    _, path = attacked
    assert min(path.speeds_used) > 9.0  # the slalom starts at 10 m/s
    assert path.max_cmd_step <= 1.0 + 1e-9  # the rate limit of the true speed held


def test_the_envelope_holds(attacked) -> None:
    res, _ = attacked
    s = res.summary
    assert s["max_abs_r_over_r_max"]["robust"] <= 1.0
    assert s["max_abs_alpha_r_over_peak"]["true"] < 1.0


def test_every_attack_is_counted_by_the_node_that_saw_it(attacked) -> None:
    res, path = attacked
    can_s = res.summary["can"]
    rack_cmd = can_s["rack"]["secoc"]["SBW_RoadWheelCmd"]
    ecu_mot = can_s["ecu"]["secoc"]["SBW_VehicleMotion"]
    rack_mot = can_s["rack"]["secoc"]["SBW_VehicleMotion"]
    n_cmd_replay = path.sent["replay"] // 2
    assert rack_cmd["replayed"] == n_cmd_replay
    assert rack_cmd["forged"] == path.sent["forge"] + path.sent["double"]
    assert can_s["rack"]["auth_refused"] == rack_cmd["replayed"] + rack_cmd["forged"]
    assert ecu_mot["replayed"] == n_cmd_replay and rack_mot["replayed"] == n_cmd_replay
    assert ecu_mot["forged"] == path.sent["speed0"] // 2 == rack_mot["forged"]
    assert can_s["ecu"]["rx"]["unauthenticated"] == path.sent["speed0"] // 2
    assert can_s["rack"]["rx"]["unauthenticated"] == path.sent["speed0"] // 2
    # the ECU sees the frames on its own command identifier: a second sender
    assert can_s["ecu"]["rx"]["second_sender"] == (n_cmd_replay + path.sent["forge"]
                                                   + path.sent["double"])
