"""The many-run subcommands share their output / executor / report options
(testbench.cli_args), each with its own defaults."""

from __future__ import annotations

import argparse

import pytest

from testbench.campaign import cli as campaign_cli
from testbench.falsify import cli as falsify_cli
from testbench.regulation import cli as regulation_cli


@pytest.fixture()
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    for mod in (campaign_cli, falsify_cli, regulation_cli):
        mod.register(sub)
    return ap


def test_each_subcommand_keeps_its_defaults(parser):
    c = parser.parse_args(["campaign", "c.toml"])
    f = parser.parse_args(["falsify", "f.toml"])
    r = parser.parse_args(["regulation"])
    assert (c.workers, c.dask, c.keep_timeseries, c.no_report) == (None, None, "all", False)
    assert (f.workers, f.dask, f.keep_timeseries, f.no_report) == (None, None, "none", False)
    assert r.workers == 2 and not hasattr(r, "dask") and not hasattr(r, "keep_timeseries")
    assert not hasattr(r, "no_report")
    for ns in (c, f, r):
        assert (ns.out, ns.report_only, ns.no_figures, ns.quiet) == (None, False, False, False)


def test_shared_options_parse_alike(parser):
    argv = ["--out", "o", "--workers", "3", "--report-only", "--no-figures", "--quiet"]
    for head in (["campaign", "c.toml"], ["falsify", "f.toml"], ["regulation"]):
        ns = parser.parse_args(head + argv)
        assert (ns.out, ns.workers, ns.report_only, ns.no_figures, ns.quiet) == (
            "o", 3, True, True, True)
    for head in (["campaign", "c.toml"], ["falsify", "f.toml"]):
        ns = parser.parse_args([*head, "--dask", "local", "--keep-timeseries", "failed"])
        assert (ns.dask, ns.keep_timeseries) == ("local", "failed")
        with pytest.raises(SystemExit):
            parser.parse_args([*head, "--keep-timeseries", "some"])
