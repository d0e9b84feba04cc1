"""``--set KEY=VALUE``: one parser for the command lines' controller settings
(``gcmpc_fmu.settings_arg``), and ``gcmpc-bench run --set`` reaching the controller."""

from __future__ import annotations

import json

import pytest

from gcmpc_fmu.settings_arg import parse_settings
from testbench.cli import main as bench_main


def test_values_are_json_or_python_literals():
    got = parse_settings(['qp_norm="polygon"', "rate_fraction=null", "soft=false",
                          "rate_horizon=False", "blend_vx=1.5", "x=None", "x=2"])
    assert got == {"qp_norm": "polygon", "rate_fraction": None, "soft": False,
                   "rate_horizon": False, "blend_vx": 1.5, "x": 2}  # the last x wins
    assert parse_settings([]) == {}


@pytest.mark.parametrize(("item", "match"), [("qp_norm", "expected KEY=VALUE"),
                                             ("=1", "expected KEY=VALUE"),
                                             ("not a key=1", "expected KEY=VALUE"),
                                             ("qp_norm=polygon", "needs quotes")])
def test_bad_items_are_refused_by_name(item, match):
    with pytest.raises(ValueError, match=match) as err:
        parse_settings([item])
    assert repr(item) in str(err.value)


def test_run_passes_the_settings_to_the_model_controller(plant_fmus, tmp_path, capsys):
    """`gcmpc-bench run --set`: the settings reach the controller (recorded in the summary's
    setup), the pass-through of --compare gets none, and a bad item or an unknown setting is
    a setup error (exit 2) that names it, before anything runs."""
    out = tmp_path / "run"
    rc = bench_main(["run", "slalom", "--bus", "none", "--quiet", "--out", str(out),
                     "--plant", str(plant_fmus["fmi2"]), "--compare", "none",
                     "--set", 'front_angle="start"', "--set", "rate_fraction=null"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    got = s["setup"]["controller"]["settings"]  # (with the lockstep run's deadline None)
    assert got["front_angle"] == "start" and "rate_fraction" in got
    assert got["rate_fraction"] is None
    other = json.loads((tmp_path / "run-none" / "summary.json").read_text())
    assert "front_angle" not in other["setup"]["controller"]["settings"]
    capsys.readouterr()
    assert bench_main(["run", "slalom", "--bus", "none", "--out", str(tmp_path / "bad"),
                       "--set", "qp_norm=polygon"]) == 2
    assert "needs quotes" in capsys.readouterr().err
    assert bench_main(["run", "slalom", "--bus", "none", "--out", str(tmp_path / "bad"),
                       "--set", "no_such_setting=1"]) == 2
    assert "no_such_setting" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
