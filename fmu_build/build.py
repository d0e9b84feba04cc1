"""Build, package and validate the plant FMUs (FMI 2.0 / 3.0, co-simulation and Model Exchange).

For each row of the build table (``fmu_build.table``) this:

1. checks that the model's generated files (descriptions, ``variables.c``) are current with its
   ``variables.toml`` (``python -m fmu_build.describe`` writes them),
2. lays out ``sources/``: every C file and header the FMU compiles, the FMI headers, the
   generated ``variant.h`` (interface, FMI version, instantiation token of this FMU) and, for
   FMI 3, ``buildDescription.xml``: a plain ``cc -shared -fPIC sources/*.c -lm`` rebuilds it,
3. compiles the shared library from that folder with the C compiler (``$CC`` or ``cc``; plain
   C99, no cmake, ``-fvisibility=hidden``: only the FMI functions are exported, which the
   sources also say themselves),
4. zips the FMU atomically and validates it with ``fmpy.validation.validate_fmu``.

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

from fmu_build.table import VARIANT_HEADER, Target, targets

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT_DIR = REPO_ROOT / "build" / "fmus"
FMPY_C_CODE = Path(fmpy.__file__).resolve().parent / "c-code"
STAMP_SCHEMA = 2
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra")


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


# ---- generated files and the variant header --------------------------------------------------

def description_token(xml_path: Path) -> str:
    """The GUID (FMI 2) / instantiationToken (FMI 3) of a modelDescription."""
    root = ET.parse(xml_path).getroot()
    return root.get("guid") or root.get("instantiationToken") or ""


def check_consistency(target: Target) -> str:
    """Fail loudly if the model's generated files are not current with its ``variables.toml``;
    return the target's instantiation token."""
    from fmu_build import describe  # imported here: `python -m fmu_build.describe` runs it

    folder = target.model_dir
    try:
        expected = describe.generate(target.model, models_dir=folder.parent)
    except (OSError, ValueError, KeyError) as exc:
        raise FmuBuildError(f"{target.filename}: cannot generate from {folder}/variables.toml: "
                            f"{exc}") from exc
    stale = [name for name, text in expected.items()
             if not (folder / name).is_file() or (folder / name).read_text() != text]
    if stale:
        raise FmuBuildError(f"{target.filename}: {', '.join(stale)} in {folder} out of date with "
                            "variables.toml: run python -m fmu_build.describe " + target.model)
    if target.model_description not in expected:
        raise FmuBuildError(f"{target.filename}: the model has no {target.model_description}")
    _check_counts(target, describe.load_spec(folder))
    return description_token(folder / target.model_description)


_DEFINE_RE = re.compile(r"^\s*#define\s+(N_STATES|N_EVENT_INDICATORS)\s+(\d+)", re.M)


def _check_counts(target: Target, spec: dict[str, object]) -> None:
    """config.h's N_STATES / N_EVENT_INDICATORS agree with ``[model_exchange]``."""
    me = spec.get("model_exchange")
    if not isinstance(me, dict):
        return
    defines = dict(_DEFINE_RE.findall((target.model_dir / "config.h").read_text()))
    declared = {"N_STATES": len(me["states"]),
                "N_EVENT_INDICATORS": len(me.get("event_indicators", []))}
    wrong = [f"{k} {defines.get(k, '0')} in config.h, {n} in variables.toml"
             for k, n in declared.items() if int(defines.get(k, "0")) != n]
    if wrong:
        raise FmuBuildError(f"{target.filename}: " + "; ".join(wrong))


def variant_header(target: Target, token: str) -> str:
    """``variant.h``: what this FMU's sources build (read by common/model.h)."""
    me = "#define MODEL_EXCHANGE 1\n" if target.interface == "me" else ""
    return (f"/* variant.h - generated by fmu_build for {target.filename}: the FMI version, the "
            "interface and the\n * instantiation token these sources build. */\n"
            "#ifndef GCMPC_FMU_VARIANT_H\n#define GCMPC_FMU_VARIANT_H\n"
            f"#define FMI_VERSION {target.flavor.version}\n{me}"
            f'#define INSTANTIATION_TOKEN "{token}"\n#endif\n')


def generated_sources(target: Target, token: str) -> dict[str, str]:
    """Files written into ``sources/`` besides the copied ones: ``variant.h`` and, for FMI 3,
    ``buildDescription.xml``."""
    from fmu_build import describe

    files = {VARIANT_HEADER: variant_header(target, token)}
    if target.flavor.version == "3":
        files["buildDescription.xml"] = describe.build_description(
            describe.load_spec(target.model_dir))
    return files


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
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FmuBuildError(f"{target.filename}: missing source files: {missing}")
    return files


def fingerprint(target: Target, cc: str, generated: dict[str, str]) -> str:
    """SHA-256 over the inputs of a target: sources, generated sources, description, flags,
    compiler version."""
    h = hashlib.sha256()
    h.update(f"schema {STAMP_SCHEMA}\n".encode())
    h.update(f"compiler {compiler_version(cc)}\nflags {' '.join(CFLAGS)}\n".encode())
    h.update(f"platform {binary_dir_name(target)}\n".encode())
    for f in [*sources_for(target), target.model_dir / target.model_description]:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    for name, text in sorted(generated.items()):
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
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
    generated = generated_sources(target, token)
    digest = fingerprint(target, cc, generated)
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
        for name, text in generated.items():
            (sources / name).write_text(text)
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
    """One model's FMUs of one interface (``cs`` or ``me``), built if needed:
    ``{"fmi2": Path, "fmi3": Path}`` (keys without the interface suffix)."""
    built = build_all(out_dir=out_dir, models=[model], interfaces=[interface])[model]
    return {k.split("-")[0]: p for k, p in built.items()}
