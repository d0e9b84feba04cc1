"""``gcmpc-ecu --set KEY=VALUE``: the settings of a model-based controller on the ECU (the
parser of ``gcmpc-bench run --set``, gcmpc_fmu.settings_arg), e.g. the C controller's 30 us
configuration ``--controller gcmpc-c --set horizon=7``; what the ECU's own options give (the
period, the box, the budget) and settings for the pass-through are refused by name."""

from __future__ import annotations

import pytest

from gcmpc_fmu.can import cli


@pytest.fixture
def asked(monkeypatch):
    """The keywords the ECU builds its controller with (the controller itself: the
    pass-through, so no design is computed)."""
    got: dict = {}
    real = cli.make_controller

    def fake(name, **settings):
        got.update(name=name, **settings)
        return real("none")

    monkeypatch.setattr(cli, "make_controller", fake)
    return got


def test_settings_reach_the_controller(asked):
    rc = cli.main(["--interface", "virtual", "--controller", "gcmpc", "--set", "horizon=7",
                   "--set", "qp_norm='polygon'", "--period", "0.02", "--duration", "0.05"])
    assert rc == 0
    assert asked == {"name": "gcmpc", "horizon": 7, "qp_norm": "polygon", "Ts": 0.02}


@pytest.mark.parametrize(("args", "named"), [
    (["--controller", "none", "--set", "horizon=7"], "takes no settings"),
    (["--set", "Ts=0.01"], "['Ts']: given by the ECU's own options"),
    (["--set", "deadline=0.004"], "['deadline']: given by the ECU's own options"),
    (["--set", "horizon"], "KEY=VALUE"),
])
def test_refused_by_name(args, named, capsys):
    rc = cli.main(["--interface", "virtual", *args, "--duration", "0.05"])
    err = capsys.readouterr().err
    assert rc == 2 and named in err, err
