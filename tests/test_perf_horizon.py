"""The horizon benchmark (``python -m testbench.perf horizon``, docs/controller_fmu.md "The
prediction horizon"): its case items, the share of design changes it prints, and one short run
of the command itself (the default box's controller at N = 6 on the sine with dwell: the C
step and its Python twin interleaved, their commands within the solver's tolerance, the closed
loop's figures printed and below 1)."""

from __future__ import annotations

import re

import pytest

from testbench.perf import horizon


def test_items_are_a_horizon_and_its_settings():
    assert horizon._item("7") == (7, {})
    assert horizon._item("7,rear_slip_steps=null") == (7, {"rear_slip_steps": None})
    assert horizon._item("8,rear_slip_steps=4,qp_norm='polygon'") == (
        8, {"rear_slip_steps": 4, "qp_norm": "polygon"})
    for bad in ("x", "1", "7,horizon=8", "7,rear_slip_steps"):
        with pytest.raises(ValueError, match=r"--horizons|--set"):
            horizon._item(bad)


def test_switch_share_counts_changes_and_first_steps_per_pass():
    # two passes of 4 steps: [0 0 1 1] and [2 -1 2 2]; changes: k0, k2 | k0 (2), k2 (-1 -> 2)
    assert horizon._switch_share([0, 0, 1, 1, 2, -1, 2, 2], 4) == pytest.approx(4 / 7)


def test_a_short_run_prints_every_part(capsys):
    assert horizon.main(["--horizons", "6", "--scenarios", "sine_with_dwell", "--repeat", "1",
                         "--default-box", "--random", "50"]) == 0
    out = capsys.readouterr().out
    print(out)
    row = re.search(r"^sine_with_dwell\s+6\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+(\d+)\s+([\d.]+)%"
                    r"\s+([\d.]+)\s+([\d.]+)\s+([\d.e+-]+)", out, re.M)
    assert row, out
    assert float(row.group(8)) <= 5e-9  # C and its Python twin on the same inputs
    loop = re.search(r"N 6: yaw ([\d.]+)/([\d.]+)\s+rear ([\d.]+)/([\d.]+)\s+front ([\d.]+)\s+"
                     r"Fyf ([\d.]+)", out)
    assert loop and all(0.0 < float(v) < 1.0 for v in loop.groups()), out
    # the random-state part is printed (its times are the machine's: no bound asserted)
    assert re.search(r"50 random in-range states.*\n  N 6 \(sine_with_dwell\): [\d.]+ / "
                     r"[\d.]+ / [\d.]+, over: \d+", out)
