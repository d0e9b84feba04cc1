"""Build, package and validate the plant FMUs (FMI 2.0 / 3.0 co-simulation, FMI 2.0 Model Exchange).

For each row of the build table (``fmu_build.table``) this:

1. checks that the model's ``config.h`` and its modelDescription agree (value references,
   instantiation token),
2. compiles the shared library with the C compiler (``$CC`` or ``cc``; plain C99, no cmake),
3. lays out the FMU (``modelDescription.xml``, ``binaries/<platform>/``, ``sources/`` with every
   file needed to rebuild, ``sources/buildDescription.xml`` for FMI 3) and zips it atomically,
4. validates it with ``fmpy.validation.validate_fmu``.

A stamp file next to each FMU holds a SHA-256 of the sources, the description, the compiler
command and the compiler version; when it matches, the build is skipped.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import fmpy
from fmpy.validation import validate_fmu

from fmu_build.table import DER_VR_BASE, STATE_VR_BASE, Target, targets

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT_DIR = REPO_ROOT / "build" / "fmus"
FMPY_C_CODE = Path(fmpy.__file__).resolve().parent / "c-code"
STAMP_SCHEMA = 1
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra")


class FmuBuildError(RuntimeError):
    """A build step failed (compiler error, inconsistent sources, validation problems)."""


@dataclass(frozen=True)
class BuildResult:
    """What one target produced."""

    target: Target
    path: Path
    built: bool  # False when the stamp matched and nothing was done
    size: int  # bytes
    token: str  # GUID (FMI 2) / instantiationToken (FMI 3)

    def describe(self) -> str:
        action = "built     " if self.built else "up to date"
        return (f"{action} {self.path}  FMI {self.target.flavor.version}.0 "
                f"{self.target.interface.upper()}  {self.size / 1024:.1f} KiB  token {self.token}")


# ---- consistency of config.h and the modelDescription -------------------------------------------

_VR_RE = re.compile(r"\bvr_(\w+)\s*=\s*(\d+)")
_TOKEN_RE = re.compile(r'#define\s+INSTANTIATION_TOKEN\s+"([^"]+)"')


def config_value_references(config_h: Path) -> tuple[dict[str, int], str]:
    """(name -> value reference, instantiation token) declared in a model's config.h."""
    text = config_h.read_text()
    vrs = {name: int(vr) for name, vr in _VR_RE.findall(text)}
    match = _TOKEN_RE.search(text)
    if not match:
        raise FmuBuildError(f"{config_h}: no INSTANTIATION_TOKEN definition")
    return vrs, match.group(1)


def description_value_references(xml_path: Path) -> tuple[dict[str, int], str]:
    """(name -> value reference, GUID / instantiationToken) declared in a modelDescription."""
    root = ET.parse(xml_path).getroot()
    token = root.get("guid") or root.get("instantiationToken") or ""
    variables = root.find("ModelVariables")
    if variables is None:
        raise FmuBuildError(f"{xml_path}: no ModelVariables")
    vrs = {v.get("name", ""): int(v.get("valueReference", "-1")) for v in variables}
    return vrs, token


def check_consistency(target: Target) -> str:
    """Fail loudly if config.h and the modelDescription disagree; return the token."""
    c_vrs, c_token = config_value_references(target.model_dir / "config.h")
    xml_path = target.model_dir / target.model_description
    x_vrs, x_token = description_value_references(xml_path)
    problems = []
    if target.interface == "me":  # der(x_i) and x_i pseudo-variables are the glue's, not config.h's
        x_vrs, glue_problems = _split_glue_variables(x_vrs)
        problems += glue_problems
    if c_token != x_token:
        problems.append(f"token {x_token!r} in {xml_path.name} != {c_token!r} in config.h")
    for name, vr in x_vrs.items():
        if name not in c_vrs:
            problems.append(f"variable {name!r} has no vr_{name} in config.h")
        elif c_vrs[name] != vr:
            problems.append(f"variable {name!r}: valueReference {vr} in {xml_path.name}, "
                            f"{c_vrs[name]} in config.h")
    optional = {"time"}  # the independent variable is declared in FMI 3 only
    for name in c_vrs.keys() - x_vrs.keys() - optional:
        problems.append(f"vr_{name} of config.h is missing from {xml_path.name}")
    if problems:
        raise FmuBuildError(f"{target.filename}: inconsistent sources:\n  " + "\n  ".join(problems))
    return c_token


_N_STATES_RE = re.compile(r"#define\s+N_STATES\s+(\d+)")


def _split_glue_variables(x_vrs: dict[str, int]) -> tuple[dict[str, int], list[str]]:
    """Drop the ME glue's own variables (``der(...)`` at DER_VR_BASE + i, states at
    STATE_VR_BASE + i) from a description's variables; report misplaced ones."""
    model_vrs: dict[str, int] = {}
    problems: list[str] = []
    for name, vr in x_vrs.items():
        glue = DER_VR_BASE <= vr < DER_VR_BASE + 1000 or STATE_VR_BASE <= vr < STATE_VR_BASE + 1000
        if name.startswith("der(") and not DER_VR_BASE <= vr < DER_VR_BASE + 1000:
            problems.append(f"derivative {name!r} must have a valueReference in "
                            f"[{DER_VR_BASE}, {DER_VR_BASE + 1000}), has {vr}")
        elif not glue:
            model_vrs[name] = vr
    return model_vrs, problems


# ---- compile ----------------------------------------------------------------------------------

def compiler() -> str:
    """The C compiler command: ``$CC`` or ``cc``."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise FmuBuildError(f"C compiler {cc!r} not found (set CC or install cc/gcc/clang)")
    return cc


def compiler_version(cc: str) -> str:
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else cc


def compile_command(target: Target, sources_dir: Path, output: Path, cc: str) -> list[str]:
    """The compiler command line building ``output`` from the FMU's own ``sources/``."""
    cmd = [cc, *CFLAGS, "-shared", f"-I{sources_dir}"]
    cmd += [f"-D{d}" for d in target.defines]
    cmd += [str(sources_dir / p.name) for p in target.source_files()]
    cmd += ["-o", str(output), "-lm"]
    return cmd


def binary_dir_name(target: Target) -> str:
    """``binaries/<dir>`` of the current platform for the target's FMI version."""
    return fmpy.platform if target.flavor.version == "2" else fmpy.platform_tuple


def sources_for(target: Target) -> list[Path]:
    """Every file that goes into the FMU's ``sources/`` folder."""
    files = target.source_files() + target.header_files()
    files += [FMPY_C_CODE / h for h in target.flavor.fmi_headers]
    files += [target.model_dir / f for f in target.flavor.extra_source_files]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FmuBuildError(f"{target.filename}: missing source files: {missing}")
    return files


def fingerprint(target: Target, cc: str) -> str:
    """SHA-256 over the inputs of a target: sources, description, flags, compiler version."""
    h = hashlib.sha256()
    h.update(f"schema {STAMP_SCHEMA}\n".encode())
    h.update(f"compiler {compiler_version(cc)}\nflags {' '.join(CFLAGS)}\n".encode())
    h.update(f"defines {target.defines}\nplatform {binary_dir_name(target)}\n".encode())
    for f in [*sources_for(target), target.model_dir / target.model_description]:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _stamp_path(fmu: Path) -> Path:
    return fmu.with_name(fmu.name + ".stamp.json")


@contextlib.contextmanager
def _locked(out_dir: Path) -> Iterator[None]:
    """Serialize concurrent builds into the same folder (several test sessions may build)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def build_target(target: Target, out_dir: Path, force: bool = False) -> BuildResult:
    """Build, package and validate one FMU into ``out_dir`` (a no-op when up to date)."""
    token = check_consistency(target)
    cc = compiler()
    fmu = out_dir / target.filename
    digest = fingerprint(target, cc)
    stamp = _stamp_path(fmu)
    if not force and fmu.is_file() and stamp.is_file():
        try:
            if json.loads(stamp.read_text()).get("sha256") == digest:
                return BuildResult(target, fmu, False, fmu.stat().st_size, token)
        except (OSError, ValueError):
            pass  # unreadable stamp: rebuild

    with tempfile.TemporaryDirectory(prefix=f"fmu_build-{target.model}-") as tmp:
        root = Path(tmp) / "fmu"
        sources = root / "sources"
        sources.mkdir(parents=True)
        for f in sources_for(target):
            shutil.copy2(f, sources / f.name)
        shutil.copy2(target.model_dir / target.model_description,
                     root / "modelDescription.xml")
        bin_dir = root / "binaries" / binary_dir_name(target)
        bin_dir.mkdir(parents=True)
        library = bin_dir / (target.model + fmpy.sharedLibraryExtension)
        cmd = compile_command(target, sources, library, cc)
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise FmuBuildError(
                f"compiling {target.filename} failed (exit {proc.returncode}):\n"
                f"$ {' '.join(cmd)}\n{proc.stderr}{proc.stdout}")
        tmp_fmu = Path(tmp) / target.filename
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(root).as_posix())
        problems = validate_fmu(str(tmp_fmu))
        if problems:
            raise FmuBuildError(f"{target.filename} failed validation:\n  " + "\n  ".join(problems))
        out_dir.mkdir(parents=True, exist_ok=True)
        partial = out_dir / (target.filename + ".partial")
        shutil.copy2(tmp_fmu, partial)
        os.replace(partial, fmu)  # atomic: readers never see a half-written FMU
    stamp.write_text(json.dumps({"sha256": digest, "command": cmd[:len(CFLAGS) + 2],
                                 "fmi_version": target.flavor.version, "token": token}, indent=1))
    return BuildResult(target, fmu, True, fmu.stat().st_size, token)


def build_all(
    out_dir: str | os.PathLike[str] | None = None,
    models: list[str] | tuple[str, ...] | None = None,
    force: bool = False,
    report: Callable[[BuildResult], None] | None = None,
    interfaces: list[str] | tuple[str, ...] | None = None,
) -> dict[str, dict[str, Path]]:
    """Build every FMU of ``models`` and ``interfaces`` into ``out_dir`` (default
    ``build/fmus/``); None means the default set (``table.DEFAULT_MODELS``, co-simulation).

    Returns ``{model: {"fmi2": Path, "fmi3": Path, "fmi2-me": Path, ...}}`` (keys:
    ``Target.key``). Up-to-date FMUs are left alone unless
    ``force``. ``report`` is called with each ``BuildResult``. Raises ``FmuBuildError`` on any
    failure (compiler message or validation problems included).
    """
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_DIR
    result: dict[str, dict[str, Path]] = {}
    with _locked(out):
        for target in targets(models, interfaces):
            built = build_target(target, out, force=force)
            if report is not None:
                report(built)
            result.setdefault(target.model, {})[target.key] = built.path
    return result


def ensure_built(
    models: list[str] | tuple[str, ...] | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    interfaces: list[str] | tuple[str, ...] | None = None,
) -> dict[str, Path]:
    """Build the FMUs of ``models`` / ``interfaces`` (default set when None) if missing or stale;
    a no-op when up to date.

    Returns a flat ``{"<Model>-fmi2": Path, "<Model>-fmi3": Path, ...}`` (keys are the FMU file
    stems), for callers that only need to find an FMU; see ``plant_fmus`` for one model by version.
    """
    nested = build_all(out_dir=out_dir, models=models, interfaces=interfaces)
    return {f"{m}-{k}": p for m, by_version in nested.items() for k, p in by_version.items()}


def plant_fmus(
    model: str = "SingleTrack", out_dir: str | os.PathLike[str] | None = None,
    interface: str = "cs",
) -> dict[str, Path]:
    """One model's FMUs of one interface, built if needed: ``{"fmi2": Path, "fmi3": Path}`` for
    co-simulation, ``{"fmi2": Path}`` for Model Exchange (keys without the interface suffix)."""
    built = build_all(out_dir=out_dir, models=[model], interfaces=[interface])[model]
    return {k.split("-")[0]: p for k, p in built.items()}
