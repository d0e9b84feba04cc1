"""The ECU as its own process on SocketCAN vcan0, against the standard SocketCAN tools.

Marked ``vcan``: ``scripts/test.sh`` runs them through ``scripts/vcan-run.sh`` (a kernel with
vcan0: the host's, or a throwaway user-mode Linux one), the host suite deselects them. Where they
run, vcan0 must be there: its absence fails, it is never a skip.

* lockstep: ``gcmpc-ecu --trigger rx`` and ``gcmpc-bench run --ecu external`` on vcan0 give the
  in-process run's trajectory (the in-process run crosses the same quantizing codec on the
  virtual bus), the envelope held; ``candump -l`` records it, ``cantools decode`` decodes every
  line against the DBC, and the project's own candump logs (the ECU's, the bench's) agree with it
  frame for frame;
* a bad-CRC frame and a frame from a second sender, injected with ``cansend``, are counted by the
  ECU, as its status and diagnostic frames (decoded with cantools) show;
* real time for 10 s: the ECU's deadline share and the bench's missed / late exchanges, printed.

The frames are built from the DBC (cantools, the project's codec), not from byte layouts, and the
CRC is found by its signal name.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from gcmpc_fmu.can.dbc import (
    DBC_PATH,
    MSG_CMD,
    MSG_DIAG,
    MSG_HANDWHEEL,
    MSG_STATUS,
    FrameCodec,
    load_dbc,
)
from gcmpc_fmu.can.secoc import MSG_SYNC, SECURED_SUFFIX
from gcmpc_fmu.can.transport import vcan_available
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CHANNEL = "vcan0"
SLALOM = ROOT / "testbench" / "scenarios" / "slalom.toml"
LOCKSTEP_SECONDS = 4.0  # the first two periods of the paper's slalom: enough to steer both ways
REALTIME_SECONDS = 10.0
ECU_START_TIMEOUT = 180.0  # s: imports and the GCMPC's prepare in a slow kernel
VCAN_HOWTO = "sudo modprobe vcan; sudo ip link add dev vcan0 type vcan; sudo ip link set up vcan0"
# the state and command columns of timeseries.csv compared between the two runs
TRAJECTORY = ("vx", "vy", "r", "psi", "delta_cmd", "delta_applied", "alpha_r", "Fyf")


@pytest.fixture(scope="module", autouse=True)
def vcan0() -> str:
    if not vcan_available(CHANNEL):
        pytest.fail(f"SocketCAN {CHANNEL} is missing: run this through scripts/vcan-run.sh, or "
                    f"create it ({VCAN_HOWTO})")
    for tool in ("candump", "cansend"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} (can-utils) is not installed: run scripts/setup.sh")
    return CHANNEL


def short_slalom(tmp: Path, seconds: float) -> Path:
    """The bundled slalom cut to ``seconds``: the same TOML with another duration."""
    text = SLALOM.read_text()
    text, n = re.subn(r"(?m)^duration\s*=\s*[0-9.]+", f"duration = {seconds}", text)
    assert n == 1, "slalom.toml has no 'duration =' line"
    text = re.sub(r'(?m)^name\s*=\s*"slalom"', 'name = "slalom-short"', text)
    path = tmp / f"slalom-{seconds:g}s.toml"
    path.write_text(text)
    return path


class Ecu:
    """``gcmpc-ecu`` as a child process; ``start`` returns once it listens on the bus."""

    def __init__(self, *args: str, log_dir: Path | None = None) -> None:
        cmd = [str(BIN / "gcmpc-ecu"), "--interface", "socketcan", "--channel", CHANNEL, *args]
        if log_dir is not None:
            cmd += ["--log-dir", str(log_dir)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, cwd=ROOT)
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith("gcmpc-ecu: ready"):
                self._ready.set()
        self._ready.set()

    def wait_ready(self) -> None:
        assert self._ready.wait(ECU_START_TIMEOUT), "gcmpc-ecu did not start"
        assert self.proc.poll() is None, "gcmpc-ecu ended:\n" + "\n".join(self.lines[-30:])

    def stop(self) -> dict[str, str]:
        """SIGTERM, wait, and return the fields of its summary line (``key=value``)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._reader.join(timeout=10)
        summary = [ln for ln in self.lines if ln.startswith("gcmpc-ecu: cycles=")]
        assert summary, "gcmpc-ecu printed no summary:\n" + "\n".join(self.lines[-30:])
        return dict(kv.split("=", 1) for kv in summary[-1].split()[1:])


class Candump:
    """``candump -l vcan0`` in its own folder (it names the file candump-<date>.log)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(["candump", "-l", CHANNEL], cwd=folder,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(0.5)  # its socket is bound once it has parsed the arguments
        assert self.proc.poll() is None, self.proc.stderr.read() if self.proc.stderr else ""

    def stop(self) -> Path:
        self.proc.send_signal(signal.SIGINT)  # candump flushes and closes the file on SIGINT
        self.proc.wait(timeout=30)
        files = sorted(self.folder.glob("candump-*.log"))
        assert len(files) == 1, files
        return files[0]


def bench(scenario: Path, out: Path, *extra: str) -> dict:
    """``gcmpc-bench run`` (its entry point, called in this process: one interpreter start less
    per run in a slow kernel; the ECU is always another process); its summary.json."""
    from testbench.cli import main as gcmpc_bench

    argv = ["run", str(scenario), "--controller", "gcmpc", "--seed", "0", "--out", str(out),
            "--quiet", *extra]
    assert gcmpc_bench(argv) == 0, f"gcmpc-bench {' '.join(argv)} failed"
    return json.loads((out / "summary.json").read_text())


def frames(log: Path) -> list[tuple[int, bytes]]:
    """(identifier, payload) of every line of a candump ``-l`` / ``-L`` log, in order."""
    out = []
    for line in log.read_text().splitlines():
        m = re.match(r"\(\d+\.\d+\) \S+ ([0-9A-Fa-f]+)#([0-9A-Fa-f]*)(\s|$)", line.strip())
        assert m, f"not a candump log line: {line!r}"
        out.append((int(m.group(1), 16), bytes.fromhex(m.group(2))))
    return out


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """The short slalom twice: ECU in-process on the virtual bus, and gcmpc-ecu on vcan0."""
    tmp = tmp_path_factory.mktemp("vcan-lockstep")
    scenario = short_slalom(tmp, LOCKSTEP_SECONDS)
    # no compute budget on either side: the two runs must take the same solver path whatever
    # the load (a CPU-time deadline could fall back on one side only)
    ref = bench(scenario, tmp / "inprocess", "--bus", "virtual", "--deadline-ms", "0")
    box = load_scenario(scenario).box  # the ECU designs on the box the car-side run names
    ecu = Ecu("--trigger", "rx", "--controller", "gcmpc", "--deadline-ms", "0",
              "--add-vy", repr(box.add_vy), "--add-r", repr(box.add_r), log_dir=tmp / "ecu-log")
    dump: Candump | None = None
    try:
        ecu.wait_ready()
        dump = Candump(tmp / "candump")
        t0 = time.perf_counter()
        # lockstep: each step waits for its command; the long wait only matters in a slow kernel
        ext = bench(scenario, tmp / "external", "--bus", "socketcan", "--channel", CHANNEL,
                    "--ecu", "external", "--wait-timeout", "30", "--deadline-ms", "0")
        wall = time.perf_counter() - t0
    finally:
        dump_file = dump.stop() if dump is not None else None
        ecu_summary = ecu.stop()
    print(f"lockstep over {CHANNEL}: {ext['steps']} steps in {wall:.1f} s wall; ECU {ecu_summary}")
    yield {"tmp": tmp, "ref": ref, "ext": ext, "ecu": ecu_summary, "candump": dump_file,
           "steps": ext["steps"]}


def test_external_ecu_on_vcan0_gives_the_inprocess_trajectory(lockstep_run: dict) -> None:
    ref, ext = lockstep_run["ref"], lockstep_run["ext"]
    n = round(LOCKSTEP_SECONDS / 0.02)
    assert ref["completed"] and ext["completed"]
    assert ref["steps"] == ext["steps"] == n
    a = read_timeseries(lockstep_run["tmp"] / "inprocess" / "timeseries.csv")
    b = read_timeseries(lockstep_run["tmp"] / "external" / "timeseries.csv")
    for col in TRAJECTORY:
        x, y = np.asarray(a[col], dtype=float), np.asarray(b[col], dtype=float)
        assert x.shape == y.shape == (n,), col
        assert np.all(np.isfinite(y)), col
        # the same frames crossed the same codec: equal to rounding of the solver's arithmetic
        assert np.allclose(x, y, rtol=1e-9, atol=1e-9), (
            f"{col}: max |external - inprocess| = {np.max(np.abs(x - y)):.3g}")
    assert np.max(np.abs(np.asarray(b["delta_cmd"], dtype=float))) > math.radians(0.5)  # it steered
    # the GCMPC held the envelope over the bus, as in-process
    assert ext["max_abs_r_over_r_max"]["robust"] <= 1.0
    assert ext["max_abs_alpha_r_over_peak"]["true"] <= 1.0
    assert ext["envelope_missed_by"] == {}
    # the solver status crossed the bus too; the bench waits for the command only, so on the
    # first step the status frame that follows it may not have arrived yet ("none")
    ext_status, ref_status = dict(ext["status_counts"]), ref["status_counts"]
    assert ext_status.pop("none", 0) <= 1
    assert set(ext_status) <= set(ref_status) | {"soft", "optimal"}
    # the ECU's wake-up cycle gives its DAQP another warm start: the commands agree to 1e-9, but
    # a solve whose slack sits at the feasibility tolerance may be "soft" on one side only (one
    # such step seen on the refined schedule), besides the one step the status frame lags
    assert all(ref_status.get(k, 0) - 2 <= v <= ref_status.get(k, 0) + 1
               for k, v in ext_status.items())
    # the external ECU ran one cycle per bench step and saw nothing foreign
    ecu = lockstep_run["ecu"]
    # plus the one wake-up cycle of the first exchange (testbench/can_path.py: the car-side
    # units transmit once before the ECU's first control cycle)
    assert int(ecu["cycles"]) == n + 1
    assert ecu["mode"] == "ACTIVE"
    for key in ("unknown_id", "wrong_dlc", "second_sender", "out_of_range"):
        assert int(ecu[key]) == 0, (key, ecu)


def test_candump_records_the_run_and_cantools_decodes_every_line(lockstep_run: dict) -> None:
    dump: Path = lockstep_run["candump"]
    n_lines = len(dump.read_text().splitlines())
    # per ECU cycle (the steps and the one wake-up cycle): 3 car-side frames, command, status;
    # a diagnostic frame every 5th cycle
    cycles = lockstep_run["steps"] + 1
    assert n_lines == cycles * 5 + math.ceil(cycles / 5)
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
        stdin=dump.open(), capture_output=True, text=True, check=True, timeout=120,
    ).stdout
    decoded = [ln for ln in out.splitlines() if ln.strip()]
    assert len(decoded) == n_lines
    assert not [ln for ln in decoded if "Unknown frame" in ln or "::" not in ln]
    # every message of the classic-CAN network (this run has no SecOC key, so neither the
    # secured "...Sec" frames nor their synchronization message) was on the bus and decoded
    names = {m.name for m in load_dbc().messages
             if not m.name.endswith(SECURED_SUFFIX) and m.name != MSG_SYNC}
    seen = {ln.split("::", 1)[1].split("(", 1)[0].strip() for ln in decoded}
    assert seen == names
    # cantools' Python API on the same file, strict decoding of every payload
    db = load_dbc()
    for fid, data in frames(dump):
        db.decode_message(fid, data, decode_choices=False)


def test_bench_log_and_candump_agree_frame_for_frame(lockstep_run: dict) -> None:
    tool = frames(lockstep_run["candump"])
    bench_log = frames(lockstep_run["tmp"] / "external" / "sbw.log")
    ecu_log = frames(lockstep_run["tmp"] / "ecu-log" / "sbw-ecu.log")
    assert len(tool) > 0
    # the ECU's log (gcmpc-ecu --log-dir, stopped after the run) holds exactly candump's frames
    assert ecu_log == tool
    # the bench's log too, up to its close: it waits for each step's command, not for the
    # status / diagnostic frames the ECU sends after the last one, which may come after it
    assert bench_log == tool[:len(bench_log)]
    tail = tool[len(bench_log):]
    ecu_after_cmd = {load_dbc().get_message_by_name(n).frame_id for n in (MSG_STATUS, MSG_DIAG)}
    assert len(tail) <= 2 and all(fid in ecu_after_cmd for fid, _ in tail), tail


def _bad_crc_frame(name: str) -> tuple[int, bytes]:
    """A valid frame of message ``name`` (the project's codec: E2E protected) with its CRC
    signal's bits inverted, so only the CRC is wrong."""
    codec = FrameCodec(name)
    msg = load_dbc().get_message_by_name(name)
    crc = [s for s in msg.signals if s.name.upper().endswith("CRC")]
    assert len(crc) == 1, f"{name}: no single *CRC signal in the DBC"
    values = {s.name: 1 for s in msg.signals if s.name.endswith(("SensorOk", "HandsOn"))}
    data, _ = codec.encode(values)
    word = int.from_bytes(data, "little")  # Intel order: the signal's bits by its start bit
    word ^= ((1 << crc[0].length) - 1) << crc[0].start
    bad = word.to_bytes(len(data), "little")
    assert msg.decode(bad, decode_choices=False)[crc[0].name] != \
        msg.decode(data, decode_choices=False)[crc[0].name]
    return codec.frame_id, bad


def cansend(frame_id: int, data: bytes) -> None:
    subprocess.run(["cansend", CHANNEL, f"{frame_id:03X}#{data.hex().upper()}"], check=True,
                   timeout=30)


class StatusWatch:
    """Decodes every ECU status / diagnostic frame on vcan0 with cantools (a thread)."""

    def __init__(self) -> None:
        self.db = load_dbc()
        self.ids = {self.db.get_message_by_name(n).frame_id: n for n in (MSG_STATUS, MSG_DIAG)}
        self.bus = can.Bus(interface="socketcan", channel=CHANNEL)
        self.seen: dict[str, list[dict]] = {MSG_STATUS: [], MSG_DIAG: []}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id in self.ids:
                name = self.ids[msg.arbitration_id]
                self.seen[name].append(self.db.decode_message(msg.arbitration_id, msg.data,
                                                              decode_choices=False))

    def wait_for(self, name: str, pred, timeout: float = 30.0) -> dict:
        start = len(self.seen[name])
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            for sig in self.seen[name][start:]:
                if pred(sig):
                    return sig
            time.sleep(0.05)
        last = self.seen[name][-1] if self.seen[name] else None
        raise AssertionError(f"no {name} frame matched within {timeout} s; last: {last}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.shutdown()


def test_cansend_bad_crc_and_second_sender_are_counted_in_the_status_frame() -> None:
    # The ECU alone on its 20 ms clock (nothing else on the bus: it stays in Init and reports).
    ecu = Ecu("--trigger", "timer", "--controller", "none")
    watch = StatusWatch()
    try:
        ecu.wait_ready()
        first = watch.wait_for(MSG_STATUS, lambda s: True)
        assert first["St_ErrHandwheel"] == 0 and first["St_SecondSender"] == 0
        # 1. a handwheel frame whose CRC is wrong: one E2E error on the handwheel input
        cansend(*_bad_crc_frame(MSG_HANDWHEEL))
        # St_Err* count E2E, timeout and plausibility errors, and the silent channels time out
        # in Init alike: the bad frame shows as one error more on the handwheel channel than on
        # its silent twin, the motion channel
        st = watch.wait_for(MSG_STATUS, lambda s: s["St_ErrHandwheel"] > s["St_ErrMotion"])
        assert st["St_ErrHandwheel"] - st["St_ErrMotion"] == 1
        assert st["St_ErrFeedback"] == st["St_ErrMotion"]
        assert st["St_SecondSender"] == 0
        # 2. a valid command frame from another node: the ECU sends that identifier itself
        cmd_id, cmd, = FrameCodec(MSG_CMD).frame_id, FrameCodec(MSG_CMD).encode({})[0]
        cansend(cmd_id, cmd)
        st = watch.wait_for(MSG_STATUS, lambda s: s["St_SecondSender"] == 1)
        dg = watch.wait_for(MSG_DIAG, lambda s: s["Dg_SecondSender"] >= 1)
        assert dg["Dg_SecondSender"] == 1
        # the flag is a hold, not a latch: it clears once no foreign frame comes
        watch.wait_for(MSG_STATUS, lambda s: s["St_SecondSender"] == 0, timeout=30.0)
    finally:
        watch.close()
        summary = ecu.stop()
    print(f"injection: ECU summary {summary}")
    assert int(summary["second_sender"]) == 1
    assert int(summary["unknown_id"]) == 0 and int(summary["wrong_dlc"]) == 0


def test_realtime_on_vcan0_for_10_s_reports_deadlines(tmp_path: Path) -> None:
    scenario = short_slalom(tmp_path, REALTIME_SECONDS)
    ecu = Ecu("--trigger", "timer", "--controller", "gcmpc")
    try:
        ecu.wait_ready()
        t0 = time.perf_counter()
        summary = bench(scenario, tmp_path / "rt", "--bus", "socketcan", "--channel", CHANNEL,
                        "--ecu", "external", "--realtime")
        wall = time.perf_counter() - t0
    finally:
        ecu_summary = ecu.stop()
    n = round(REALTIME_SECONDS / 0.02)
    ts = read_timeseries(tmp_path / "rt" / "timeseries.csv")
    missed = np.asarray(ts["path_missed"], dtype=float)  # cumulative counts of the CAN path
    late = np.asarray(ts["path_late"], dtype=float)
    print(f"real time on {CHANNEL}, {REALTIME_SECONDS:g} s scenario in {wall:.1f} s wall: "
          f"ECU cycles={ecu_summary['cycles']} deadline_met={ecu_summary['deadline_met']}; "
          f"bench missed={int(missed[-1])} late={int(late[-1])} of {summary['steps']} exchanges")
    # reported, not judged as timing: every step accounted for, every applied angle finite
    assert summary["completed"] and summary["steps"] == n
    assert np.all(np.isfinite(np.asarray(ts["delta_applied"], dtype=float)))
    assert int(ecu_summary["cycles"]) > 0
    assert ecu_summary["deadline_met"] != "n/a"
