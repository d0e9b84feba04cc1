"""The plant FMUs in a strict importer: both plants loaded into one C process with RTLD_GLOBAL
each run their own model (both load orders, FMI 2.0 and 3.0), a binary exports the FMI functions
only, and every FMU rebuilds from its own ``sources/`` with a plain ``cc`` (no flags, no
defines) into a binary that gives the same results."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

import fmu_build

HOST_SOURCE = Path(__file__).parent / "c_host" / "two_plants.c"
MODELS = ("SingleTrack", "TwoTrack")
# symbols of the shared core, the vehicle parts and the models that must not be visible
INTERNAL = ("createInstance", "freeInstance", "getFloat64", "setFloat64", "getBoolean",
            "getDerivatives", "calculateValues", "applyInitialState", "checkParameters",
            "doFixedSteps", "modelVariables", "nModelVariables", "actualDelta", "actuatorRate",
            "projectStates", "setStartValues", "getEventIndicators", "modelLog")


def _cc() -> str:
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler")
    return cc


@pytest.fixture(scope="module")
def all_fmus() -> dict[str, Path]:
    """Every bundled FMU by file stem (``SingleTrack-fmi2``, ``TwoTrack-fmi3-me``, ...)."""
    return fmu_build.ensure_built(models=list(MODELS), interfaces=["cs", "me"])


def _unzip(fmu: Path, dest: Path) -> tuple[Path, str]:
    """(shared library, token) of an FMU extracted into ``dest``."""
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    md = read_model_description(str(fmu))
    plat = fmpy.platform if md.fmiVersion.startswith("2") else fmpy.platform_tuple
    model = (md.coSimulation or md.modelExchange).modelIdentifier
    return dest / "binaries" / plat / f"{model}{fmpy.sharedLibraryExtension}", md.guid


def test_eight_fmus_valid_one_token_each(all_fmus):
    assert len(all_fmus) == 8
    assert {stem: validate_fmu(str(p)) for stem, p in all_fmus.items()} == \
        {stem: [] for stem in all_fmus}
    tokens = {read_model_description(str(p)).guid for p in all_fmus.values()}
    assert len(tokens) == 8  # every variant (FMI version x interface x model) its own


@pytest.mark.parametrize("stem", [f"{m}-{k}" for m in MODELS
                                  for k in ("fmi2", "fmi3", "fmi2-me", "fmi3-me")])
def test_binary_exports_only_the_fmi_functions(all_fmus, tmp_path, stem):
    lib, _ = _unzip(all_fmus[stem], tmp_path)
    dll = ctypes.CDLL(str(lib))
    prefix = "fmi3" if "fmi3" in stem else "fmi2"
    assert hasattr(dll, f"{prefix}Instantiate" if prefix == "fmi2" else "fmi3FreeInstance")
    assert [s for s in INTERNAL if hasattr(dll, s)] == []
    if shutil.which("nm"):
        out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True,
                             text=True, check=True).stdout
        names = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert names and all(n.startswith(prefix) for n in names), \
            [n for n in names if not n.startswith(prefix)]


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    """The C host of tests/c_host/two_plants.c, compiled against fmpy's FMI headers."""
    exe = tmp_path_factory.mktemp("host") / "two_plants"
    subprocess.run([_cc(), "-std=c99", "-Wall", "-Wextra", "-Werror",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(HOST_SOURCE), "-o",
                    str(exe), "-ldl"], check=True, capture_output=True)
    return exe


def _run_host(host: Path, version: str, plants: list[tuple[Path, str]]) -> list[list[float]]:
    args = [str(host), version]
    for lib, token in plants:
        args += [str(lib), token]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return [[float(v) for v in line.split()] for line in proc.stdout.splitlines()]


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_both_plants_rtld_global_in_one_process_run_their_own_models(all_fmus, host, tmp_path,
                                                                     fmi):
    st = _unzip(all_fmus[f"SingleTrack-{fmi}"], tmp_path / "st")
    tt = _unzip(all_fmus[f"TwoTrack-{fmi}"], tmp_path / "tt")
    version = fmi[-1]
    alone_st = _run_host(host, version, [st])[0]
    alone_tt = _run_host(host, version, [tt])[0]
    # different models: TwoTrack's load transfer and tires change r, ay and the front load
    assert abs(alone_st[0] - alone_tt[0]) > 1e-3 and abs(alone_st[2] - alone_tt[2]) > 1.0
    assert _run_host(host, version, [st, tt]) == [alone_st, alone_tt]
    assert _run_host(host, version, [tt, st]) == [alone_tt, alone_st]


def _source_list(unzipped: Path, fmi_version: str) -> list[str]:
    """The C files the FMU declares: FMI 2 ``<SourceFiles>``, FMI 3 ``buildDescription.xml``."""
    if fmi_version.startswith("2"):
        root = ET.parse(unzipped / "modelDescription.xml").getroot()
        return [f.get("name", "") for f in root.iter("File")]
    root = ET.parse(unzipped / "sources" / "buildDescription.xml").getroot()
    return [f.get("name", "") for f in root.iter("SourceFile")]


def _run(fmu: Path, me: bool) -> np.ndarray:
    ramp = np.array([(0.0, 0.0), (2.0, 0.1)], dtype=[("time", float), ("delta_cmd", float)])
    kw = dict(stop_time=2.0, output_interval=0.02, input=ramp, start_values={"vx0": 20.0},
              output=["vx", "vy", "r", "X", "Y", "delta"])
    if me:
        kw.update(relative_tolerance=1e-8)
    else:
        kw.update(step_size=0.02)
    res = simulate_fmu(str(fmu), **kw)
    return np.array([res[n] for n in res.dtype.names])


def test_every_fmu_rebuilds_from_its_own_sources(all_fmus, tmp_path):
    """Unzip each FMU, compile the sources it declares with a plain ``cc`` (no -D, no
    -fvisibility), put the binary in place of the shipped one and get the same results."""
    cc = _cc()
    jobs = []
    for stem, fmu in sorted(all_fmus.items()):
        folder = tmp_path / stem
        lib, _ = _unzip(fmu, folder)
        md = read_model_description(str(fmu))
        files = _source_list(folder, md.fmiVersion)
        assert "variant.h" in {p.name for p in (folder / "sources").iterdir()}
        rebuilt = folder / "rebuilt.so"
        cmd = [cc, "-shared", "-fPIC", f"-I{folder / 'sources'}",
               *[str(folder / "sources" / f) for f in files], "-o", str(rebuilt), "-lm"]
        jobs.append((stem, fmu, folder, lib, rebuilt, cmd))
    with ThreadPoolExecutor(max_workers=2) as pool:  # the machine's two cores, no more
        procs = list(pool.map(lambda job: subprocess.run(job[-1], capture_output=True,
                                                         text=True, timeout=120), jobs))
    for (stem, fmu, folder, lib, rebuilt, _), proc in zip(jobs, procs, strict=True):
        assert proc.returncode == 0, (stem, proc.stderr)
        shutil.copy2(rebuilt, lib)
        repacked = tmp_path / f"{stem}-rebuilt.fmu"
        with zipfile.ZipFile(repacked, "w") as zf:
            for p in sorted(folder.rglob("*")):
                if p.is_file() and p != rebuilt:
                    zf.write(p, p.relative_to(folder).as_posix())
        me = stem.endswith("-me")
        original, again = _run(fmu, me), _run(repacked, me)
        assert original.shape == again.shape and original.shape[1] == 101, stem
        np.testing.assert_allclose(again, original, rtol=1e-12, atol=1e-12, err_msg=stem)
