"""Build libgcmpc_das and the co-simulation FMU ``GCMPC_DAS`` (FMI 2.0 and 3.0).

1. the controller (default: ``make_controller("gcmpc", **C_SETTINGS)``, the settings the C step
   mirrors; the schedule from the cache or designed) is exported
   (:func:`.export.export_controller`) into ``gcmpc_das_data.c``;
2. DAQP's C sources come from its sdist (:mod:`.daqp_source`), same version as the Python
   package, compiled with the flags of the Python package's own build;
3. one set of objects, ``-fvisibility=hidden``, gives ``build/libgcmpc_das/lib/libgcmpc_das.a``
   (+ ``include/``, the example ``bin/gcmpc_das_example`` built from ``example.c`` against the
   static library) and ``lib/libgcmpc_das.so`` (the API exported; tests and the benchmark load
   it with ctypes), and the two FMUs, which export the FMI functions only;
4. each FMU holds its ``sources/`` (a plain ``cc -shared -fPIC sources/*.c -lm`` rebuilds it;
   FMI 3: ``buildDescription.xml``), DAQP's licence under ``documentation/licenses/``, and is
   validated with ``fmpy.validation.validate_fmu``.

The shared plant glue of ``fmu_build/common`` (a continuous-state core with RK4 inside
doStep) does not fit a sampled controller; this build reuses fmu_build's compiler choice, FMI
headers, platform names, stamp idea and validation. A stamp (SHA-256 of the exported data, the
sources, the flags and the compiler version) skips an up-to-date build.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import fmpy
from fmpy.validation import validate_fmu

from fmu_build.build import (
    DEFAULT_OUT_DIR,
    FMPY_C_CODE,
    REPO_ROOT,
    FmuBuildError,
    _locked,
    compiler,
    compiler_version,
)
from fmu_build.controller.daqp_source import DAQP_CFLAGS, daqp_source
from fmu_build.controller.export import (
    ControllerData,
    emit_c,
    export_controller,
    over_c_settings,
    token_of,
)

__all__ = ["LIB_DIR", "MODEL", "ControllerBuild", "build_controller", "c_settings",
           "default_controller", "fmu_path", "scenario_controller"]

MODEL = "GCMPC_DAS"
LIB_DIR = REPO_ROOT / "build" / "libgcmpc_das"
C_DIR = Path(__file__).resolve().parent / "c"
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off",
                           "-Wall", "-Wextra")
DATA_CFLAGS: tuple[str, ...] = ("-std=c99", "-O0", "-fPIC", "-fvisibility=hidden")
LIB_SOURCES = ("gcmpc_das.c",)
LIB_HEADERS = ("gcmpc_das.h", "gcmpc_das_data.h")
FMU_SOURCES = {"2": ("fmu_core.c", "fmi2_glue.c"), "3": ("fmu_core.c", "fmi3_glue.c")}
FMU_HEADERS = ("fmu_core.h",)
FMI_HEADERS = {"2": ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               "3": ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
STAMP_SCHEMA = 1


@dataclass(frozen=True)
class ControllerBuild:
    fmus: dict[str, Path]  # FMI version -> FMU
    static_lib: Path
    shared_lib: Path
    example: Path
    schedule_key: str
    data_sha256: str
    built: bool

    def describe(self) -> str:
        act = "built     " if self.built else "up to date"
        return "\n".join([*(f"{act} {p}  FMI {v}.0 CS  token {self.data_sha256[:16]}"
                            for v, p in self.fmus.items()),
                          f"{act} {self.static_lib} (+ {self.shared_lib.name}, "
                          f"{self.example.name})  schedule {self.schedule_key[:16]}"])


def fmu_path(version: str, out_dir: Path = DEFAULT_OUT_DIR) -> Path:
    return Path(out_dir) / f"{MODEL}-fmi{version}.fmu"


def _run(cmd: list[str], cwd: Path | None = None) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, check=False)
    if proc.returncode != 0:
        raise FmuBuildError(f"command failed (exit {proc.returncode}):\n$ {' '.join(cmd)}\n"
                            f"{proc.stderr}{proc.stdout}")


# ---- model descriptions -------------------------------------------------------------------

_REALS_IN = (("vx", 1, "m/s", "longitudinal speed, measured (ISO 8855)"),
             ("vy", 2, "m/s", "lateral speed at the centre of gravity, measured"),
             ("r", 3, "rad/s", "yaw rate, measured (left positive)"),
             ("delta_driver", 4, "rad", "the driver's road-wheel angle request (left positive)"))
_REALS_OUT = (("delta", 10, "rad", "road-wheel angle command"),
              ("Fyf_des", 11, "N", "desired front axle lateral force (0 where the step has none)"),
              ("slack", 14, "1", "largest constraint slack as a fraction of its bound"),
              ("r_max", 15, "rad/s", "yaw-rate bound used at this step (0: none)"),
              ("alpha_r_max", 16, "rad", "rear-slip bound used at this step (0: none)"),
              ("Fyf_max", 17, "N", "front force bound used at this step (0: none)"),
              ("cost_bound", 18, "1", "guaranteed cost bound of the step (0: none)"),
              ("solve_time", 19, "s", "the controller's compute time of the step"))
_INTS_OUT = (("status", 12, "St_SolverStatus code of can_dbc/sbw.dbc ({codes})"),
             ("reason", 13, "why the step did not use an in-time solution: 0 none, 1 infeasible, "
              "2 iteration-limit, 3 time-limit, 4 solver-failed, 5 check-failed, 6 deadline, "
              "7 invalid-measurement"),
             ("iterations", 20, "DAQP iterations of the step"))


def _units(version: str) -> str:
    u = {"m/s": 'm="1" s="-1"', "rad/s": 'rad="1" s="-1"', "rad": 'rad="1"',
         "N": 'kg="1" m="1" s="-2"', "s": 's="1"', "1": ""}
    return "  <UnitDefinitions>\n" + "".join(
        f'    <Unit name="{n}"><BaseUnit {b}/></Unit>\n' for n, b in u.items()) + \
        "  </UnitDefinitions>\n"


def _int_outputs(data: ControllerData) -> list[tuple[str, int, str]]:
    sc = data.scalars
    codes = ", ".join(f"{sc['status_' + n.replace('-', '_')]} {n}" for n in
                      ("optimal", "soft", "infeasible", "fallback", "passthrough-low-speed"))
    return [(n, vr, d.format(codes=codes)) for n, vr, d in _INTS_OUT]


def model_description(version: str, data: ControllerData, sources: list[str]) -> str:
    sc = data.scalars
    ints_out = _int_outputs(data)
    token = token_of(data)
    key, sha = data.strings["schedule_key"], data.strings["data_sha256"]
    desc = (f"GCMPC steer-by-wire driver assistance (Massera, Terra, Wolf): guaranteed-cost "
            f"robust MPC on a gain schedule, DAQP; schedule key {key}, data sha256 {sha}; "
            f"period Ts = {sc['Ts']:g} s (doStep(t, Ts) computes the command for [t, t+Ts] "
            "from the inputs set at t). SI, ISO 8855.")
    head = (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<!-- generated by python -m fmu_build.controller: do not edit -->\n'
            f'<fmiModelDescription fmiVersion="{version}.0" modelName="{MODEL}" '
            + (f'guid="{token}"' if version == "2" else f'instantiationToken="{token}"')
            + f'\n  description="{escape(desc)}"\n  generationTool="gcmpc-fmu '
              'fmu_build.controller" author="gcmpc-fmu" version="0.1.0" '
              'variableNamingConvention="flat"'
            + (' numberOfEventIndicators="0">\n' if version == "2" else ">\n"))
    dl = sc["deadline"] if sc["deadline_on"] else 0.0
    if version == "2":
        files = "".join(f'      <File name="{f}"/>\n' for f in sources)
        cs = (f'  <CoSimulation modelIdentifier="{MODEL}" '
              'canHandleVariableCommunicationStepSize="false" canGetAndSetFMUstate="false" '
              'canSerializeFMUstate="false" canNotUseMemoryManagementFunctions="true" '
              'canInterpolateInputs="false" maxOutputDerivativeOrder="0" '
              'canBeInstantiatedOnlyOncePerProcess="false" providesDirectionalDerivative="false">'
              f'\n    <SourceFiles>\n{files}    </SourceFiles>\n  </CoSimulation>\n')
        de = f'  <DefaultExperiment startTime="0" stepSize="{sc["Ts"]!r}"/>\n'
        rows, outs = [], []

        def add(xml: str, is_out: bool = False) -> None:
            rows.append(xml)
            if is_out:
                outs.append(len(rows))

        for n, vr, u, d in _REALS_IN:
            add(f'    <ScalarVariable name="{n}" valueReference="{vr}" description="{d}" '
                f'causality="input" variability="continuous"><Real unit="{u}" start="0"/>'
                '</ScalarVariable>\n')
        for n, vr, u, d in _REALS_OUT:
            add(f'    <ScalarVariable name="{n}" valueReference="{vr}" description="{d}" '
                f'causality="output" variability="discrete" initial="exact"><Real unit="{u}" '
                'start="0"/></ScalarVariable>\n', True)
        for n, vr, d in ints_out:
            start = sc["status_fallback"] if n == "status" else 0
            add(f'    <ScalarVariable name="{n}" valueReference="{vr}" description="{escape(d)}" '
                f'causality="output" variability="discrete" initial="exact"><Integer '
                f'start="{start}"/></ScalarVariable>\n', True)
        add('    <ScalarVariable name="deadline" valueReference="30" description="compute budget '
            'of one step (0: none)" causality="parameter" variability="fixed"><Real unit="s" '
            f'start="{dl!r}"/></ScalarVariable>\n')
        add('    <ScalarVariable name="deadline_clock" valueReference="31" description="0: the '
            'thread CPU time, 1: the wall clock" causality="parameter" variability="fixed">'
            '<Integer start="0" min="0" max="1"/></ScalarVariable>\n')
        add('    <ScalarVariable name="Ts" valueReference="32" description="controller period" '
            f'causality="local" variability="constant" initial="exact"><Real unit="s" '
            f'start="{sc["Ts"]!r}"/></ScalarVariable>\n')
        add('    <ScalarVariable name="schedule_key" valueReference="40" description="DesignSpec '
            'key of the exported schedule" causality="local" variability="constant" '
            f'initial="exact"><String start="{key}"/></ScalarVariable>\n')
        add('    <ScalarVariable name="data_sha256" valueReference="41" description="SHA-256 of '
            'the exported online data" causality="local" variability="constant" '
            f'initial="exact"><String start="{sha}"/></ScalarVariable>\n')
        ms = "".join(f'      <Unknown index="{i}"/>\n' for i in outs)
        return (head + cs + _units(version) + de + "  <ModelVariables>\n" + "".join(rows)
                + "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n" + ms
                + "    </Outputs>\n  </ModelStructure>\n</fmiModelDescription>\n")
    cs = (f'  <CoSimulation modelIdentifier="{MODEL}" '
          'canHandleVariableCommunicationStepSize="false" canGetAndSetFMUState="false" '
          'canSerializeFMUState="false" canReturnEarlyAfterIntermediateUpdate="false" '
          'hasEventMode="false" providesIntermediateUpdate="false" maxOutputDerivativeOrder="0" '
          'canBeInstantiatedOnlyOncePerProcess="false" providesDirectionalDerivatives="false" '
          'providesAdjointDerivatives="false"/>\n')
    de = f'  <DefaultExperiment startTime="0" stepSize="{sc["Ts"]!r}"/>\n'
    rows = ['    <Float64 name="time" valueReference="0" causality="independent" '
            'variability="continuous" unit="s"/>\n']
    for n, vr, u, d in _REALS_IN:
        rows.append(f'    <Float64 name="{n}" valueReference="{vr}" description="{d}" '
                    f'causality="input" variability="continuous" unit="{u}" start="0"/>\n')
    for n, vr, u, d in _REALS_OUT:
        rows.append(f'    <Float64 name="{n}" valueReference="{vr}" description="{d}" '
                    f'causality="output" variability="discrete" unit="{u}" initial="exact" '
                    'start="0"/>\n')
    for n, vr, d in ints_out:
        start = sc["status_fallback"] if n == "status" else 0
        rows.append(f'    <Int32 name="{n}" valueReference="{vr}" description="{escape(d)}" '
                    f'causality="output" variability="discrete" initial="exact" '
                    f'start="{start}"/>\n')
    rows.append('    <Float64 name="deadline" valueReference="30" description="compute budget of '
                'one step (0: none)" causality="parameter" variability="fixed" unit="s" '
                f'start="{dl!r}"/>\n')
    rows.append('    <Int32 name="deadline_clock" valueReference="31" description="0: the thread '
                'CPU time, 1: the wall clock" causality="parameter" variability="fixed" min="0" '
                'max="1" start="0"/>\n')
    rows.append('    <Float64 name="Ts" valueReference="32" description="controller period" '
                f'causality="local" variability="constant" unit="s" start="{sc["Ts"]!r}"/>\n')
    rows.append('    <String name="schedule_key" valueReference="40" description="DesignSpec key '
                'of the exported schedule" causality="local" variability="constant">'
                f'<Start value="{key}"/></String>\n')
    rows.append('    <String name="data_sha256" valueReference="41" description="SHA-256 of the '
                'exported online data" causality="local" variability="constant">'
                f'<Start value="{sha}"/></String>\n')
    outs = [vr for _, vr, *_ in _REALS_OUT] + [vr for _, vr, _ in _INTS_OUT]
    ms = "".join(f'    <Output valueReference="{vr}"/>\n' for vr in sorted(outs))
    return (head + cs + _units(version) + de + "  <ModelVariables>\n" + "".join(rows)
            + "  </ModelVariables>\n  <ModelStructure>\n" + ms
            + "  </ModelStructure>\n</fmiModelDescription>\n")


def build_description(daqp_files: list[str], own_files: list[str]) -> str:
    def files(fs: list[str]) -> str:
        return "".join(f'      <SourceFile name="{f}"/>\n' for f in fs)

    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{MODEL}" description="Shared library from '
            'C sources: DAQP (its own flags) and the C99 controller; link libm">\n'
            f'    <SourceFileSet language="C99" compilerOptions="{" ".join(DAQP_CFLAGS)}">\n'
            + files(daqp_files) + '      <IncludeDirectory name="."/>\n    </SourceFileSet>\n'
            '    <SourceFileSet language="C99" compilerOptions="-ffp-contract=off">\n'
            + files(own_files) + '      <IncludeDirectory name="."/>\n    </SourceFileSet>\n'
            '    <Library name="m"/>\n  </BuildConfiguration>\n</fmiBuildDescription>\n')


# ---- the build ------------------------------------------------------------------------------

def daqp_jobs(cc: str, daqp_sources: list[Path], src: Path, obj: Path
              ) -> list[tuple[list[str], str]]:
    """The compile commands (command, object) of DAQP's objects from its sources copied into
    ``src``: the flags of the Python package's build, position independent, hidden symbols (one
    definition for libgcmpc_das and the DAQP model library of :mod:`.daqp_c`: the same code)."""
    return [([cc, *DAQP_CFLAGS, "-fPIC", "-fvisibility=hidden", f"-I{src}", "-c",
              str(src / f.name), "-o", o], o)
            for f, o in ((f, str(obj / f"daqp_{f.stem}.o")) for f in daqp_sources)]


def shared_lib_jobs(cc: str, daqp_sources: list[Path], src: Path, obj: Path
                    ) -> list[tuple[list[str], str]]:
    """The compile commands (command, object) of ``libgcmpc_das.so``'s objects from the sources
    copied into ``src``: DAQP's, the exported data ``gcmpc_das_data.c``, the controller with
    its API exported (``-DGCMPC_DAS_SHARED``); linked by :func:`shared_link_cmd`."""
    inc = f"-I{src}"
    jobs = daqp_jobs(cc, daqp_sources, src, obj)
    jobs.append(([cc, *DATA_CFLAGS, inc, "-c", str(src / "gcmpc_das_data.c"), "-o",
                  str(obj / "gcmpc_das_data.o")], str(obj / "gcmpc_das_data.o")))
    jobs.append(([cc, *CFLAGS, "-DGCMPC_DAS_SHARED", inc, "-c", str(src / "gcmpc_das.c"), "-o",
                  str(obj / "gcmpc_das_shared.o")], str(obj / "gcmpc_das_shared.o")))
    return jobs


def shared_lib_link_cmd(cc: str, out: Path, objects: list[str]) -> list[str]:
    """The link command of the shared library ``out`` from :func:`shared_lib_jobs`' objects."""
    return [cc, "-shared", "-o", str(out), *objects, "-lm"]


def build_fingerprint(data_sha256: str, files: list[Path], cc: str, extra: str = "") -> str:
    """SHA-256 of what a compiled controller depends on besides the data's SHA-256 ``data_sha256``:
    the compiler's version, the flags, ``extra`` (what else the caller's build depends on), and
    the name and bytes of each of ``files`` in the order given (sources, DAQP's files, the build
    code). One function for the FMU build's stamp (:func:`build_controller`) and the gcmpc-c
    cache's build key (:func:`.clib.cached_library`), each with its own file list."""
    h = hashlib.sha256()
    h.update(f"{extra} compiler {compiler_version(cc)} flags {CFLAGS} {DATA_CFLAGS} "
             f"{DAQP_CFLAGS}\n".encode())
    h.update(data_sha256.encode())
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _fingerprint(data: ControllerData, daqp_files: list[Path], cc: str) -> str:
    """The FMU build's stamp: every file of ``c/``, DAQP's, this module and the exporter, and
    the schedule's cache key that the FMU carries (equal designs from another design source
    have another key: the FMU is rebuilt to carry it)."""
    files = [f for f in sorted(C_DIR.iterdir()) if f.is_file()]
    return build_fingerprint(
        data.strings["data_sha256"],
        [*files, *daqp_files, Path(__file__), Path(__file__).parent / "export.py"], cc,
        f"schema {STAMP_SCHEMA} platform {fmpy.platform} {fmpy.platform_tuple} "
        f"schedule {data.strings['schedule_key']}")


def c_settings(settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """:data:`.export.C_SETTINGS` with ``settings`` (e.g. ``{"horizon": 8}``, the build's
    ``--set``) merged in; an FmuBuildError naming the key where ``settings`` gives a key of
    C_SETTINGS another value (the C step implements that value only)."""
    try:
        return over_c_settings(settings)
    except ValueError as exc:
        raise FmuBuildError(f"--set: {exc}") from None


def default_controller(settings: dict[str, Any] | None = None) -> Any:
    """``make_controller("gcmpc", **C_SETTINGS, **settings)``: the controller the build exports
    without a scenario; a setting it refuses (unknown key, bad value) is an FmuBuildError."""
    from gcmpc_fmu.controllers import make_controller

    merged = c_settings(settings)
    try:
        return make_controller("gcmpc", **merged)
    except (ValueError, TypeError, OSError) as exc:  # OSError: a cache_dir it cannot make
        raise FmuBuildError(f"controller 'gcmpc' with {_shown(settings)}: {exc}") from None


def _shown(settings: dict[str, Any] | None) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in sorted((settings or {}).items())) or "C_SETTINGS"


def scenario_controller(name: str, settings: dict[str, Any] | None = None) -> Any:
    """The controller ``gcmpc-bench run <name>`` designs (the scenario's box and step, the
    SingleTrack plant interface's vehicle), with the settings the C step mirrors
    (:data:`.export.C_SETTINGS`), the default deadline as the FMU's default, and ``settings``
    (e.g. ``{"horizon": 8}``: ``gcmpc-bench run <name> --set horizon=8``) over those."""
    from fmu_build import plant_fmus
    from gcmpc_fmu.das import DasSettings
    from testbench.run_setup import SetupError, build_setup, make_controller_for
    from testbench.scenario import load_scenario

    merged = {"deadline": DasSettings().deadline, **c_settings(settings)}
    try:
        setup = build_setup(load_scenario(name), plant_fmus("SingleTrack")["fmi2"], "gcmpc",
                            controller_settings=merged)
        return make_controller_for(setup)
    except (SetupError, ValueError, TypeError, OSError) as exc:
        raise FmuBuildError(f"scenario {name!r}: {exc}") from None


def build_controller(out_dir: str | os.PathLike[str] | None = None,
                     lib_dir: str | os.PathLike[str] | None = None, *, force: bool = False,
                     controller: Any = None, daqp_dir: Path | None = None) -> ControllerBuild:
    """Build the FMUs into ``out_dir`` (default build/fmus) and the library into ``lib_dir``
    (default build/libgcmpc_das) from ``controller`` (default
    ``make_controller("gcmpc", **C_SETTINGS)``)."""
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_DIR
    lib_root = Path(lib_dir) if lib_dir is not None else LIB_DIR
    if controller is None:
        controller = default_controller()
    try:
        data = export_controller(controller)
        daqp = daqp_source(daqp_dir or REPO_ROOT / "build")
    except (ValueError, RuntimeError) as exc:
        raise FmuBuildError(str(exc)) from None
    sc = data.scalars
    if sc["deadline_on"] and not 0.0 < sc["deadline"] < 1.0:  # the FMU parameter's range
        raise FmuBuildError(f"deadline = {sc['deadline']!r} s: the FMU's deadline parameter "
                            "takes (0, 1) s or none, and it would refuse its own start value")
    cc = compiler()
    daqp_files = daqp.sources + daqp.headers
    digest = _fingerprint(data, daqp_files, cc)
    fmus = {v: fmu_path(v, out) for v in ("2", "3")}
    res = ControllerBuild(fmus, lib_root / "lib" / "libgcmpc_das.a",
                          lib_root / "lib" / "libgcmpc_das.so",
                          lib_root / "bin" / "gcmpc_das_example",
                          data.strings["schedule_key"], data.strings["data_sha256"], True)
    stamp = lib_root / "stamp.json"
    outputs = [*fmus.values(), res.static_lib, res.shared_lib, res.example]
    if not force and stamp.is_file() and all(p.is_file() for p in outputs):
        try:
            if json.loads(stamp.read_text()).get("sha256") == digest:
                return ControllerBuild(**{**res.__dict__, "built": False})
        except ValueError:
            pass
    with _locked(out), tempfile.TemporaryDirectory(dir=out, prefix=".cfmu-") as tmp:
        t = Path(tmp)
        src, obj = t / "src", t / "obj"
        src.mkdir()
        obj.mkdir()
        for f in daqp_files:
            shutil.copy2(f, src / f.name)
        for f in (*LIB_SOURCES, *LIB_HEADERS, *FMU_SOURCES["2"], *FMU_SOURCES["3"],
                  *FMU_HEADERS, "example.c"):
            shutil.copy2(C_DIR / f, src / f)
        for v in ("2", "3"):
            for h in FMI_HEADERS[v]:
                shutil.copy2(FMPY_C_CODE / h, src / h)
        (src / "gcmpc_das_data.c").write_text(emit_c(data))
        inc = f"-I{src}"
        jobs = shared_lib_jobs(cc, daqp.sources, src, obj)
        for cmd, _ in jobs:
            _run(cmd)
        *daqp_o, data_o, das_so = (o for _, o in jobs)
        das_o = str(obj / "gcmpc_das.o")  # the static library's: the API not exported
        _run([cc, *CFLAGS, inc, "-c", str(src / "gcmpc_das.c"), "-o", das_o])
        # the library
        stage = t / "lib"
        for d in ("include", "lib", "bin", "licenses"):
            (stage / d).mkdir(parents=True)
        for h in LIB_HEADERS:
            shutil.copy2(C_DIR / h, stage / "include" / h)
        shutil.copy2(C_DIR / "example.c", stage / "example.c")
        shutil.copy2(daqp.license, stage / "licenses" / "DAQP-LICENSE.txt")
        ar = os.environ.get("AR", "ar")
        _run([ar, "rcs", str(stage / "lib" / "libgcmpc_das.a"), das_o, data_o, *daqp_o])
        _run(shared_lib_link_cmd(cc, stage / "lib" / "libgcmpc_das.so",
                                 [das_so, data_o, *daqp_o]))
        _run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{stage / 'include'}",
              str(stage / "example.c"), str(stage / "lib" / "libgcmpc_das.a"), "-lm", "-o",
              str(stage / "bin" / "gcmpc_das_example")])
        # the FMUs
        own = ["gcmpc_das.c", "gcmpc_das_data.c"]
        built_fmus = {}
        for v in ("2", "3"):
            root = t / f"fmu{v}"
            bdir = root / "binaries" / (fmpy.platform if v == "2" else fmpy.platform_tuple)
            bdir.mkdir(parents=True)
            glue_o = []
            for f in FMU_SOURCES[v]:
                o = obj / f"fmi{v}_{Path(f).stem}.o"
                _run([cc, *CFLAGS, inc, "-c", str(src / f), "-o", str(o)])
                glue_o.append(str(o))
            _run([cc, "-shared", "-o", str(bdir / (MODEL + fmpy.sharedLibraryExtension)),
                  *glue_o, das_o, data_o, *daqp_o, "-lm"])
            sdir = root / "sources"
            sdir.mkdir()
            own_v = [*FMU_SOURCES[v], *own]
            daqp_c = [f.name for f in daqp.sources]
            for f in [*daqp_c, *(f.name for f in daqp.headers), *own_v, *LIB_HEADERS,
                      *FMU_HEADERS, *FMI_HEADERS[v]]:
                shutil.copy2(src / f, sdir / f)
            if v == "3":
                (sdir / "buildDescription.xml").write_text(build_description(daqp_c, own_v))
            lic = root / "documentation" / "licenses"
            lic.mkdir(parents=True)
            shutil.copy2(daqp.license, lic / "DAQP-LICENSE.txt")
            (root / "modelDescription.xml").write_text(
                model_description(v, data, [*daqp_c, *own_v]))
            fmu_tmp = t / fmus[v].name
            with zipfile.ZipFile(fmu_tmp, "w", zipfile.ZIP_DEFLATED) as zf:
                for p in sorted(root.rglob("*")):
                    if p.is_file():
                        zf.write(p, p.relative_to(root).as_posix())
            problems = validate_fmu(str(fmu_tmp))
            if problems:
                raise FmuBuildError(f"{fmus[v].name} failed validation:\n  "
                                    + "\n  ".join(problems))
            built_fmus[v] = fmu_tmp
        for v, p in built_fmus.items():
            partial = fmus[v].with_name(fmus[v].name + ".partial")
            shutil.copy2(p, partial)
            os.replace(partial, fmus[v])
        if lib_root.exists():
            shutil.rmtree(lib_root)
        lib_root.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(stage, lib_root)
    stamp.write_text(json.dumps({"sha256": digest, "schedule_key": res.schedule_key,
                                 "data_sha256": res.data_sha256, "daqp": daqp.version},
                                indent=1))
    return res


def main_build(force: bool = False, report: Callable[[str], None] = print) -> ControllerBuild:
    res = build_controller(force=force)
    report(res.describe())
    return res
