"""CAN path benchmark: microseconds per 20 ms step, and the real-time deadline share.

    python -m testbench.perf can [-- --steps 5000 --rt-seconds 60 --log]

Lockstep: one ``CanPath.exchange`` with an in-process ECU and ``PassThrough`` on a virtual bus
covers, for all five frames of a step, encode + E2E protect + send, receive + E2E check + decode,
the ECU's mode logic and monitor, and the rack's fallback rule (target: under 100 us). Reported
with the per-frame codec / E2E costs. Real time: the ECU on its own 20 ms wall-clock thread, the
bench paced to the wall clock for ``--rt-seconds``; reports the share of ECU cycles that met
their deadline and the bench's missed / late commands.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from gcmpc_fmu.can.dbc import MSG_HANDWHEEL, FrameCodec
from gcmpc_fmu.can.e2e import E2EReceiver
from gcmpc_fmu.controller import PassThrough, VehicleMeasurement
from testbench.can_path import CanPath, CanPathConfig
from testbench.control_path import SensorFrame

TARGET_US = 100.0


def _frame(t: float, delta_actual: float) -> SensorFrame:
    dd = math.radians(3.0) * math.sin(2 * math.pi * 0.5 * t)
    return SensorFrame(VehicleMeasurement(t, 20.0, 0.1, 0.05), 1.0, dd, 15 * dd, 0.3, delta_actual)


def bench_lockstep(steps: int, log_dir: Path | None) -> np.ndarray:
    path = CanPath(PassThrough(), CanPathConfig(), log_dir=log_dir)
    times = np.empty(steps)
    delta = 0.0
    for k in range(steps):
        t = k * 0.02
        f = _frame(t, delta)
        t0 = time.perf_counter()
        delta = path.exchange(t, f).delta_applied
        times[k] = time.perf_counter() - t0
    path.close()
    return times * 1e6


def bench_codec(n: int) -> tuple[float, float, float]:
    codec = FrameCodec(MSG_HANDWHEEL)
    rx = E2EReceiver(codec.data_id)
    values = {"Hw_Angle": 123.4, "Hw_Rate": -56.0, "Hw_DriverRwaReq": 7.89, "Hw_SensorOk": 1}
    t0 = time.perf_counter()
    frames = [codec.encode(values)[0] for _ in range(n)]
    t1 = time.perf_counter()
    for d in frames:
        rx.check(d)
    t2 = time.perf_counter()
    for d in frames:
        codec.decode(d)
    t3 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6, (t3 - t2) / n * 1e6


def bench_realtime(seconds: float, log_dir: Path | None) -> dict[str, float]:
    path = CanPath(PassThrough(), CanPathConfig(mode="realtime"), log_dir=log_dir)
    n = max(1, round(seconds / 0.02))
    delta = 0.0
    for k in range(n):
        delta = path.exchange(k * 0.02, _frame(k * 0.02, delta)).delta_applied
    path.close()
    st = path.ecu_stats
    return {
        "ecu_cycles": st.cycles,
        "ecu_deadline_share": st.share_met,
        "ecu_skipped": st.skipped,
        "ecu_max_latency_ms": st.max_latency * 1e3,
        "bench_steps": path.stats.steps,
        "bench_missed": path.stats.missed,
        "bench_late": path.stats.late,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m testbench.perf can")
    p.add_argument("--steps", type=int, default=5000, help="lockstep steps")
    p.add_argument("--rt-seconds", type=float, default=60.0, help="real-time run length [s]")
    p.add_argument("--log", action="store_true", help="also record .log / .blf (in a temp dir)")
    args = p.parse_args(argv)
    if args.steps < 10 or args.rt_seconds < 0:
        p.error("--steps must be >= 10 and --rt-seconds >= 0")
    with tempfile.TemporaryDirectory() as tmp:
        log_dir = Path(tmp) if args.log else None
        us = bench_lockstep(args.steps, log_dir)[5:]  # drop the warm-up steps
        enc, chk, dec = bench_codec(20000)
        print(
            f"lockstep CAN step (5 frames, encode+protect+send+recv+check+decode, ECU, rack): "
            f"mean {us.mean():.1f} us, median {np.median(us):.1f} us, "
            f"p99 {np.percentile(us, 99):.1f} us, max {us.max():.1f} us "
            f"(target < {TARGET_US:.0f} us: {'met' if np.median(us) < TARGET_US else 'NOT met'})"
        )
        print(f"per frame: encode+protect {enc:.1f} us, E2E check {chk:.1f} us, "
              f"decode {dec:.1f} us; codec + E2E for the 5 frames of a step "
              f"{5 * (enc + chk + dec):.1f} us (target < {TARGET_US:.0f} us); the rest of the "
              f"step is python-can's virtual bus (it deep-copies every frame per receiver)")
        if args.rt_seconds > 0:
            rt = bench_realtime(args.rt_seconds, log_dir)
            print(
                f"real time {args.rt_seconds:g} s: ECU cycles {rt['ecu_cycles']}, deadline met "
                f"{100 * rt['ecu_deadline_share']:.2f} % (skipped {rt['ecu_skipped']}, max latency "
                f"{rt['ecu_max_latency_ms']:.2f} ms); bench steps {rt['bench_steps']}, missed "
                f"{rt['bench_missed']}, late {rt['bench_late']}"
            )
    return 0
