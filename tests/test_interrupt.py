"""A stopped run keeps what it wrote, and says so (docs/running.md, "Stopping a run").

SIGTERM (``kill``, ``timeout``, a CI limit) and SIGINT (Ctrl-C) end ``gcmpc-bench run`` with its
summary written (``completed`` false, ``error`` naming the signal), its bus logs closed and
readable, one line on stderr and exit status 128 + the signal; a terminated campaign leaves no
worker process behind; a run refused at set-up leaves the folder it was pointed at as it was.
No timing is asserted: the subprocess tests wait (generously) for the run to have written rows.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from _bench_helpers import run_bench

from testbench import cli
from testbench.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}

LONG = """
[scenario]
name = "long"
duration = 60.0
step = 0.02
[initial]
vx = 10.0
[driver]
kind = "sine"
amplitude_deg = 10.0
frequency_hz = 0.5
[tires]
variation = "uniform"
"""

SHORT = LONG.replace("duration = 60.0", "duration = 1.0").replace('"long"', '"short"')


def _wait_for(cond, what: str, proc: subprocess.Popen | None = None,
              timeout: float = 120.0) -> None:
    """Wait (polling) until ``cond()`` holds; fail if ``proc`` ends first or after ``timeout``."""
    end = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: the process ended first (rc {proc.returncode}): "
                        f"{proc.stderr.read().decode()[-2000:] if proc.stderr else ''}")
        if time.monotonic() > end:
            pytest.fail(f"{what}: not after {timeout} s")
        time.sleep(0.05)


def _rows(csv: Path) -> int:
    try:
        return max(0, len(csv.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "testbench.cli", *args], cwd=REPO, env=ENV,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def _children(pid: int) -> list[int]:
    """The pids of the processes below ``pid`` (psutil if installed, else /proc)."""
    try:
        import psutil

        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except ImportError:
        out, todo = [], [pid]
        while todo:
            parent = todo.pop()
            for d in Path("/proc").iterdir():
                if d.name.isdigit():
                    try:
                        ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                    except (OSError, IndexError, ValueError):
                        continue
                    if ppid == parent:
                        out.append(int(d.name))
                        todo.append(int(d.name))
        return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"

def _terminate_pool_client(proc: subprocess.Popen, ready: Callable[[], bool], what: str) -> None:
    """SIGTERM a pool client once ``ready()``; assert it exits 143 without a traceback and
    leaves none of its worker processes alive 2 s later (killed here if it did)."""
    kids: list[int] = []
    try:
        _wait_for(ready, what, proc)
        kids = _children(proc.pid)
        assert len(kids) >= 2  # the two workers (and multiprocessing's resource tracker)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
        time.sleep(2.0)
        alive = [k for k in kids if _alive(k)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in kids:  # a failing test must not leave them behind either
            if _alive(k):
                os.kill(k, signal.SIGKILL)
    err = proc.stderr.read().decode()
    assert alive == [], f"worker processes still alive after the client ended: {alive}"
    assert rc == 143, err
    assert "Traceback" not in err, err



@pytest.mark.parametrize(("sig", "word"), [(signal.SIGTERM, "terminated"),
                                           (signal.SIGINT, "interrupted")])
def test_a_stopped_run_writes_its_summary_and_a_readable_bus_log(tmp_path, sig, word):
    sc = tmp_path / "long.toml"
    sc.write_text(LONG)
    out = tmp_path / "run"
    proc = _start(["run", str(sc), "--controller", "none", "--bus", "local", "--realtime",
                   "--quiet", "--out", str(out)])
    try:
        # two flushes of 50 rows: the run is well inside its loop (1 s of wall clock each)
        _wait_for(lambda: _rows(out / "timeseries.csv") >= 100, "100 rows", proc)
        proc.send_signal(sig)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = proc.stderr.read().decode()
    assert rc == 128 + sig, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"{word} ({sig.name})" in err and str(out) in err
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is False and s["error"] == f"{word} ({sig.name})"
    assert s["steps"] == _rows(out / "timeseries.csv") >= 100
    frames = list(can.BLFReader(str(out / "sbw.blf")))  # closed: its header and last block
    assert len(frames) > 100
    assert (out / "sbw.log").stat().st_size > 0


def test_a_terminated_campaign_leaves_no_worker(tmp_path, plant_fmus):
    spec = tmp_path / "camp.toml"
    spec.write_text(f"""
[campaign]
name = "term"
seed = 3
runs_per_cell = 2000  # far more than run before the signal
controllers = ["none"]
plant = "{plant_fmus['fmi2']}"
[[maneuvers]]
scenario = "slalom"
duration = 20.0
[[tires]]
variation = "uniform"
""")
    out = tmp_path / "camp"
    proc = _start(["campaign", str(spec), "--workers", "2", "--out", str(out), "--quiet",
                   "--no-report"])
    runs = out / "runs.jsonl"
    _terminate_pool_client(proc, lambda: runs.exists()
                           and len(runs.read_text().splitlines()) >= 2, "two finished runs")
    for line in (out / "runs.jsonl").read_text().splitlines():  # every record whole
        json.loads(line)
    for f in (out / "runs").glob("*/summary.json"):  # a run cut short says so
        s = json.loads(f.read_text())
        assert s["completed"] or s["error"] == "terminated (SIGTERM)", (f, s["error"])


def test_a_terminated_regulation_suite_leaves_no_worker_and_its_results_so_far(tmp_path,
                                                                               plant_fmus):
    suite = tmp_path / "reg.toml"
    suite.write_text(f"""
[regulation]
name = "term"
plants = ["{plant_fmus['fmi2']}"]
controllers = ["none", "nominal"]
procedures = ["fmvss126", "iso3888_2"]
""")
    out = tmp_path / "reg"
    proc = _start(["regulation", str(suite), "--workers", "2", "--out", str(out), "--quiet",
                   "--no-figures"])
    # A is measured in the client; then a job's first run (OUT/plant/ctrl/proc/run/)
    _terminate_pool_client(proc, lambda: any(out.glob("*/*/*/*/timeseries.csv")), "a job's run")
    res = json.loads((out / "results.json").read_text())  # the jobs finished before it
    assert res["completed"] is False and res["stopped"] == "terminated (SIGTERM)"
    assert res["jobs"]["total"] == 6 and res["jobs"]["done"] < 6 and res["errors"] == []
    series = {(r["controller"], r["direction"]) for r in res["fmvss126"]}  # one a job
    assert len(series) + len(res["iso3888_2"]) == res["jobs"]["done"]
    for f in out.glob("*/*/*/*/summary.json"):  # a run cut short says so
        s = json.loads(f.read_text())
        assert s["completed"] or s["error"] == "terminated (SIGTERM)", (f, s["error"])


def _files(d: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(d.iterdir()) if f.is_file()}


def test_a_refused_run_leaves_an_earlier_run_as_it_was(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "run"
    base = ["run", str(sc), "--controller", "none", "--quiet", "--out", str(out)]
    assert cli.main([*base, "--bus", "none"]) == 0
    before = _files(out)
    assert {"timeseries.csv", "summary.json", "figure3.png"} <= set(before)
    nan_vx = tmp_path / "nan_vx.toml"
    nan_vx.write_text(SHORT.replace("vx = 10.0", "vx = nan"))
    for args in ([*base, "--bus", "none", "--seed", "-1"],
                 [*base, "--bus", "bogus"],
                 ["run", str(nan_vx), "--controller", "none", "--quiet", "--out", str(out),
                  "--bus", "none"]):
        capsys.readouterr()
        try:
            rc = cli.main(args)
        except SystemExit as exc:  # refused by the argument parser
            rc = exc.code
        assert rc == 2, args
        err = capsys.readouterr().err
        assert "error:" in err and "Traceback" not in err, (args, err)
        assert _files(out) == before, args


def test_a_new_run_replaces_every_file_of_the_earlier_one(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "run"
    base = ["run", str(sc), "--controller", "none", "--quiet", "--out", str(out)]
    assert cli.main([*base, "--bus", "local"]) == 0
    assert (out / "sbw.blf").exists()
    (out / "notes.txt").write_text("mine")
    assert cli.main([*base, "--bus", "none"]) == 0
    names = {f.name for f in out.iterdir()}
    assert "sbw.blf" not in names and "sbw.log" not in names  # not this run's
    assert (out / "notes.txt").read_text() == "mine"  # not the bench's: kept


@pytest.mark.parametrize(("sig", "error"), [(None, "interrupted (SIGINT)"),
                                            (signal.SIGTERM, "terminated (SIGTERM)")])
def test_an_interrupt_mid_run_is_named_in_the_summary(tmp_path, plant_fmus, sig, error):
    from testbench.master import Stopped

    exc = KeyboardInterrupt() if sig is None else Stopped(sig)  # Ctrl-C, the SIGTERM handler's
    sc = load_scenario("slalom").with_overrides(duration=2.0)

    def hook(k, plant):
        if k == 60:
            raise exc

    with pytest.raises(KeyboardInterrupt) as info:
        run_bench(sc, tmp_path, plant_fmus["fmi2"], controller="none", step_hook=hook)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["completed"] is False and s["error"] == error
    assert s["steps"] == _rows(tmp_path / "timeseries.csv") == 60
    if isinstance(exc, Stopped):
        assert info.value.out_dirs == [tmp_path]


def test_a_signal_during_the_clean_up_waits_for_it():
    from testbench.master import STOP, Stopped, stop_on_signals

    before = signal.getsignal(signal.SIGTERM)
    done = False
    with stop_on_signals() as stop, pytest.raises(Stopped) as info, STOP.held():
        os.kill(os.getpid(), signal.SIGTERM)
        _wait_for(lambda: stop.signum is not None, "the handler")
        done = True  # reached: the signal was held back
    assert done and info.value.signum == signal.SIGTERM and info.value.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) is before  # the handlers are put back
