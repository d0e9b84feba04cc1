"""The bench's one-step prediction-set check (testbench.model_validity, issue #11 item 5)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
from _bench_helpers import run_bench

from testbench import model_validity
from testbench.model_validity import ModelValidity, OneStepModel, prediction_ratio
from testbench.scenario import load_scenario

SEED = 20261215


def _system(rng, n=4, m=1, q=3, measured=(2, 3)):
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    G = rng.standard_normal((n, m))
    H = np.zeros((n, q))
    H[list(measured)] = rng.standard_normal((len(measured), q))
    Ex = rng.standard_normal((q, n))
    Eu = rng.standard_normal((q, m))
    return F, G, H, Ex, Eu


def test_vertex_and_interior_realizations_are_inside_and_scaled_ones_measure_their_scale():
    """x+ = F x + G u + H diag(delta) (Ex x + Eu u) with |delta_i| <= 1 is inside (ratio <= 1);
    with delta scaled by s > 1 at a vertex, the ratio is at most s and, for an injective H (as
    many measured rows as channels), exactly s (= max |(H^+ r)_i| / |y_i|, computed
    independently)."""
    print(f"seed={SEED}")
    rng = np.random.default_rng(SEED)
    for q, rows in ((3, (2, 3)), (2, (2, 3))):
        F, G, H, Ex, Eu = _system(rng, q=q)
        for _ in range(20):
            x, u = rng.standard_normal(4), rng.standard_normal(1)
            y = Ex @ x + Eu @ u
            for delta in itertools.chain([rng.uniform(-1, 1, q)],
                                         (np.array(v) for v in
                                          itertools.product((-1.0, 1.0), repeat=q))):
                xn = F @ x + G @ u + H @ (delta * y)
                assert prediction_ratio(F, G, H, Ex, Eu, x, u, xn[list(rows)], rows) <= 1 + 1e-7
            s = rng.uniform(1.2, 3.0)
            delta = s * rng.choice((-1.0, 1.0), q)
            xn = (F @ x + G @ u + H @ (delta * y))[list(rows)]
            ratio = prediction_ratio(F, G, H, Ex, Eu, x, u, xn, rows)
            assert ratio <= s * (1 + 1e-7)
            if q == len(rows):
                d = np.linalg.solve(H[list(rows)], xn - (F @ x + G @ u)[list(rows)])
                assert ratio == pytest.approx(np.max(np.abs(d) / np.abs(y)), rel=1e-6)


def test_non_injective_H_ratio_matches_a_brute_force_over_the_null_space():
    """3 channels in 2 rows: the LP's smallest box scaling equals a dense 1-D search over the
    null space of H (d = d0 + t n)."""
    rng = np.random.default_rng(SEED + 1)
    F, G, H, Ex, Eu = _system(rng)
    rows = (2, 3)
    Hr = H[list(rows)]
    nvec = np.linalg.svd(Hr)[2][-1]
    for _ in range(10):
        x, u = rng.standard_normal(4), rng.standard_normal(1)
        b = np.abs(Ex @ x + Eu @ u)
        r = rng.standard_normal(2) * 0.3
        d0 = np.linalg.lstsq(Hr, r, rcond=None)[0]
        ts = np.linspace(-20, 20, 400001)
        brute = np.min(np.max(np.abs(d0[None] + ts[:, None] * nvec[None]) / b[None], axis=1))
        xn = (F @ x + G @ u)[list(rows)] + r
        ratio = prediction_ratio(F, G, H, Ex, Eu, x, u, xn, rows)
        assert ratio == pytest.approx(brute, rel=1e-3)


def test_residual_outside_the_range_of_H_or_with_zero_bounds_is_unexplained():
    rng = np.random.default_rng(SEED + 2)
    F, G, H, Ex, Eu = _system(rng, q=1, measured=(2, 3))
    x, u = rng.standard_normal(4), rng.standard_normal(1)
    perp = np.array([-H[3, 0], H[2, 0]])  # orthogonal to the single column in rows (2, 3)
    xn = (F @ x + G @ u)[[2, 3]] + 1e-3 * perp
    assert prediction_ratio(F, G, H, Ex, Eu, x, u, xn, (2, 3)) == np.inf
    # inside range(H) but the channel's bound is 0 at this (x, u): no scaling explains it
    Ex0, Eu0 = np.zeros_like(Ex), np.zeros_like(Eu)
    xn = (F @ x + G @ u)[[2, 3]] + 1e-3 * H[[2, 3], 0]
    assert prediction_ratio(F, G, H, Ex0, Eu0, x, u, xn, (2, 3)) == np.inf
    assert prediction_ratio(F, G, H, Ex0, Eu0, x, u, (F @ x + G @ u)[[2, 3]], (2, 3)) == 0.0


def test_accumulator_counts_outside_steps_and_keeps_the_summary_finite():
    rng = np.random.default_rng(SEED + 3)
    F, G, H, Ex, Eu = _system(rng, q=2)
    mv = ModelValidity()
    x, u = rng.standard_normal(4), rng.standard_normal(1)
    y = Ex @ x + Eu @ u
    model = OneStepModel(F, G, H, Ex, Eu, x, u, (2, 3), ("a", "b"))
    nom = F @ x + G @ u
    mv.check(model, (nom + H @ (0.5 * y))[[2, 3]])
    mv.check(model, (nom + H @ (2.0 * y))[[2, 3]])
    mv.check(model, nom[[2, 3]])  # the exact nominal prediction
    s = mv.summary()
    assert s["steps"] == 3 and s["steps_outside"] == 1
    assert s["max_excess"] == pytest.approx(1.0, rel=1e-6)
    assert s["rows"] == ["a", "b"] and s["steps_unexplained"] == 0


def test_bench_reports_model_validity_for_the_gcmpc(plant_fmus, tmp_path):
    """A short slalom with the GCMPC: every step after the first is checked, the summary is
    strict JSON with the figures; the pass-through controller has none."""
    slalom = load_scenario("slalom")
    res = run_bench(slalom.with_overrides(duration=1.0), tmp_path / "g", plant_fmus["fmi2"],
                    controller="gcmpc", seed=3)
    assert res.ok
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    mv = s["model_validity"]
    assert mv["steps"] == res.summary["steps"] - 1
    assert 0 <= mv["steps_outside"] <= mv["steps"] and mv["rows"] == ["vy", "r"]
    assert mv["max_excess"] >= 0.0
    res = run_bench(slalom.with_overrides(duration=0.2), tmp_path / "n", plant_fmus["fmi2"],
                    controller="none")
    assert "model_validity" not in res.summary


def test_the_summary_counts_the_set_ups_inside_steps(plant_fmus, tmp_path):
    """A lockstep run (no deadline) sets each design it visits up on first use, inside a step:
    the summary counts them (the slow steps of the controller time); under a deadline
    ``prepare()`` sets everything up before the run, and the count is 0."""
    slalom = load_scenario("slalom").with_overrides(duration=1.0)
    res = run_bench(slalom, tmp_path / "lock", plant_fmus["fmi2"], controller="gcmpc",
                    controller_settings={"deadline": None})
    s = json.loads((tmp_path / "lock" / "summary.json").read_text())
    assert res.ok and s["controller_setups_in_step"] >= 1
    res = run_bench(slalom, tmp_path / "dl", plant_fmus["fmi2"], controller="gcmpc",
                    controller_settings={"deadline": 0.005})
    s = json.loads((tmp_path / "dl" / "summary.json").read_text())
    assert res.ok and s["controller_setups_in_step"] == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_line_search_equals_the_lp(seed):
    """The one-null-direction case (3 channels on 2 rows, the vehicle's shape, two of them
    sharing a direction as the rear channels do) computed on its breakpoints equals the LP,
    including channels whose bound is zero."""
    from testbench.model_validity import _ratio_lp

    print(f"seed={seed}")
    rng = np.random.default_rng(seed)
    checked = 0
    for k in range(300):
        h_rear = rng.standard_normal(2)
        H = np.column_stack([h_rear, 0.7 * h_rear, rng.standard_normal(2)]) if k % 2 else \
            rng.standard_normal((2, 3))
        b = np.abs(rng.standard_normal(3))
        if k % 5 == 0:
            b[rng.integers(3)] = 0.0
        r = H @ (rng.uniform(-2.0, 2.0, 3) * b)
        F, G, Ex, Eu = np.zeros((2, 2)), np.zeros((2, 1)), np.zeros((3, 2)), np.zeros((3, 1))
        Eu[:, 0] = b  # |Ex x + Eu u| = b with u = 1
        fast = prediction_ratio(F, G, H, Ex, Eu, np.zeros(2), np.ones(1), r)
        ref = _ratio_lp(H, r, b)
        if math.isinf(ref):
            assert math.isinf(fast)
        else:
            assert fast == pytest.approx(ref, rel=1e-6, abs=1e-9), (k, fast, ref)
            checked += 1
    assert checked > 200


def test_additive_box_enters_the_ratio_and_matches_a_brute_force():
    """With the additive channel's box (W_box t, |t_j| <= 1 scaled by s like the channels):
    a residual made of an admissible D and t is inside, one made only of t scaled by c > 1
    along a row no channel reaches measures exactly c, and the LP's ratio equals a dense
    search over the null space of [H, W_box] (computed here on a grid of its own)."""
    print(f"seed={SEED + 7}")
    rng = np.random.default_rng(SEED + 7)
    F, G, H, Ex, Eu = _system(rng, q=1)
    rows = (2, 3)
    Wb = np.zeros((4, 2))
    Wb[2, 0], Wb[3, 1] = 0.05, 0.02
    for _ in range(20):
        x, u = rng.standard_normal(4), rng.standard_normal(1)
        y = Ex @ x + Eu @ u
        xn = F @ x + G @ u + H @ (rng.uniform(-1, 1, 1) * y) + Wb @ rng.uniform(-1, 1, 2)
        assert prediction_ratio(F, G, H, Ex, Eu, x, u, xn[list(rows)], rows, Wb) <= 1 + 1e-9
        # without the additive box the same step is (almost surely) outside or unexplained
        assert prediction_ratio(F, G, H, Ex, Eu, x, u, xn[list(rows)], rows) > 1.0
    # only the additive part, H = 0 on the measured rows: the ratio is max |t_j| exactly
    Hz = np.zeros_like(H)
    x, u = rng.standard_normal(4), rng.standard_normal(1)
    xn = F @ x + G @ u + Wb @ np.array([1.7, -0.4])
    assert prediction_ratio(F, G, Hz, Ex, Eu, x, u, xn[list(rows)], rows, Wb) == \
        pytest.approx(1.7, rel=1e-7)
    # 3 channels + 2 additive columns on 2 rows (null space of dimension 3): LP vs grid search
    F, G, H, Ex, Eu = _system(rng, q=3)
    A = np.hstack([H[list(rows)], Wb[list(rows)]])
    nul = np.linalg.svd(A)[2][2:]  # (3, 5) basis of the null space
    g = np.linspace(-3.0, 3.0, 41)
    T = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    for _ in range(3):
        x, u = rng.standard_normal(4), rng.standard_normal(1)
        bnd = np.r_[np.abs(Ex @ x + Eu @ u), 1.0, 1.0]
        r = 0.2 * rng.standard_normal(2)
        d0 = np.linalg.lstsq(A, r, rcond=None)[0]
        scale = np.max(np.abs(d0) / bnd) + 1.0
        best = np.inf
        center, width = np.zeros(3), scale
        for _ in range(6):  # grid, then refine around the best point
            pts = center + width / 3.0 * T
            vals = np.max(np.abs(d0[None] + pts @ nul) / bnd[None], axis=1)
            i = int(np.argmin(vals))
            best, center, width = min(best, float(vals[i])), pts[i], width / 4.0
        xn = (F @ x + G @ u)[list(rows)] + r
        ratio = prediction_ratio(F, G, H, Ex, Eu, x, u, xn, rows, Wb)
        assert ratio <= best + 1e-9 and ratio == pytest.approx(best, rel=1e-3), (ratio, best)


def test_float_line_search_equals_the_array_form_bit_for_bit():
    """The ratio on a line (one null direction) on Python floats gives the array form's result
    exactly, on random directions with zero, tiny and ordinary bounds, and ModelValidity's
    cached structure of H (its two-row closed form on floats) gives prediction_ratio's value
    to rounding."""
    from testbench.model_validity import _ratio_on_a_line, _ratio_on_a_line_arrays

    print(f"seed={SEED + 7}")
    rng = np.random.default_rng(SEED + 7)
    for _ in range(3000):
        d0, n = rng.standard_normal(3), rng.standard_normal(3)
        b = np.abs(rng.standard_normal(3))
        kind = rng.integers(4)
        if kind == 1:
            b[rng.integers(3)] = 0.0
        elif kind == 2:
            b[rng.integers(3)] = 1e-12 * b.max()
        elif kind == 3:
            n[rng.integers(3)] = 0.0
        fast, ref = _ratio_on_a_line(d0, n, b), _ratio_on_a_line_arrays(d0, n, b)
        assert fast == ref or (math.isinf(fast) and math.isinf(ref)), (d0, n, b)
    F, G, H, Ex, Eu = _system(rng)
    mv = ModelValidity()
    for _ in range(200):
        x, u = rng.standard_normal(4), rng.standard_normal(1)
        xn = rng.standard_normal(2)
        model = OneStepModel(F, G, H, Ex, Eu, x, u, (2, 3))
        assert mv.check(model, xn) == pytest.approx(
            prediction_ratio(F, G, H, Ex, Eu, x, u, xn, (2, 3)), rel=1e-12)


def test_mid_step_front_angle_keeps_the_plant_closer_to_the_model(plant_fmus, tmp_path):
    """The model holds the front FORCE over the step, the plant the ANGLE: with the slip taken
    at mid-step (and the body force Fyf cos(delta)) the plant's steps stay inside the
    prediction set far more often than with the slip at the step's start (the same run, tires
    nominal so that only the model's structure differs; a fine speed grid so that the speed
    does not dominate; measured: start 2 steps outside, max ratio 1.09; mid-step 0, 0.66)."""
    slalom = load_scenario("slalom").with_overrides(duration=2.0)
    slalom = dataclasses.replace(slalom, tire_variation="nominal")
    grid = {"vx_grid": tuple(10.0 + 0.25 * i for i in range(12)),
            "alpha_grid_deg": (-1.0, 0.0, 1.0)}
    out = {}
    for mode in ("start", "mid-step"):
        res = run_bench(slalom, tmp_path / mode, plant_fmus["fmi2"], controller="gcmpc",
                        controller_settings={**grid, "front_angle": mode})
        assert res.ok
        out[mode] = res.summary["model_validity"]
    print({k: (v["steps_outside"], round(v["max_ratio"], 3)) for k, v in out.items()})
    assert out["start"]["steps_outside"] >= 1 and out["mid-step"]["steps_outside"] == 0
    assert out["mid-step"]["max_ratio"] <= 0.75 * out["start"]["max_ratio"]


def test_slalom_plant_steps_stay_in_the_prediction_set(plant_fmus, tmp_path):
    """The README slalom's scenario (its box with the additive channel sized on seeds 10-14 by
    `python -m testbench.additive_bound`), a seed of the tests (1): every plant step inside the
    controller's one-step prediction set, the envelope kept."""
    res = run_bench(load_scenario("slalom"), tmp_path / "s1", plant_fmus["fmi2"],
                    controller="gcmpc", seed=1, controller_settings={"deadline": None})
    assert res.ok
    mv = res.summary["model_validity"]
    print(mv)
    assert mv["steps"] == 999 and mv["steps_outside"] == 0 and mv["max_ratio"] <= 1.0
    assert res.summary["max_abs_r_over_r_max"]["robust"] <= 1.0


@pytest.mark.parametrize("seed", [3, 4])
def test_two_row_zonotope_gauge_equals_the_lp(seed):
    """Two measured rows (the vehicle's vy, r) with 2-5 generators, some bounds zero: the closed
    form (the gauge of the zonotope, through its edge normals) equals the LP."""
    from testbench.model_validity import _ratio_2d, _ratio_lp

    print(f"seed={seed}")
    rng = np.random.default_rng(seed)
    checked = 0
    for k in range(400):
        q = int(rng.integers(2, 6))
        H = rng.standard_normal((2, q))
        b = np.abs(rng.standard_normal(q))
        if k % 4 == 0:
            b[rng.integers(q)] = 0.0
        r = rng.standard_normal(2) * rng.uniform(0.1, 3.0)
        fast = _ratio_2d(H, r, b)
        if fast is None:  # the generators do not span the plane
            assert np.linalg.matrix_rank(H[:, b > 0] * b[b > 0]) < 2
            continue
        assert fast == pytest.approx(_ratio_lp(H, r, b), rel=1e-7, abs=1e-12)
        checked += 1
    assert checked > 300


@pytest.mark.parametrize("seed", [5, 6])
def test_accumulator_fast_path_equals_the_reference_ratio(seed):
    """ModelValidity's per-design closed form on floats (two measured rows, three channels and
    an additive box, some bounds zero, exact predictions, residuals outside the set) gives the
    ratio of the reference :func:`prediction_ratio` to 1e-12, and the same counts."""
    print(f"seed={seed}")
    rng = np.random.default_rng(seed)
    mv = ModelValidity()
    ref: list[float] = []
    designs = []
    for _ in range(3):
        F, G, H, Ex, Eu = _system(rng, n=6, q=3, measured=(3, 4))
        W_box = np.zeros((6, 2))
        W_box[3, 0], W_box[4, 1] = rng.uniform(1e-3, 1e-2, 2)
        designs.append((F, G, H, Ex, Eu, W_box if rng.uniform() < 0.7 else None))
    for k in range(600):
        F, G, H, Ex, Eu, W = designs[k % 3]
        x, u = rng.standard_normal(6), rng.standard_normal(1)
        if k % 7 == 0:
            Eu[:] = 0.0 if k % 14 == 0 else rng.standard_normal((3, 1))
        y = Ex @ x + Eu @ u
        delta = rng.uniform(-1.5, 1.5, 3) * (0.0 if k % 11 == 0 else 1.0)
        xn = (F @ x + G @ u + H @ (delta * y))[[3, 4]]
        if W is not None:
            xn = xn + (W @ rng.uniform(-1.5, 1.5, 2))[[3, 4]]
        got = mv.check(OneStepModel(F, G, H, Ex, Eu, x, u, (3, 4), ("vy", "r"), W), xn)
        want = prediction_ratio(F, G, H, Ex, Eu, x, u, xn, (3, 4), W)
        ref.append(want)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15) or got == want, (k, got, want)
    s = mv.summary()
    assert s["steps"] == 600
    assert s["steps_outside"] == sum(1 for r in ref if r > 1.0 + 1e-6)
    assert s["max_ratio"] == pytest.approx(max(r for r in ref if math.isfinite(r)), rel=1e-12)
    assert 0 < s["steps_outside"] < 600


def test_structure_is_computed_once_per_process_and_only_for_the_same_objects(monkeypatch):
    """A second run's accumulator (a campaign worker's next run) reuses the structure of
    [H, W_box] of a design it has seen, with the same ratios; equal copies of the matrices (other
    objects) get their own structure."""
    rng = np.random.default_rng(8)
    print("seed=8")
    F, G, H, Ex, Eu = _system(rng, n=6, q=3, measured=(3, 4))
    W_box = np.zeros((6, 2))
    W_box[3, 0], W_box[4, 1] = 2e-3, 3e-3
    calls = []
    real = model_validity._structure
    monkeypatch.setattr(model_validity, "_structure",
                        lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(model_validity, "_STRUCTURES", {})
    steps = [(rng.standard_normal(6), rng.standard_normal(1), rng.standard_normal(2))
             for _ in range(20)]

    def run(mats):
        mv = ModelValidity()
        return [mv.check(OneStepModel(*mats, x, u, (3, 4), ("vy", "r"), W_box), xn)
                for x, u, xn in steps]

    first = run((F, G, H, Ex, Eu))
    assert len(calls) == 1
    second = run((F, G, H, Ex, Eu))
    assert len(calls) == 1 and second == first
    copies = run((F.copy(), G.copy(), H.copy(), Ex.copy(), Eu.copy()))
    assert len(calls) == 2 and copies == first


class _Recording:
    """A controller proxy that keeps every one-step model its controller hands out."""

    def __init__(self, ctrl):
        self._ctrl, self.models = ctrl, []

    def __getattr__(self, name):
        return getattr(self._ctrl, name)

    def one_step_model(self):
        m = self._ctrl.one_step_model()
        self.models.append(None if m is None else {k: np.copy(v) if isinstance(v, np.ndarray)
                                                   else v for k, v in m.items()})
        return m


def test_bench_run_model_validity_equals_the_reference_on_its_steps(plant_fmus, tmp_path):
    """The model-validity figures of a slalom run (the bench's fast accumulator) equal those of
    the reference :func:`prediction_ratio` evaluated on the models the controller used and the
    plant's next states of the run's time series."""
    from testbench.results import read_timeseries
    from testbench.run_setup import build_setup, make_controller_for

    slalom = load_scenario("slalom").with_overrides(duration=3.0)
    setup = build_setup(slalom, plant_fmus["fmi2"], "gcmpc", seed=2)
    rec = _Recording(make_controller_for(setup))
    from testbench.master import run_scenario

    res = run_scenario(setup, tmp_path / "r", controller=rec)
    assert res.ok
    ts = read_timeseries(tmp_path / "r" / "timeseries.csv")
    ratios = []
    for k, m in enumerate(rec.models[:-1]):
        if m is None:
            continue
        xn = np.array([ts["vy"][k + 1], ts["r"][k + 1]])
        ratios.append(prediction_ratio(m["F"], m["G"], m["H"], m["Ex"], m["Eu"], m["x"],
                                       m["u"], xn, m["rows"], m["W_box"]))
    mv = res.summary["model_validity"]
    assert mv["steps"] == len(ratios) > 100
    assert mv["steps_outside"] == sum(1 for r in ratios if r > 1.0 + 1e-6)
    assert mv["steps_unexplained"] == sum(1 for r in ratios if not math.isfinite(r))
    assert mv["max_ratio"] == pytest.approx(max(r for r in ratios if math.isfinite(r)),
                                            rel=1e-12)
