"""The bench's fast paths give the numbers of their reference implementations (issue #12): the
driver intent in batches, the limits with the run's constants bound once, the rows written in
batches, the summary from columns extracted once, and the per-process caches of the set-up."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from _bench_helpers import run_bench

from testbench.calibrate.design_report import infeasible_cells
from testbench.limits import robust_limits, true_limits
from testbench.master import DriverIntent, _design_report
from testbench.plant_interface import PlantInterface, bundled_interface
from testbench.results import TimeSeriesWriter, _fmt, _fmt_row, read_timeseries, summarize
from testbench.robustness import robustness
from testbench.scenario import load_scenario
from testbench.tire_variation import SCALE_ROLES

SEED = 20261223


def test_driver_intent_in_batches_equals_the_step_by_step_reference_bit_for_bit():
    """DriverIntent.steps over batches of any length (speeds below vx_min included) gives
    exactly DriverIntent.step's (vy_ref, r_ref) and end state."""
    from gcmpc_fmu.vehicle import VehicleParams

    print(f"seed={SEED}")
    rng = np.random.default_rng(SEED)
    p = VehicleParams()
    vx = list(rng.uniform(0.5, 40.0, 400))
    vx[7] = p.vx_min / 2  # below the floor: the floor's matrices
    delta = list(rng.uniform(-0.1, 0.1, 400))
    ref, fast = DriverIntent(p, 0.02), DriverIntent(p, 0.02)
    want = [ref.step(v, d) for v, d in zip(vx, delta, strict=True)]
    got, k = [], 0
    for n in (1, 50, 3, 0, 146, 200):
        got += fast.steps(vx[k:k + n], delta[k:k + n])
        k += n
    assert got == want
    assert np.array_equal(fast.x, ref.x)
    with pytest.raises(ValueError):
        fast.check_speed(math.nan)


@pytest.fixture(scope="module")
def slalom_run(plant_fmus, tmp_path_factory):
    """A 4 s slalom with the GCMPC (uniform tires): its result, time series and rows."""
    out = tmp_path_factory.mktemp("speed") / "run"
    sc = load_scenario("slalom").with_overrides(duration=4.0)
    res = run_bench(sc, out, plant_fmus["fmi2"], controller="gcmpc", seed=4)
    assert res.ok
    with (out / "timeseries.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return res, read_timeseries(out / "timeseries.csv"), rows, out


def test_run_rows_equal_the_reference_intent_and_limits(slalom_run):
    """Every row's vy_ref / r_ref are the reference DriverIntent.step over the run's speeds and
    requests, and its limits those of true_limits / robust_limits, to the bit (the CSV holds
    repr of each float)."""
    res, ts, _, _ = slalom_run
    from testbench.run_setup import build_setup

    setup = build_setup(load_scenario("slalom"), res.summary["plant"]["path"], "gcmpc", seed=4)
    p, box = setup.vehicle, setup.box
    intent = DriverIntent(p, setup.step)
    for k in range(len(ts["t"])):
        vy_ref, r_ref = intent.step(float(ts["vx"][k]), float(ts["delta_driver"][k]))
        assert (ts["vy_ref"][k], ts["r_ref"][k]) == (vy_ref, r_ref), k
        scales = {r: float(ts[r][k]) for r in SCALE_ROLES}
        lt, lr = true_limits(float(ts["vx"][k]), p, scales), robust_limits(ts["vx"][k], p, box)
        assert (ts["r_max_true"][k], ts["alpha_r_peak_true"][k], ts["alpha_f_peak_true"][k],
                ts["Fyf_peak_true"][k]) == (lt.r_max, lt.alpha_r_peak, lt.alpha_f_peak,
                                            lt.Fyf_peak), k
        assert (ts["r_max_robust"][k], ts["alpha_r_peak_robust"][k],
                ts["alpha_f_peak_robust"][k], ts["Fyf_peak_robust"][k]) == (
            lr.r_max, lr.alpha_r_peak, lr.alpha_f_peak, lr.Fyf_peak), k


def test_run_summary_equals_the_summary_of_its_written_rows(slalom_run):
    """The in-run summary (columns extracted once, shared with the robustness figures) equals
    summarize() and robustness() of the rows read back from timeseries.csv, timing aside."""
    res, _, rows, out = slalom_run
    parsed = [{k: (v if k == "status" else float(v)) for k, v in r.items()} for r in rows]
    want = summarize(parsed)
    want.pop("controller_time_ms")
    disk = json.loads((out / "summary.json").read_text())
    for key, val in want.items():
        assert json.loads(json.dumps(val, default=float)) == disk[key], key
    assert robustness(parsed) == res.summary["robustness"]


def test_batched_writer_writes_the_file_of_the_row_by_row_writer(tmp_path):
    """write_many and write give the same file; _fmt_row is _fmt of every cell (non-finite
    floats as nan, numpy floats as their repr, a missing key as an empty cell)."""
    print(f"seed={SEED + 1}")
    rng = np.random.default_rng(SEED + 1)
    rows = []
    for k in range(130):
        row = {"t": 0.02 * k, "a": float(rng.standard_normal()), "s": "optimal",
               "n": np.float64(rng.standard_normal()), "i": k}
        if k % 9 == 0:
            row["a"] = math.inf if k % 2 else math.nan
        if k % 13 == 0:
            del row["n"]
        rows.append(row)
    one, many = TimeSeriesWriter(tmp_path / "one.csv"), TimeSeriesWriter(tmp_path / "m.csv")
    for r in rows:
        one.write(r)
    for i in range(0, len(rows), 37):
        many.write_many(rows[i:i + 37])
    one.close()
    many.close()
    assert (tmp_path / "one.csv").read_text() == (tmp_path / "m.csv").read_text()
    keys = list(rows[0])
    for r in rows:
        assert _fmt_row(r, keys) == [_fmt(r.get(k, "")) for k in keys]


def test_failed_run_keeps_every_row_before_the_failure_with_its_intent(plant_fmus, tmp_path):
    """A plant failure at step 37: the 37 rows before it are on disk, with their driver intent
    (filled by the last batch) equal to the reference, and the summary names the error."""
    def hook(k, plant):
        if k == 37:
            raise RuntimeError("injected")

    sc = load_scenario("slalom").with_overrides(duration=2.0)
    res = run_bench(sc, tmp_path, plant_fmus["fmi2"], controller="none", step_hook=hook)
    assert not res.ok and "injected" in res.summary["error"]
    ts = read_timeseries(tmp_path / "timeseries.csv")
    assert len(ts["t"]) == 37 and res.summary["steps"] == 37
    from gcmpc_fmu.vehicle import VehicleParams

    intent = DriverIntent(VehicleParams(), sc.step)
    ref = [intent.step(float(v), float(d)) for v, d in zip(ts["vx"], ts["delta_driver"],
                                                          strict=True)]
    assert [(a, b) for a, b in zip(ts["vy_ref"], ts["r_ref"], strict=True)] == ref


def test_design_report_is_computed_once_per_schedule_and_handed_out_as_a_copy(slalom_run):
    """_design_report equals infeasible_cells, and changing one copy leaves the next intact."""
    from testbench.run_setup import build_setup, make_controller_for

    res, _, _, _ = slalom_run
    ctrl = make_controller_for(build_setup(load_scenario("slalom"),
                                           res.summary["plant"]["path"], "gcmpc"))
    first = _design_report(ctrl)
    assert first == infeasible_cells(ctrl) and first is not None
    first["cells"] = -1
    assert _design_report(ctrl) == infeasible_cells(ctrl)


def test_plant_interface_cache_reads_a_changed_file_again(tmp_path):
    """PlantInterface.load hands out the loaded interface again for an unchanged file and reads
    the file again once it changed."""
    src = bundled_interface("SingleTrack").source
    path = tmp_path / "iface.toml"
    text = Path(src).read_text()
    path.write_text(text)
    a = PlantInterface.load(path)
    assert PlantInterface.load(path) is a
    path.write_text(text.replace('name = "SingleTrack"', 'name = "Renamed"', 1))
    b = PlantInterface.load(path)
    assert (a.name, b.name) == ("SingleTrack", "Renamed")


def test_columns_prefetch_gives_the_per_column_extraction():
    """Columns.prefetch (one item getter per row) gives each column as the per-column float()
    extraction does; a row lacking a key, a None or a NaN leave that column to the latter."""
    from testbench.results import Columns

    print(f"seed={SEED + 2}")
    rng = np.random.default_rng(SEED + 2)
    rows = [{"a": float(v), "b": np.float64(w), "c": 1, "d": float(v)}
            for v, w in rng.standard_normal((50, 2))]
    rows[3]["d"] = math.nan
    fast, ref = Columns(rows), Columns(rows)
    fast.prefetch(("a", "b", "c", "d"))
    assert set(fast._cache) == {"a", "b", "c"}
    for name in "abcd":
        assert np.array_equal(fast(name), ref(name), equal_nan=True)
    rows[7]["c"] = None
    with pytest.raises(TypeError):
        c = Columns(rows)
        c.prefetch(("a", "c"))
        c("c")
    del rows[9]["b"]
    c = Columns(rows)
    c.prefetch(("a", "b"))
    assert "b" not in c._cache and math.isnan(c("b")[9])
