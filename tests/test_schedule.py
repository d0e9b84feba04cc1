"""Gain schedule: disk cache rebuilds exactly when a design parameter changes; selection."""

from __future__ import annotations

import math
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
