"""Gain schedule: disk cache rebuilds exactly when a design parameter changes; selection."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

import gcmpc_fmu.schedule as schedule
from gcmpc_fmu.envelope import CostWeights
from gcmpc_fmu.schedule import DesignSpec, load_schedule
from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams

SMALL = DesignSpec(horizon=5, vx_grid=(10.0, 20.0), alpha_grid_deg=(0.0, 2.0))


@pytest.fixture
def counter(monkeypatch):
    calls = {"n": 0}
    real = schedule.compute_design

    def counting(*args, **kw):
        calls["n"] += 1
        return real(*args, **kw)

    monkeypatch.setattr(schedule, "compute_design", counting)
    return calls


def test_cache_rebuilds_only_on_change(tmp_path, monkeypatch, counter) -> None:
    monkeypatch.setenv(schedule.CACHE_ENV, str(tmp_path))
    s1 = load_schedule(SMALL)
    assert counter["n"] == 4 and s1.n_designs == 4
    assert len(list(tmp_path.glob("schedule-*.pkl"))) == 1
    s2 = load_schedule(SMALL)
    assert counter["n"] == 4 and s2.n_designs == 0  # loaded, nothing computed
    for r1, r2 in zip(s1.points, s2.points, strict=True):
        for a, b in zip(r1, r2, strict=True):
            np.testing.assert_array_equal(a.design.K, b.design.K)
            np.testing.assert_array_equal(a.system.F, b.system.F)
    # An equal spec built separately hits the same file.
    load_schedule(DesignSpec(horizon=5, vx_grid=(10, 20), alpha_grid_deg=(0, 2)))
    assert counter["n"] == 4
    changes = [
        replace(SMALL, params=VehicleParams(m=1300.0)),
        replace(SMALL, box=UncertaintyBox(C=0.3)),
        replace(SMALL, weights=CostWeights(W_r=1e5)),
        replace(SMALL, horizon=6),
        replace(SMALL, Ts=0.01),
        replace(SMALL, vx_grid=(10.0, 25.0)),
        replace(SMALL, r_max_form="paper"),
    ]
    keys = {SMALL.key()}
    for i, spec in enumerate(changes, start=1):
        load_schedule(spec)
        assert counter["n"] == 4 + 4 * i, spec
        keys.add(spec.key())
    assert len(keys) == len(changes) + 1
    load_schedule(SMALL)  # the original is still cached
    assert counter["n"] == 4 + 4 * len(changes)


def test_corrupt_cache_is_recomputed(tmp_path, counter) -> None:
    load_schedule(SMALL, directory=tmp_path)
    (f,) = tmp_path.glob("schedule-*.pkl")
    f.write_bytes(b"not a pickle")
    s = load_schedule(SMALL, directory=tmp_path)
    assert counter["n"] == 8 and s.n_designs == 4


def test_key_depends_on_library_source(monkeypatch) -> None:
    k0 = SMALL.key()
    monkeypatch.setattr(schedule, "_source_fingerprint", lambda: "another library version")
    assert SMALL.key() != k0


def test_select_nearest_and_clamped(tmp_path) -> None:
    s = load_schedule(SMALL, directory=tmp_path)
    gp = s.select(12.0, math.radians(1.4))
    assert gp.vx == 10.0 and gp.alpha_hat_r == pytest.approx(math.radians(2.0))
    gp = s.select(100.0, -0.5)
    assert gp.vx == 20.0 and gp.alpha_hat_r == 0.0
    assert gp.system.vx == 20.0 and gp.constraints.o_at(20.0) == pytest.approx(np.ones(6))
    with pytest.raises(ValueError, match="finite"):
        s.select(float("nan"), 0.0)


def test_bad_spec_rejected() -> None:
    with pytest.raises(ValueError, match="vx_grid"):
        DesignSpec(vx_grid=(20.0, 10.0))
    with pytest.raises(ValueError, match="alpha_grid"):
        DesignSpec(alpha_grid_deg=(0.0, 0.0))
    with pytest.raises(ValueError, match="horizon"):
        DesignSpec(horizon=0)


def test_blend_weights_continuous_and_convex() -> None:
    grid = np.array([10.0, 20.0, 30.0])
    xs = np.linspace(5.0, 35.0, 3001)

    def weight_of(x: float, idx: int) -> float:
        return sum(w for i, w in schedule.blend_weights_1d(grid, x, 2.0) if i == idx)

    for x in xs:
        ws = schedule.blend_weights_1d(grid, float(x), 2.0)
        assert sum(w for _, w in ws) == pytest.approx(1.0)
        assert all(0.0 <= w <= 1.0 for _, w in ws)
    for idx in range(3):
        w = np.array([weight_of(float(x), idx) for x in xs])
        assert np.max(np.abs(np.diff(w))) <= 0.5 / 2.0 * (xs[1] - xs[0]) + 1e-12  # Lipschitz
    assert schedule.blend_weights_1d(grid, 15.0, 2.0) == [(0, 0.5), (1, 0.5)]
    assert schedule.blend_weights_1d(grid, 12.9, 2.0) == [(0, 1.0)]
    assert schedule.blend_weights_1d(grid, 15.0, 0.0) == [(0, 1.0)]


def test_infeasible_points_fall_back_to_the_nearest_feasible(tmp_path) -> None:
    # With a 1 deg slip window the design at 5 m/s, |alpha_hat| = 2 deg is infeasible (the
    # uncertainty loop is too large); the schedule keeps it with its error and selects around it.
    spec = DesignSpec(horizon=15, vx_grid=(5.0,), alpha_grid_deg=(0.0, 2.0), slip_window_deg=1.0)
    s = load_schedule(spec, directory=tmp_path)
    bad = s.points[0][1]
    assert bad.design is None and "infeasible" in bad.error
    gp = s.select(5.0, math.radians(2.0))
    assert gp.design is not None and gp.alpha_hat_r == 0.0


def test_cache_key_reads_only_what_enters_a_design(monkeypatch) -> None:
    """Editing the online solver (formulation, backends, the solve) keeps the cached designs:
    the key hashes the design modules, not those; and a design module's change is seen."""
    names = {p.name for p in schedule.design_sources()}
    assert {"design.py", "riccati.py", "margins.py", "afi.py", "envelope.py"} <= names
    online = {"mpc.py", "formulation.py", "condensed.py", "backends.py", "backend_daqp.py",
              "backend_osqp.py", "backend_clarabel.py", "settings.py", "das.py"}
    assert not names & online
    key = SMALL.key()
    real = schedule.design_sources
    # one more design source (any file with other content) changes the key
    monkeypatch.setattr(schedule, "design_sources", lambda: [*real(), schedule.Path(__file__)])
    assert SMALL.key() != key


def test_a_pool_build_equals_the_in_process_build(tmp_path, monkeypatch) -> None:
    """Two processes (one speed row each) give the schedule the in-process build gives, bit for
    bit: every design, model and constraint set."""
    monkeypatch.setattr(schedule, "_POOL_MIN_DESIGNS", 0)
    pools: list[int] = []

    class CountedPool(schedule.ProcessPoolExecutor):
        def __init__(self, n: int, **kw) -> None:  # type: ignore[no-untyped-def]
            pools.append(n)
            super().__init__(n, **kw)

    monkeypatch.setattr(schedule, "ProcessPoolExecutor", CountedPool)
    serial = schedule.build_schedule(SMALL, jobs=1)
    assert pools == []
    pooled = schedule.build_schedule(SMALL, jobs=2)
    assert pools == [2]  # the rows were computed in a pool of two processes
    assert pooled.n_designs == serial.n_designs == 4
    assert _differences(serial.points, pooled.points) == []
    # the comparison sees a changed number deep inside a design
    other = schedule.build_schedule(replace(SMALL, eps_fraction=0.9), jobs=1)
    assert _differences(serial.points, other.points)


def _differences(a: object, b: object, path: str = "points") -> list[str]:
    """The paths where two trees of dataclasses, sequences, dicts, arrays and scalars differ
    (arrays and floats bit for bit, NaN equal to NaN)."""
    if type(a) is not type(b):
        return [f"{path}: {type(a).__name__} != {type(b).__name__}"]
    if dataclasses.is_dataclass(a):
        return [d for f in dataclasses.fields(a)
                for d in _differences(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")]
    if isinstance(a, np.ndarray):
        same = a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
        return [] if same else [path]
    if isinstance(a, list | tuple):
        if len(a) != len(b):
            return [f"{path}: length"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in _differences(x, y, f"{path}[{i}]")]
    if isinstance(a, dict):
        if a.keys() != b.keys():
            return [f"{path}: keys"]
        return [d for k in a for d in _differences(a[k], b[k], f"{path}[{k!r}]")]
    if isinstance(a, float):
        return [] if np.float64(a).tobytes() == np.float64(b).tobytes() else [path]
    return [] if a == b else [path]


def test_design_jobs_are_checked(monkeypatch) -> None:
    monkeypatch.setenv(schedule.DESIGN_JOBS_ENV, "two")
    with pytest.raises(ValueError, match="GCMPC_DESIGN_JOBS"):
        schedule.design_jobs()
    monkeypatch.setenv(schedule.DESIGN_JOBS_ENV, "3")
    assert schedule.design_jobs() == 3 and schedule.design_jobs(1) == 1
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            schedule.design_jobs(bad)


def test_concurrent_misses_compute_the_schedule_once(tmp_path, monkeypatch) -> None:
    """Two threads miss the same schedule together: the first builds it under the lock file,
    the second waits and loads the first's file (without the lock both would build)."""
    builds: list[int] = []
    first_missed, second_missed = threading.Event(), threading.Event()
    real_build, real_read = schedule.build_schedule, schedule._read_cached

    def build(spec, jobs=None):
        builds.append(1)
        if len(builds) == 1:
            assert second_missed.wait(30.0), "the second thread never looked up the cache"
            time.sleep(0.2)  # time for the second thread to reach the lock (or the build)
        return real_build(spec, jobs)

    threads: dict[str, threading.Thread] = {}

    def read(path, spec):
        out = real_read(path, spec)
        if out is None:  # a miss: by which thread (a's own second look under the lock too)
            me = threading.current_thread()
            (first_missed if me is threads["a"] else second_missed).set()
        return out

    monkeypatch.setattr(schedule, "build_schedule", build)
    monkeypatch.setattr(schedule, "_read_cached", read)
    results: list[schedule.GainSchedule] = []
    a = threading.Thread(target=lambda: results.append(load_schedule(SMALL, directory=tmp_path)))
    b = threading.Thread(target=lambda: results.append(load_schedule(SMALL, directory=tmp_path)))
    threads.update(a=a, b=b)
    a.start()
    assert first_missed.wait(30.0)
    b.start()
    a.join(60.0)
    b.join(60.0)
    assert len(builds) == 1, f"{len(builds)} builds of one schedule"
    assert sorted(r.n_designs for r in results) == [0, 4]


UNGUARDED = """
import sys
import gcmpc_fmu.schedule as schedule
from gcmpc_fmu.schedule import DesignSpec
schedule._POOL_MIN_DESIGNS = 0  # the pool for these 4 designs
schedule.load_schedule(DesignSpec(horizon=5, vx_grid=(10.0, 20.0), alpha_grid_deg=(0.0, 2.0)),
                       directory=sys.argv[1], jobs=2)
print("built")
"""


def test_an_unguarded_script_fails_instead_of_hanging(tmp_path) -> None:
    """A script that builds a schedule on a pool without the ``if __name__ == "__main__":``
    guard: each spawned child imports the script again and would wait for the cache lock its
    parent holds (a deadlock, seen). The child refuses by name, the parent's pool breaks, and
    the script fails with the reason on stderr, within the timeout."""
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED)
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "cache")],
                         capture_output=True, text=True, timeout=180)
    assert run.returncode != 0 and "built" not in run.stdout
    assert "guard the script's top level" in run.stderr, run.stderr[-2000:]
