"""Bad input to ``gcmpc-bench`` gets one ``error:`` line and exit status 2 (or a counted
rejection), never a traceback, a NaN or a silently different value (review clirev F2-F13).

Each test drives ``testbench.cli.main([...])`` in this process and asserts the exit status and
the error line; none of them runs a controller design (the refusals happen before any run).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from gcmpc_fmu.das import DasSettings
from testbench.cli import main as bench_main

SHORT = """\
[scenario]
name = "short"
duration = 1.0
step = 0.02
[initial]
vx = 10.0
[driver]
kind = "sine"
amplitude_deg = 5.0
frequency_hz = 0.5
"""


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run the bench on ``argv``; assert exit status 2, no traceback and exactly one line
    that says ``error:``; return that line."""
    try:
        rc = bench_main(argv)
    except SystemExit as exc:  # argparse's own refusal (usage + one error line)
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def short(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


# --- F2: typed DAS settings ----------------------------------------------------------------
@pytest.mark.parametrize("field,value", [
    ("soft", "false"), ("soft", "no"), ("soft", 0), ("use_cache", "false"),
    ("terminal_lazy", 1), ("rate_horizon", "5"), ("rate_horizon", -1), ("rate_horizon", 2.5),
    ("deadline", True), ("blend_vx", "0.5"), ("screen", "8"), ("backend", 1),
    ("slack_weights", "1e5"), ("cache_dir", 3), ("solver_options", {"daqp": 1}),
])
def test_das_settings_refuse_a_value_of_the_wrong_type(field, value):
    with pytest.raises(ValueError, match=field):
        DasSettings(**{field: value})


def test_das_settings_keep_the_right_types():
    s = DasSettings(soft=False, use_cache=True, rate_horizon=0, deadline=None, screen=None,
                    slack_weights=[1e5, 1e3], cache_dir="x")
    assert s.soft is False and s.rate_horizon == 0


def test_run_refuses_a_string_for_soft(short, tmp_path, capsys):
    out = tmp_path / "out"
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--set", 'soft="false"',
                    "--out", str(out)], capsys)
    assert "soft" in line
    assert not out.exists()


# --- F3: --deadline-ms ---------------------------------------------------------------------
@pytest.mark.parametrize("value", ["-5", "nan", "inf", "-inf"])
@pytest.mark.parametrize("extra", [[], ["--realtime", "--controller", "nominal"],
                                   ["--controller", "none"]])
def test_run_refuses_a_deadline_that_is_not_a_budget(short, tmp_path, capsys, value, extra):
    out = tmp_path / "out"
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--deadline-ms", value,
                    "--out", str(out), *extra], capsys)
    assert "--deadline-ms" in line
    assert not out.exists()


def test_deadline_zero_means_no_budget():
    from testbench.cli import _deadline_setting

    assert _deadline_setting("gcmpc", 0.0) == {"deadline": None}
    assert _deadline_setting("gcmpc", 2.5) == {"deadline": 0.0025}


# --- F4 / F5 / F9: scenario numbers and tables, checked at load ----------------------------
def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new)


SCENARIO_CASES = {  # name: (the file's text, what the error line names)
    "duration_inf": (_edit(SHORT, "duration = 1.0", "duration = inf"), "duration"),
    "duration_1e12": (_edit(SHORT, "duration = 1.0", "duration = 1e12"), "steps"),
    "hold_tiny": (SHORT + "[tires]\nhold = 1e-9\n", "tire draws"),
    "step_negative": (_edit(SHORT, "step = 0.02", "step = -0.02"), "step"),
    "plant_string": (SHORT + "[plant]\nCf = \"abc\"\n", "[plant].Cf"),
    "plant_nan": (SHORT + "[plant]\nm = nan\n", "[plant].m"),
    "plant_not_a_table": ("plant = 3\n" + SHORT, "[plant]"),
    "scenario_not_a_table": ("scenario = 3\n", "[scenario]"),
    "vx_nan": (_edit(SHORT, "vx = 10.0", "vx = nan"), "[initial].vx"),
    "vx_inf": (_edit(SHORT, "vx = 10.0", "vx = inf"), "[initial].vx"),
    "vx_negative": (_edit(SHORT, "vx = 10.0", "vx = -10.0"), "[initial].vx"),
    "vx_zero": (_edit(SHORT, "vx = 10.0", "vx = 0.0"), "[initial].vx"),
    "ax_nan": (_edit(SHORT, "[driver]", "[longitudinal]\nax = nan\n[driver]"),
               "[longitudinal].ax"),
    "speed_gain_inf": (_edit(SHORT, "[driver]", "[longitudinal]\nspeed_gain = inf\n[driver]"),
                       "speed_gain"),
    "ax_limit_negative": (_edit(SHORT, "[driver]", "[longitudinal]\nax_limit = -1.0\n[driver]"),
                          "ax_limit"),
    "amplitude_nan": (_edit(SHORT, "amplitude_deg = 5.0", "amplitude_deg = nan"),
                      "amplitude_deg"),
    "frequency_inf": (_edit(SHORT, "frequency_hz = 0.5", "frequency_hz = inf"),
                      "frequency_hz"),
    "hold_zero": (SHORT + "[tires]\nhold = 0.0\n", "hold"),
    "friction_inf": (SHORT + "[tires]\nfriction = inf\n", "friction"),
}


@pytest.mark.parametrize("case", sorted(SCENARIO_CASES))
def test_run_refuses_a_bad_scenario_number_naming_the_key(tmp_path, capsys, case):
    text, key = SCENARIO_CASES[case]
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "out"
    line = refused(["run", str(p), "--bus", "none", "--quiet", "--controller", "none",
                    "--out", str(out)], capsys)
    assert key in line
    assert not out.exists()


# --- F4 / F13: output folders, workers, --uncertainty, --compare ----------------------------
@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    p = tmp_path / "afile"
    p.write_text("x")
    return p


def test_run_refuses_an_out_that_is_a_file(short, a_file, capsys):
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--out", str(a_file)], capsys)
    assert "--out" in line and "not a folder" in line
    assert a_file.read_text() == "x"


def test_run_refuses_an_out_that_cannot_be_made(short, a_file, capsys):
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--controller", "none",
                    "--out", str(a_file / "sub")], capsys)
    assert "--out" in line


def test_run_refuses_an_out_it_cannot_make(short, capsys):
    # /proc takes no new folder, also for root (whom os.access lets through)
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--controller", "none",
                    "--out", "/proc/gcmpc-bench-test/out"], capsys)
    assert "--out" in line
    assert not Path("/proc/gcmpc-bench-test").exists()


def test_run_refuses_an_empty_out(short, capsys):
    assert "--out" in refused(["run", str(short), "--bus", "none", "--out", ""], capsys)


def test_run_refuses_a_folder_as_uncertainty(short, tmp_path, capsys):
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--uncertainty",
                    str(tmp_path), "--out", str(tmp_path / "o")], capsys)
    assert "--uncertainty" in line


def test_run_refuses_a_baseline_that_is_the_controller(short, tmp_path, capsys):
    out = tmp_path / "o"
    line = refused(["run", str(short), "--bus", "none", "--quiet", "--controller", "none",
                    "--compare", "none", "--out", str(out)], capsys)
    assert "--compare" in line
    assert not out.exists()


def test_a_baseline_folder_is_one_folder_whatever_its_name(tmp_path):
    import argparse

    from testbench.cli import _out_dirs

    args = argparse.Namespace(controller="none", compare="fmu:/a/b/C.fmu", seed=0,
                              out=str(tmp_path / "new" / "d"))
    outs = _out_dirs(args, "s")
    assert [p.name for p in outs] == ["d", "d-fmu__a_b_C.fmu"]
    assert outs[1].parent == outs[0].parent == tmp_path / "new"
    assert not (tmp_path / "new").exists()  # checked, not made: the run makes them


@pytest.mark.parametrize("cmd", ["campaign", "falsify", "regulation"])
@pytest.mark.parametrize("opt,value,says", [("--workers", "-1", "--workers"),
                                            ("--workers", "0", "--workers"),
                                            ("--out", None, "--out")])
def test_many_run_commands_refuse_bad_workers_and_out(tmp_path, a_file, capsys, cmd, opt,
                                                      value, says):
    spec = tmp_path / "spec.toml"
    spec.write_text("")  # never read: the command line is refused first
    line = refused([cmd, str(spec), opt, value if value is not None else str(a_file)], capsys)
    assert says in line


# --- F4: the regulation suite's plants and controllers, before any job -------------------
REG_SUITE = """\
[regulation]
name = "r"
plants = [{plants}]
controllers = [{controllers}]
procedures = ["iso7401"]
reference_controller = "none"
"""


@pytest.mark.parametrize("plants,controllers,extra,says", [
    ('"Bogus"', '"none"', [], "Bogus"),
    ('"SingleTrack"', '"none"', ["--plant", "/nonexist.fmu"], "/nonexist.fmu"),
    ('"NOT_AN_FMU"', '"none"', [], "cannot read the plant FMU"),
    ('"SingleTrack"', '"bogus"', [], "bogus"),
])
def test_regulation_refuses_a_plant_or_controller_before_any_job(tmp_path, capsys, plants,
                                                                 controllers, extra, says):
    fake = tmp_path / "fake.fmu"
    fake.write_text("not a zip")
    suite = tmp_path / "suite.toml"
    suite.write_text(REG_SUITE.format(plants=plants.replace("NOT_AN_FMU", str(fake)),
                                      controllers=controllers))
    out = tmp_path / "out"
    line = refused(["regulation", str(suite), "--workers", "1", "--quiet", "--no-figures",
                    "--out", str(out), *extra], capsys)
    assert says in line
    assert not out.exists()


# --- F4: the calibration's arguments, before the calibration's minutes -------------------
@pytest.mark.parametrize("args,says", [
    (["--segment", "0"], "--segment"), (["--segment", "-5"], "--segment"),
    (["--segment", "nan"], "--segment"), (["--segment", "inf"], "--segment"),
    (["--segment", "1e12"], "--segment"), (["--seeds", "-1", "-2"], "--seeds"),
    (["--out", "/proc/gcmpc-bench-test/k.toml"], "/proc/gcmpc-bench-test"),
    (["--out", "AFILE/k.toml"], "--out"), (["--figure", "AFILE/f.png"], "--figure"),
])
def test_calibrate_refuses_bad_arguments_before_calibrating(plant_fmus, a_file, capsys,
                                                            monkeypatch, args, says):
    import testbench.calibrate.cli as calcli

    def never(*a, **k):
        raise AssertionError("calibrated although the arguments are bad")

    monkeypatch.setattr(calcli, "calibrate", never)
    args = [a.replace("AFILE", str(a_file)) for a in args]
    line = refused(["calibrate", "--plant", str(plant_fmus["fmi2"]), "--quiet", *args], capsys)
    assert says in line


# --- F7 / F9 / F12: campaign and falsification files refused at load, not run by run -------
CAMPAIGN = """\
[campaign]
name = "c"
seed = 7
runs_per_cell = {rpc}
controllers = {controllers}
{extra}
[[maneuvers]]
scenario = "slalom"
duration = {duration}
{tables}
"""


def _campaign(tmp_path: Path, rpc: str = "1", controllers: str = '["none"]', extra: str = "",
              duration: str = "1.0", tables: str = "") -> Path:
    p = tmp_path / "camp.toml"
    p.write_text(CAMPAIGN.format(rpc=rpc, controllers=controllers, extra=extra,
                                 duration=duration, tables=tables))
    return p


CAMPAIGN_CASES = {  # name: (keywords of _campaign, what the error line names)
    "unknown_controller": (dict(controllers='["bogus"]'), "unknown controller 'bogus'"),
    "controllers_a_string": (dict(controllers='"none"'), "expected a list"),
    "missing_plant": (dict(extra='plant = "/nonexist.fmu"'), "/nonexist.fmu"),
    "plant_not_an_fmu": (dict(extra='plant = "NOT_AN_FMU"'), "cannot read the plant FMU"),
    "settings_for_none": (dict(tables="[controller_config.none]\nfoo = 1"), "takes no settings"),
    "soft_a_string": (dict(controllers='["gcmpc"]',
                           tables='[controller_config.gcmpc]\nsoft = "false"'), "soft"),
    "unknown_gcmpc_setting": (dict(controllers='["gcmpc"]',
                                   tables="[controller_config.gcmpc]\nsofty = true"), "softy"),
    "runs_1e12": (dict(rpc="1000000000000"), "at most 100000"),
    "duration_1e12": (dict(duration="1e12"), "steps"),
}


@pytest.mark.parametrize("case", sorted(CAMPAIGN_CASES))
def test_campaign_refuses_a_bad_file_at_load(tmp_path, capsys, case):
    kw, says = CAMPAIGN_CASES[case]
    fake = tmp_path / "fake.fmu"
    fake.write_text("not a zip")
    kw = {k: v.replace("NOT_AN_FMU", str(fake)) for k, v in kw.items()}
    out = tmp_path / "out"
    line = refused(["campaign", str(_campaign(tmp_path, **kw)), "--workers", "1", "--quiet",
                    "--no-figures", "--out", str(out)], capsys)
    assert says in line
    assert not out.exists()


FALSIFY = """\
[falsify]
name = "f"
seed = 18
budget = {budget}
controllers = {controllers}
worst = 1
[[maneuvers]]
scenario = "slalom"
duration = 1.0
[tires]
mode = "piecewise"
segments = 3
[search]
speed = {speed}
driver = {{ amplitude_deg = [2.0, 10.0], frequency_hz = [0.3, 0.7] }}
"""


def _falsify(tmp_path: Path, budget: str = "4", controllers: str = '["none"]',
             speed: str = "[8.0, 12.0]") -> Path:
    p = tmp_path / "fals.toml"
    p.write_text(FALSIFY.format(budget=budget, controllers=controllers, speed=speed))
    return p


@pytest.mark.parametrize("kw,says", [
    (dict(controllers='["bogus"]'), "unknown controller 'bogus'"),
    (dict(speed="[-8.0, 12.0]"), "speed: must be > 0"),
    (dict(speed="[0.0, 12.0]"), "speed: must be > 0"),
    (dict(budget="100000000"), "at most 100000"),
])
def test_falsify_refuses_a_bad_file_at_load(tmp_path, capsys, kw, says):
    out = tmp_path / "out"
    line = refused(["falsify", str(_falsify(tmp_path, **kw)), "--workers", "1", "--quiet",
                    "--no-figures", "--no-report", "--out", str(out)], capsys)
    assert says in line
    assert not out.exists()


def test_falsify_reports_no_margin_when_every_run_failed(tmp_path, capsys, monkeypatch):
    import json

    import testbench.falsify.search as search
    from testbench.falsify.search import FAILED_SCORE, PhaseResult, SearchResult

    def all_failed(spec, out, **kw):
        results = []
        for s in spec.searches:
            folder = out / s.label / "search"
            folder.mkdir(parents=True)
            (folder / "runs.jsonl").write_text("".join(
                json.dumps({"index": i, "status": "failed", "score": FAILED_SCORE,
                            "error": "PlantError: initialization failed"}) + "\n"
                for i in range(spec.budget)))
            results.append(SearchResult(s, {"search": PhaseResult(
                [FAILED_SCORE] * spec.budget, spec.budget)}))
        return results

    monkeypatch.setattr(search, "run_falsification", all_failed)
    rc = bench_main(["falsify", str(_falsify(tmp_path)), "--workers", "1", "--quiet",
                     "--no-random", "--no-report", "--out", str(tmp_path / "out")])
    text = capsys.readouterr().out
    assert rc == 1
    assert "all 4 runs FAILED, no margin" in text and "PlantError" in text
    assert "min 1.0000" not in text


# --- the regulation suite file: every key of its type, finite and in range, at load ---------
SUITE_TABLES = """\
[regulation]
name = "r"
plants = {plants}
controllers = ["none"]
procedures = ["iso3888_2"]
reference_controller = {ref}
[iso3888_2]
speeds_kmh = {speeds}
refine_kmh = {refine}
{extra}
"""

SUITE_CASES = {  # name: (fields of SUITE_TABLES, what the error line names)
    "plants_a_string": (dict(plants='"SingleTrack"'), "plants: expected a list of strings"),
    "plants_empty": (dict(plants="[]"), "plants: expected a non-empty list"),
    "plants_a_number": (dict(plants="[1]"), "plants: expected a list of strings"),
    "speeds_nan": (dict(speeds="[40.0, nan]"), "speeds_kmh[1]"),
    "speeds_inf": (dict(speeds="[inf]"), "speeds_kmh[0]"),
    "speeds_negative": (dict(speeds="[-40.0]"), "speeds_kmh[0]"),
    "speeds_zero": (dict(speeds="[0.0, 50.0]"), "speeds_kmh[0]"),
    "speeds_strings": (dict(speeds='["40"]'), "speeds_kmh[0]"),
    "speeds_a_bool": (dict(speeds="[true]"), "speeds_kmh[0]"),
    "speeds_a_number": (dict(speeds="40.0"), "speeds_kmh: expected a non-empty list"),
    "refine_nan": (dict(refine="nan"), "refine_kmh"),
    "refine_inf": (dict(refine="inf"), "refine_kmh"),
    "refine_a_string": (dict(refine='"1"'), "refine_kmh"),
    "refine_below_the_rounding": (dict(refine="0.001"), "refine_kmh"),
    "reference_a_number": (dict(ref="3"), "reference_controller"),
    "reference_unknown": (dict(ref='"bogus"'), "reference_controller: unknown controller"),
    "settings_for_none": (dict(extra="[controller_config.none]\nsoft = true"), "takes no settings"),
    "config_not_a_table": (dict(extra="[controller_config]\nnone = 3"), "[controller_config]"),
    "config_of_another": (dict(extra="[controller_config.gcmpc]\nsoft = true"),
                          "['gcmpc'] not among the controllers"),
}


@pytest.mark.parametrize("case", sorted(SUITE_CASES))
def test_regulation_refuses_a_bad_suite_key_at_load(tmp_path, capsys, monkeypatch, case):
    from testbench.regulation import cli as regcli

    def never(*a, **k):
        raise AssertionError("ran a suite whose file is bad")

    monkeypatch.setattr(regcli, "_check_parts", never)  # refused at load, before the plants
    kw, says = SUITE_CASES[case]
    fields = dict(plants='["SingleTrack"]', ref='"none"', speeds="[40.0, 50.0]", refine="1.0",
                  extra="") | kw
    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE_TABLES.format(**fields))
    out = tmp_path / "out"
    line = refused(["regulation", str(suite), "--workers", "1", "--quiet", "--no-figures",
                    "--out", str(out)], capsys)
    assert says in line
    assert not out.exists()


@pytest.mark.parametrize("data,says", [
    ({"regulation": 3}, "[regulation]: expected a table"),
    ({"iso3888_2": 3}, "[iso3888_2]: expected a table"),
    ({"controller_config": 3}, "[controller_config]: expected a table"),
    ({"regulation": {"name": 3}}, "name: expected a non-empty string"),
    ({"regulation": {"controllers": "none"}}, "controllers: expected a list of strings"),
    ({"regulation": {"procedures": "iso7401"}}, "procedures: expected a list of strings"),
    ({"regulation": {"controllers": ["none", "none"]}}, "distinct"),
    ({"regulation": {"controllers": ["gcmpc"]}, "controller_config": {"gcmpc": {"soft": "no"}}},
     "soft"),
])
def test_suite_tables_of_the_wrong_type_name_the_key(data, says):
    from testbench.regulation.suite import SuiteError, suite_from_dict

    with pytest.raises(SuiteError) as exc:
        suite_from_dict(data)
    assert says in str(exc.value)


def test_a_good_suite_keeps_its_values(tmp_path):
    from testbench.regulation.suite import suite_from_dict

    spec = suite_from_dict({"regulation": {"plants": ["SingleTrack", "p/x.fmu"],
                                           "controllers": ["none"], "reference_controller":
                                           "nominal"},
                            "iso3888_2": {"speeds_kmh": [40, 52.5], "refine_kmh": 0.01},
                            "controller_config": {"nominal": {"soft": True}}},
                           base_dir=tmp_path, source="s.toml")
    assert spec.plants == ("SingleTrack", str(tmp_path / "p" / "x.fmu"))
    assert spec.speeds_kmh == (40.0, 52.5) and all(type(v) is float for v in spec.speeds_kmh)
    assert spec.refine_kmh == 0.01 and spec.reference_controller == "nominal"
    assert spec.controller_config == {"nominal": {"soft": True}} and spec.name == "s"


# --- falsify --budget: the file's run-count limit applies to the flag ---------------------
def test_falsify_refuses_a_budget_flag_over_the_run_limit(tmp_path, capsys, monkeypatch):
    import testbench.falsify.search as search

    def never(*a, **k):
        raise AssertionError("ran a falsification over the run limit")

    monkeypatch.setattr(search, "run_falsification", never)
    out = tmp_path / "out"
    line = refused(["falsify", str(_falsify(tmp_path)), "--budget", "100000000", "--workers",
                    "1", "--quiet", "--no-report", "--out", str(out)], capsys)
    assert "--budget" in line and "at most 100000" in line
    assert not out.exists()


def test_falsify_takes_a_budget_flag_within_the_limit(tmp_path, capsys, monkeypatch):
    import testbench.falsify.search as search

    seen = []
    monkeypatch.setattr(search, "run_falsification",
                        lambda spec, out, **kw: seen.append(spec.budget) or [])
    rc = bench_main(["falsify", str(_falsify(tmp_path)), "--budget", "50000", "--workers", "1",
                     "--quiet", "--no-report", "--out", str(tmp_path / "out")])
    assert rc == 0 and seen == [50000]  # 50000 x 1 search x 2 phases = MAX_RUNS
