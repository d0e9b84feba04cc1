"""CanPath: closed loop against DirectPath, bus logs, rack fallback, real time, multi-process."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from scipy.linalg import expm

from gcmpc_fmu.can.dbc import DBC_PATH
from gcmpc_fmu.can.transport import vcan_available
from gcmpc_fmu.controller import PassThrough, VehicleMeasurement
from gcmpc_fmu.vehicle import VehicleParams
from testbench.can_path import CanPath, CanPathConfig
from testbench.control_path import DirectPath, SensorFrame

DT = 0.02
VX = 20.0
Q_RAD = math.radians(0.01)  # LSB of Hw_DriverRwaReq and Cmd_RoadWheelAngle
ROOT = Path(__file__).resolve().parents[1]


def linear_plant() -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold linear single-track (Table II) at VX: x = [vy, r], u = delta."""
    p = VehicleParams()
    Cf, Cr, a, b, m, Iz = p.Cf, p.Cr, p.a, p.b, p.m, p.Iz
    A = np.array(
        [
            [-(Cf + Cr) / (m * VX), (b * Cr - a * Cf) / (m * VX) - VX],
            [(b * Cr - a * Cf) / (Iz * VX), -(a * a * Cf + b * b * Cr) / (Iz * VX)],
        ]
    )
    B = np.array([Cf / m, a * Cf / Iz])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A * DT, B * DT
    E = expm(M)
    return E[:2, :2], E[:2, 2]


def driver(t: float) -> float:
    return math.radians(3.0) * math.sin(2 * math.pi * 0.5 * t) + math.radians(0.4)


def closed_loop(path, n: int) -> tuple[np.ndarray, np.ndarray]:
    Ad, Bd = linear_plant()
    x = np.zeros(2)
    delta = 0.0
    xs, ds = [], []
    for k in range(n):
        t = k * DT
        dd = driver(t)
        frame = SensorFrame(
            VehicleMeasurement(t, VX, float(x[0]), float(x[1])),
            ay=0.0, delta_driver=dd, handwheel_angle=15 * dd, handwheel_rate=0.0,
            delta_actual=delta,
        )
        delta = path.exchange(t, frame).delta_applied
        x = Ad @ x + Bd * delta
        xs.append(x.copy())
        ds.append(delta)
    path.close()
    return np.array(xs), np.array(ds)


def quantization_bound(n: int) -> np.ndarray:
    """Worst-case |x_can - x_direct| per step for input errors of at most half an LSB."""
    Ad, Bd = linear_plant()
    acc, out, g = np.zeros(2), [], Bd.copy()
    for _ in range(n):
        acc = acc + np.abs(g)
        out.append(acc.copy())
        g = Ad @ g
    return 0.5 * Q_RAD * np.array(out)


N = 250


def test_closed_loop_matches_direct_path_within_quantization(tmp_path: Path) -> None:
    x_ref, d_ref = closed_loop(DirectPath(PassThrough()), N)
    path = CanPath(PassThrough(), CanPathConfig(), log_dir=tmp_path)
    x_can, d_can = closed_loop(path, N)
    assert np.all(np.abs(d_can - d_ref) <= 0.5 * Q_RAD + 1e-12)
    assert np.all(np.abs(x_can - x_ref) <= quantization_bound(N) + 1e-12)
    assert np.max(np.abs(d_can - d_ref)) > 0  # it really went through the quantized bus
    assert path.stats.missed == 0 and path.stats.steps == N


def test_log_decodes_with_cantools_cli_and_blf_matches(tmp_path: Path) -> None:
    path = CanPath(PassThrough(), {"interface": "virtual"}, log_dir=tmp_path)
    _, d_can = closed_loop(path, 20)
    log = (tmp_path / "sbw.log").read_text()
    n_lines = len(log.splitlines())
    # a wake-up cycle and 20 steps: 3 car-side + cmd + status per cycle, diag every 5th
    assert n_lines == 21 * 5 + 5
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
        input=log, capture_output=True, text=True, check=True, timeout=60,
    ).stdout
    decoded = [ln for ln in out.splitlines() if "::" in ln]
    assert len(decoded) == n_lines
    assert "Unknown frame" not in out
    cmd_lines = [ln for ln in decoded if "SBW_RoadWheelCmd(" in ln]
    assert len(cmd_lines) == 21 and "Cmd_Mode: Init" in cmd_lines[0]
    cmd_lines = cmd_lines[1:]  # the wake-up cycle's Init command is not applied
    assert all("Cmd_Mode: Active" in ln for ln in cmd_lines)
    cli_deg = [float(ln.split("Cmd_RoadWheelAngle: ")[1].split(" deg")[0]) for ln in cmd_lines]
    assert np.allclose(cli_deg, np.degrees(d_can), atol=1e-9)  # the rack applied what was sent
    blf = list(can.BLFReader(str(tmp_path / "sbw.blf")))
    assert len(blf) == n_lines
    assert [m.arbitration_id for m in blf][:6] == [0x0D0, 0x0C0, 0x0B0, 0x0A0, 0x100, 0x101]


def test_realtime_inprocess_runs_and_accounts_every_step(tmp_path: Path) -> None:
    n = 25
    path = CanPath(PassThrough(), {"mode": "realtime"}, log_dir=tmp_path)
    seen_cmds: set[int] = set()
    for k in range(n):
        dd = math.radians(0.1 * k)
        r = path.exchange(k * DT, SensorFrame(VehicleMeasurement(k * DT, VX, 0, 0), 0.0, dd,
                                              15 * dd, 0.0, 0.0))
        assert math.isfinite(r.delta_applied)
        seen_cmds.add(round(math.degrees(r.delta_applied) * 100))
    path.close()
    assert path.stats.steps == n
    assert path.ecu_stats.cycles > 0
    # every applied angle is a quantized driver request the bench sent (or 0 before the first)
    assert seen_cmds <= {round(10 * k) for k in range(n)}
    assert (tmp_path / "sbw.log").stat().st_size > 0


def test_bad_config_is_refused() -> None:
    with pytest.raises(ValueError, match="mode"):
        CanPathConfig(mode="fast")
    with pytest.raises(ValueError, match="inter-process"):
        CanPathConfig(ecu="external")
    with pytest.raises(ValueError, match="unknown CAN path setting"):
        CanPath(PassThrough(), {"bitrate": 1})
    with pytest.raises(ValueError, match="unknown python-can interface"):
        CanPath(PassThrough(), {"interface": "nonesuch", "channel": "x"})


EXTERNAL_SCRIPT = r"""
import json, math, subprocess, sys, time
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
from test_can_path import closed_loop, quantization_bound, N_EXT
from testbench.can_path import CanPath, CanPathConfig
from testbench.control_path import DirectPath
from gcmpc_fmu.can.transport import BusConfig
from gcmpc_fmu.controller import PassThrough
import numpy as np
ecu = subprocess.Popen([sys.executable, "-m", "gcmpc_fmu.can.cli", "--interface", {iface!r},
                        "--channel", {channel!r}, "--trigger", "rx", "--duration", "120",
                        "--controller", "none", *{key_args!r}], stdout=subprocess.PIPE,
                       text=True)
while not ecu.stdout.readline().startswith("gcmpc-ecu: ready"):  # listening: start the car
    assert ecu.poll() is None, "gcmpc-ecu ended before it was ready"
try:
    from gcmpc_fmu.can.secoc import SecOcConfig, load_key
    secoc = SecOcConfig(load_key(env="SBW_TEST_KEY")) if {key_args!r} else None
    cfg = CanPathConfig(bus=BusConfig({iface!r}, {channel!r}), ecu="external", wait_timeout=30.0,
                        secoc=secoc)
    x_can, d_can = closed_loop(CanPath(None, cfg), N_EXT)
    x_ref, d_ref = closed_loop(DirectPath(PassThrough()), N_EXT)
    ok = bool(np.all(np.abs(x_can - x_ref) <= quantization_bound(N_EXT) + 1e-12))
    print(json.dumps({{"ok": ok, "dmax": float(np.max(np.abs(d_can - d_ref)))}}))
finally:
    ecu.terminate(); ecu.wait(10)
"""
N_EXT = 60


def _run_external(iface: str, channel: str, prefix: list[str], auth: bool = False) -> dict:
    key_args = ["--key-env", "SBW_TEST_KEY"] if auth else []
    script = EXTERNAL_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"), iface=iface,
                                    channel=channel, key_args=key_args)
    env = dict(os.environ, SBW_TEST_KEY="000102030405060708090a0b0c0d0e0f")  # a test key
    res = subprocess.run([*prefix, sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=240, cwd=ROOT, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    assert lines, res.stdout + res.stderr[-3000:]
    return json.loads(lines[-1])


VCAN_HOWTO = "modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0"


@pytest.mark.vcan  # run through scripts/vcan-run.sh (scripts/test.sh does)
def test_two_processes_over_socketcan_vcan0() -> None:
    assert vcan_available("vcan0"), f"no SocketCAN vcan0 here ({VCAN_HOWTO})"
    out = _run_external("socketcan", "vcan0", [])
    assert out["ok"] and out["dmax"] <= 0.5 * Q_RAD + 1e-12


def _netns_available() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip not installed"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"],
                           capture_output=True, timeout=20)
    if probe.returncode != 0:
        return f"cannot create a network namespace: {probe.stderr.decode().strip()}"
    return None


_NETNS = _netns_available() if os.name == "posix" else "not POSIX"


@pytest.mark.skipif(_NETNS is not None, reason=f"udp_multicast needs a private netns: {_NETNS}")
@pytest.mark.parametrize("auth", [False, True], ids=["classic", "authenticated"])
def test_two_processes_over_udp_multicast_in_a_private_netns(auth: bool) -> None:
    # the namespace's only interface is lo; multicast is routed onto it, never onto a host NIC
    prefix = ["unshare", "-n", "sh", "-c",
              'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$@"', "sh"]
    out = _run_external("udp_multicast", "239.74.163.2", prefix, auth)
    assert out["ok"] and out["dmax"] <= 0.5 * Q_RAD + 1e-12
