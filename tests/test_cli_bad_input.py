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
