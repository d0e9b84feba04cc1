"""fmu_build: no-op rebuilds, loud failures, source/description consistency, embedded sources."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import fmu_build
from fmu_build import build as build_mod
from fmu_build import table as targets_mod
from fmu_build.table import FLAVORS, Target


def test_build_is_a_noop_when_nothing_changed(tmp_path):
    results: list[fmu_build.BuildResult] = []
    paths = fmu_build.build_all(out_dir=tmp_path, report=results.append)
    assert set(paths["SingleTrack"]) == {"fmi2", "fmi3"}
    assert all(r.built for r in results)
    mtimes = {p: p.stat().st_mtime_ns for p in paths["SingleTrack"].values()}
    again: list[fmu_build.BuildResult] = []
    fmu_build.build_all(out_dir=tmp_path, report=again.append)
    assert not any(r.built for r in again)
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    forced: list[fmu_build.BuildResult] = []
    fmu_build.build_all(out_dir=tmp_path, force=True, report=forced.append)
    assert all(r.built for r in forced)
    flat = fmu_build.ensure_built(out_dir=tmp_path)
    assert flat == {"SingleTrack-fmi2": paths["SingleTrack"]["fmi2"],
                    "SingleTrack-fmi3": paths["SingleTrack"]["fmi3"]}


def test_compiler_failure_is_reported_with_its_message(tmp_path, monkeypatch):
    fake = tmp_path / "fakecc"
    fake.write_text("#!/bin/sh\nif [ \"$1\" = --version ]; then echo fakecc 1.0; exit 0; fi\n"
                    "echo 'model.c:1:1: error: boom' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    with pytest.raises(fmu_build.FmuBuildError, match="boom") as info:
        fmu_build.build_all(out_dir=tmp_path / "out")
    assert "compiling SingleTrack-fmi2.fmu failed" in str(info.value)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.raises(fmu_build.FmuBuildError, match="not found"):
        fmu_build.build_all(out_dir=tmp_path / "out")


def test_stale_generated_files_are_caught(tmp_path, monkeypatch):
    """A description or table edited by hand, or a variables.toml changed without
    regenerating, is refused by name; regenerated, it builds."""
    from fmu_build import describe

    models = tmp_path / "models"
    shutil.copytree(targets_mod.MODELS_DIR / "SingleTrack", models / "SingleTrack")
    monkeypatch.setattr(targets_mod, "MODELS_DIR", models)
    target = Target("SingleTrack", FLAVORS["fmi2"])
    xml = models / "SingleTrack" / "FMI2.xml"
    good = xml.read_text()
    xml.write_text(good.replace('name="Fyf" valueReference="20"', 'name="Fyf" valueReference="99"'))
    with pytest.raises(fmu_build.FmuBuildError, match=r"FMI2.xml in .* out of date"):
        build_mod.check_consistency(target)
    xml.write_text(good)
    spec = models / "SingleTrack" / "variables.toml"
    spec.write_text(spec.read_text().replace('range = "(0, 1]"', 'range = "(0, 0.9]"'))
    with pytest.raises(fmu_build.FmuBuildError, match=r"FMI2.xml, FMI3.xml, variables.c, "
                       r"FMI2ME.xml, FMI3ME.xml in .* out of date"):
        build_mod.check_consistency(target)
    for name, text in describe.generate("SingleTrack", models_dir=models).items():
        (models / "SingleTrack" / name).write_text(text)
    token = build_mod.check_consistency(target)
    assert token.startswith("{") and token != build_mod.check_consistency(
        Target("SingleTrack", FLAVORS["fmi3"]))


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown model"):
        fmu_build.build_all(models=["NoSuchModel"])


def test_cli_prints_what_it_built(tmp_path, capsys):
    from fmu_build.__main__ import main

    assert main(["--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "SingleTrack-fmi2.fmu" in out and "FMI 3.0" in out and "token {" in out
    assert main(["--out-dir", str(tmp_path)]) == 0
    assert capsys.readouterr().out.count("up to date") == 2


def test_default_output_folder_is_build_fmus():
    assert Path(fmu_build.DEFAULT_OUT_DIR).parts[-2:] == ("build", "fmus")
