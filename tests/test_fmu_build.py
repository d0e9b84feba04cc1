"""fmu_build: no-op rebuilds, loud failures, source/description consistency, embedded sources."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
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


def test_fmu_embeds_everything_needed_to_rebuild(tmp_path, plant_fmus):
    """Unzip the FMI 3 FMU and compile its sources/ alone, as a user on another platform would."""
    with zipfile.ZipFile(plant_fmus["fmi3"]) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path)
    assert {"modelDescription.xml", "sources/buildDescription.xml", "sources/model.c",
            "sources/config.h", "sources/model.h", "sources/cosimulation.c",
            "sources/fmi3Functions.c", "sources/fmi3Functions.h"} <= names
    assert any(n.startswith("binaries/") and n.endswith("SingleTrack.so") for n in names) or \
        sys.platform != "linux"
    src = tmp_path / "sources"
    out = tmp_path / "rebuilt.so"
    cmd = ["cc", "-std=c99", "-shared", "-fPIC", "-DFMI3_FUNCTION_PREFIX=", f"-I{src}",
           str(src / "fmi3Functions.c"), str(src / "cosimulation.c"), str(src / "model.c"),
           "-o", str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    assert out.stat().st_size > 0
    with zipfile.ZipFile(plant_fmus["fmi2"]) as zf:
        assert "sources/fmi2Functions.c" in zf.namelist()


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


def test_inconsistent_value_reference_is_caught(tmp_path, monkeypatch):
    models = tmp_path / "models"
    shutil.copytree(targets_mod.MODELS_DIR / "SingleTrack", models / "SingleTrack")
    xml = models / "SingleTrack" / "FMI2.xml"
    xml.write_text(xml.read_text().replace('name="Fyf" valueReference="20"',
                                           'name="Fyf" valueReference="99"'))
    monkeypatch.setattr(targets_mod, "MODELS_DIR", models)
    with pytest.raises(fmu_build.FmuBuildError, match="'Fyf': valueReference 99"):
        build_mod.check_consistency(Target("SingleTrack", FLAVORS["fmi2"]))
    assert build_mod.check_consistency(Target("SingleTrack", FLAVORS["fmi3"])).startswith("{")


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
