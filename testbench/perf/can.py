"""CAN path benchmark: the lockstep step, its parts, authentication, the malformed-frame fuzz.

    python -m testbench.perf can [-- --steps 5000 --rt-seconds 60 --log --fuzz-frames N
                                     --fault-matrix]

Lockstep: one ``CanPath.exchange`` with an in-process ECU and ``PassThrough`` covers, for the
five frames of a step, encode + E2E protect + send, receive + E2E check + decode, the ECU's mode
logic and monitor, and the rack's rule and monitor (target: median <= 100 us on the ``local``
bus; python-can's ``virtual`` bus for comparison), then the same with SecOC authentication
(target: <= 1.5 x without) and the MAC generation + verification per frame. ``--fuzz-frames N``
feeds N malformed / hostile frames to an ECU and a rack (:func:`fuzz`) and reports that nothing
crashed and nothing NaN or out of range went on the bus. ``--fault-matrix`` runs the GCMPC
slalom, seeds 0-2, under 5 % and 20 % loss, bursts of 3 and 20 % one-cycle delay and prints the
envelope ratios and the Fault episodes. Real time (``--rt-seconds``, default 0 here): the ECU on
its own 20 ms wall-clock thread, the share of cycles that met their deadline.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import tempfile
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from gcmpc_fmu import steering_limits
from gcmpc_fmu.can.dbc import MSG_CMD, MSG_DIAG, MSG_HANDWHEEL, MSG_STATUS, FrameCodec, load_dbc
from gcmpc_fmu.can.e2e import E2EReceiver, crc_ok, protect
from gcmpc_fmu.can.ecu import EcuConfig, EcuNode
from gcmpc_fmu.can.secoc import (
    SECURED_SUFFIX,
    Authenticator,
    SecOcConfig,
    SecOcReceiver,
    SecOcSender,
)
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.controller import PassThrough, VehicleMeasurement
from testbench.can_nodes import HandwheelUnit, RackActuator, SensorUnit
from testbench.can_path import CanPath, CanPathConfig
from testbench.control_path import SensorFrame

TARGET_US = 100.0
AUTH_RATIO = 1.5
BENCH_KEY = bytes(range(16))  # a benchmark key, never a real one


def _frame(t: float, delta_actual: float) -> SensorFrame:
    dd = math.radians(3.0) * math.sin(2 * math.pi * 0.5 * t)
    return SensorFrame(VehicleMeasurement(t, 20.0, 0.1, 0.05), 1.0, dd, 15 * dd, 0.3, delta_actual)


def bench_lockstep(steps: int, log_dir: Path | None, interface: str = "local",
                   secoc: SecOcConfig | None = None) -> np.ndarray:
    """Wall-clock microseconds per step; :data:`LAST_CPU_US` gets the thread's CPU time per
    step (the figure a shared, loaded machine does not inflate by preemption)."""
    cfg = CanPathConfig(bus=BusConfig(interface), secoc=secoc)
    path = CanPath(PassThrough(), cfg, log_dir=log_dir)
    times = np.empty(steps)
    cpu = np.empty(steps)
    delta = 0.0
    for k in range(steps):
        t = k * 0.02
        f = _frame(t, delta)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        delta = path.exchange(t, f).delta_applied
        times[k] = time.perf_counter() - t0
        cpu[k] = time.thread_time() - c0
    path.close()
    LAST_CPU_US[interface, secoc is not None] = cpu * 1e6
    return times * 1e6


LAST_CPU_US: dict[tuple[str, bool], np.ndarray] = {}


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


def bench_mac(n: int) -> tuple[float, float]:
    auth = Authenticator(BENCH_KEY)
    tx, rx = SecOcSender(auth, 0x1A0), SecOcReceiver(auth, 0x1A0)
    payload = bytes(range(8))
    t0 = time.perf_counter()
    frames = [tx.secure(payload) for _ in range(n)]
    t1 = time.perf_counter()
    for f in frames:
        rx.verify(f)
    t2 = time.perf_counter()
    assert rx.counts.ok == n
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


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


# ------------------------------------------------------------------------------- the fuzz
def _hostile(rng: random.Random, db: Any, codecs: dict[str, FrameCodec],
             secured_ids: list[int]) -> list[can.Message]:
    """One cycle of hostile traffic: one of the fuzz's frame families, drawn by ``rng``."""
    known = [m.frame_id for m in db.messages]
    kind = rng.randrange(9)
    out: list[can.Message] = []

    def msg(fid: int, data: bytes, **kw: Any) -> can.Message:
        return can.Message(arbitration_id=fid, data=data, is_extended_id=kw.pop("ext", False),
                           **kw)

    if kind == 0:  # random identifiers, lengths, payloads
        for _ in range(rng.randrange(1, 6)):
            fid = rng.choice(known) if rng.random() < 0.5 else rng.randrange(0x800)
            out.append(msg(fid, rng.randbytes(rng.randrange(9))))
    elif kind == 1:  # known identifiers, bad CRC
        for _ in range(rng.randrange(1, 4)):
            name = rng.choice(list(codecs))
            d = bytearray(rng.randbytes(8))
            protect(d, codecs[name].data_id, rng.randrange(15))
            d[0] ^= 1 << rng.randrange(8)
            out.append(msg(codecs[name].frame_id, bytes(d)))
    elif kind in (2, 3):  # correct CRC, random content and counter (repeats, jumps)
        for _ in range(rng.randrange(1, 4)):
            name = rng.choice(list(codecs))
            d = bytearray(rng.randbytes(8))
            protect(d, codecs[name].data_id, rng.randrange(15))
            out.append(msg(codecs[name].frame_id, bytes(d)))
    elif kind == 4:  # in-range values, correct CRC, the counter repeated or jumping
        name = rng.choice(list(codecs))
        c = codecs[name]
        c._tx_counter = rng.randrange(15)
        data = c.encode({})[0]
        out += [msg(c.frame_id, data)] * rng.randrange(1, 4)
    elif kind == 5:  # a flood
        fid = rng.choice(known)
        out += [msg(fid, rng.randbytes(8)) for _ in range(rng.randrange(20, 80))]
    elif kind == 6:  # extended, remote, error frames
        fid = rng.choice(known)
        out += [msg(fid, rng.randbytes(8), ext=True),
                msg(fid, b"", is_remote_frame=True),
                can.Message(is_error_frame=True)]
    elif kind == 7:  # FD frames: random, and on the secured identifiers
        for _ in range(rng.randrange(1, 4)):
            fid = rng.choice(secured_ids) if rng.random() < 0.7 else rng.choice(known)
            n = rng.choice((8, 12, 16, 20, 24, 32, 48, 64))
            out.append(msg(fid, rng.randbytes(n), is_fd=True))
    # kind 8: nothing this cycle (stale inputs)
    return out


def fuzz(n_frames: int, seed: int = 0, secoc: SecOcConfig | None = None) -> dict[str, Any]:
    """Feed ``n_frames`` hostile frames (mixed with the good inputs on half of the cycles) to an
    ECU and a rack; raise AssertionError on an exception, a NaN or an out-of-range value on the
    bus or at the rack. Returns counts."""
    rng = random.Random(seed)
    db = load_dbc()
    cfg = BusConfig().resolved()
    ecu_bus, rack_bus, car, spy = (make_bus(cfg) for _ in range(4))
    ecu = EcuNode(ecu_bus, PassThrough(), EcuConfig(diag_every=1, secoc=secoc), db)
    rack = RackActuator(rack_bus, db, secoc=secoc)
    codecs = {n: FrameCodec(n, db) for n in (MSG_CMD, MSG_HANDWHEEL, MSG_STATUS,
                                             "SBW_VehicleMotion", "SBW_RackFeedback")}
    sensor, handwheel = SensorUnit(car, db, secoc), HandwheelUnit(car, db, secoc)
    out_codecs = {db.get_message_by_name(n).frame_id: FrameCodec(n, db)
                  for n in (MSG_CMD, MSG_STATUS, MSG_DIAG)}
    secured_ids = [m.frame_id for m in db.messages if m.is_fd]
    secured_cmd = db.get_message_by_name(MSG_CMD + SECURED_SUFFIX).frame_id
    out_codecs[secured_cmd] = out_codecs[db.get_message_by_name(MSG_CMD).frame_id]
    sent = cycles = checked = 0
    measured = 0.0
    try:
        while sent < n_frames:
            if rng.random() < 0.5:  # the real car too, so that the nodes get to Active
                sensor.send(rng.uniform(0, 40), 0.0, 0.0, 0.0)
                handwheel.send(0.0, 0.0, math.radians(rng.uniform(-45, 45)))
            hostile = _hostile(rng, db, codecs, secured_ids)
            foreign = {id(m) for m in hostile}  # the local bus hands over the same objects
            for m in hostile:
                car.send(m)
                sent += 1
            ecu.poll()
            ecu.step(cycles * 0.02)
            rack.poll()
            angle = rack.update(measured)
            assert math.isfinite(angle) and abs(angle) <= steering_limits.ANGLE_MAX + 1e-12
            assert abs(angle - measured) <= steering_limits.rate_limit(0.0) * 0.02 + 1e-12
            measured = angle
            rack.send_feedback(angle)
            msg = spy.recv(timeout=0.0)
            while msg is not None:  # everything the ECU put on the bus
                codec = out_codecs.get(msg.arbitration_id)
                if id(msg) not in foreign and codec is not None:
                    data = bytes(msg.data)
                    if msg.arbitration_id == secured_cmd:  # the ECU's authenticated command
                        assert secoc is not None and msg.is_fd and len(data) == 12
                        data = data[:8]
                    assert len(data) == 8 and crc_ok(data, codec.data_id)
                    dec = codec.decode(data)
                    assert not dec.out_of_range, (codec.name, dec.out_of_range)
                    assert all(math.isfinite(v) for v in dec.signals.values())
                    checked += 1
                msg = spy.recv(timeout=0.0)
            cycles += 1
    finally:
        for b in (ecu_bus, rack_bus, car, spy):
            b.shutdown()
    s = ecu.inbox.stats
    return {"frames": sent, "cycles": cycles, "ecu_frames_checked": checked,
            "ecu_unknown_id": s.unknown_id, "ecu_wrong_dlc": s.wrong_dlc,
            "ecu_out_of_range": s.out_of_range, "ecu_auth_failed": s.auth_failed,
            "ecu_modes": dict(ecu.stats.cycles), "rack_modes_limited": rack.monitor_limited,
            "rack_latched": rack.latch_count}


# ------------------------------------------------------------------------- the fault matrix
FAULT_CASES = (("loss 5 %", {"loss": 0.05}), ("loss 20 %", {"loss": 0.2}),
               ("burst 3/s", {"burst": 3}), ("delay 20 %", {"delay": 0.2}))


def fault_matrix(seeds: tuple[int, ...] = (0, 1, 2)) -> list[dict[str, Any]]:
    from testbench.bundled_plant import default_plant
    from testbench.cli import make_path_factory
    from testbench.master import run_scenario
    from testbench.run_setup import build_setup
    from testbench.scenario import load_scenario

    sc, plant = load_scenario("slalom"), default_plant()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for label, fault in (("none", {}), *FAULT_CASES):
                settings = {**fault, "seed": seed} if fault else {}
                res = run_scenario(build_setup(sc, plant, "gcmpc", seed=seed),
                                   Path(tmp) / f"{seed}-{label}",
                                   path_factory=make_path_factory("local", None, False,
                                                                  "inprocess", settings))
                s = res.summary
                rows.append({
                    "seed": seed, "fault": label,
                    "r_robust": s["max_abs_r_over_r_max"]["robust"],
                    "alpha_r_true": s["max_abs_alpha_r_over_peak"]["true"],
                    "alpha_f_true": s["max_abs_alpha_f_over_peak"]["true"],
                    "alpha_f_robust": s["max_abs_alpha_f_over_peak"]["robust"],
                    "fault_episodes": s["can"]["ecu"]["episodes"].get("FAULT", 0),
                    "degraded_episodes": s["can"]["ecu"]["episodes"].get("DEGRADED", 0),
                })
    return rows


def _stats(us: np.ndarray) -> str:
    return (f"median {np.median(us):.1f} us, p99 {np.percentile(us, 99):.1f} us, "
            f"max {us.max():.1f} us")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m testbench.perf can")
    p.add_argument("--steps", type=int, default=5000, help="lockstep steps")
    p.add_argument("--rt-seconds", type=float, default=0.0, help="real-time run length [s]")
    p.add_argument("--log", action="store_true", help="also record .log / .blf (in a temp dir)")
    p.add_argument("--fuzz-frames", type=int, default=0, help="malformed-frame fuzz size")
    p.add_argument("--fault-matrix", action="store_true", help="slalom under CAN faults")
    args = p.parse_args(argv)
    if args.steps < 10 or args.rt_seconds < 0 or args.fuzz_frames < 0:
        p.error("--steps must be >= 10, --rt-seconds and --fuzz-frames >= 0")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory() as tmp:
        log_dir = Path(tmp) if args.log else None
        local = bench_lockstep(args.steps, log_dir, "local")[5:]  # drop the warm-up steps
        auth = bench_lockstep(args.steps, log_dir, "local", SecOcConfig(BENCH_KEY))[5:]
        virtual = bench_lockstep(max(10, args.steps // 2), log_dir, "virtual")[5:]
        enc, chk, dec = bench_codec(20000)
        gen, ver = bench_mac(20000)
        ok = np.median(local) <= TARGET_US
        ratio = float(np.median(auth) / np.median(local))
        cpu_local = float(np.median(LAST_CPU_US["local", False][5:]))
        cpu_auth = float(np.median(LAST_CPU_US["local", True][5:]))
        print(f"lockstep CAN step, local bus (5 frames, encode+protect+send+recv+check+decode, "
              f"ECU, rack): {_stats(local)} (target median <= {TARGET_US:.0f} us: "
              f"{'met' if ok else 'NOT met'}); CPU time per step: median {cpu_local:.1f} us "
              f"({cpu_auth:.1f} us authenticated, {cpu_auth / cpu_local:.2f} x)")
        print(f"lockstep CAN step, python-can virtual bus: {_stats(virtual)}")
        print(f"lockstep CAN step, local bus, authenticated (SecOC, CAN FD): {_stats(auth)}; "
              f"{ratio:.2f} x without (target <= {AUTH_RATIO}: "
              f"{'met' if ratio <= AUTH_RATIO else 'NOT met'})")
        print(f"per frame: encode+protect {enc:.1f} us, E2E check {chk:.1f} us, decode "
              f"{dec:.1f} us; MAC generation {gen:.1f} us, verification {ver:.1f} us "
              f"(AES-CMAC, 24-bit truncated)")
        if args.rt_seconds > 0:
            rt = bench_realtime(args.rt_seconds, log_dir)
            print(
                f"real time {args.rt_seconds:g} s: ECU cycles {rt['ecu_cycles']}, deadline met "
                f"{100 * rt['ecu_deadline_share']:.2f} % (skipped {rt['ecu_skipped']}, max latency "
                f"{rt['ecu_max_latency_ms']:.2f} ms); bench steps {rt['bench_steps']}, missed "
                f"{rt['bench_missed']}, late {rt['bench_late']}"
            )
    if args.fuzz_frames:
        for label, secoc in (("classic", None), ("authenticated", SecOcConfig(BENCH_KEY))):
            t0 = time.perf_counter()
            r = fuzz(args.fuzz_frames // 2, seed=1, secoc=secoc)
            dt = time.perf_counter() - t0
            print(f"fuzz ({label}): {r['frames']} hostile frames in {r['cycles']} cycles, "
                  f"{dt:.1f} s: no exception, no NaN, nothing out of range "
                  f"({r['ecu_frames_checked']} ECU frames decoded and checked); {r}")
    if args.fault_matrix:
        print("GCMPC slalom under CAN faults (both directions; envelope ratios; Fault episodes):")
        for row in fault_matrix():
            print("  seed {seed} {fault:10}: |r|/r_max robust {r_robust:.3f}, |alpha_r|/peak "
                  "true {alpha_r_true:.3f}, |alpha_f|/peak true {alpha_f_true:.3f} robust "
                  "{alpha_f_robust:.3f}; Fault episodes {fault_episodes}, Degraded episodes "
                  "{degraded_episodes}".format(**row))
    return 0
