"""The plant step helper (``plant_calls.c``: SetReal + DoStep + GetReal of a co-simulation FMU
in one call, through the FMU's own function pointers), compiled once into a cache folder keyed
by the SHA-256 of its source, the flags and the compiler, and loaded once per process.
:func:`library` raises :class:`~fmu_build.build.FmuBuildError` when there is no C compiler or
the compile fails; ``testbench.plant_cs`` then keeps its three ctypes calls."""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from fmu_build.build import CFLAGS, REPO_ROOT, FmuBuildError, compiler, compiler_version

__all__ = ["BUILD_COUNT", "LIB_NAME", "SOURCE", "default_cache_root", "library"]

SOURCE = Path(__file__).with_name("plant_calls.c")
LIB_NAME = "libplant_calls.so"
BUILD_COUNT = {"builds": 0}  # compiles in this process (tests assert a reuse on it)
_LOADED: dict[str, ctypes.CDLL] = {}  # cache root -> the loaded library
_LOCK = threading.Lock()


def default_cache_root() -> Path:
    """``$GCMPC_PLANT_CALLS_CACHE`` or ``build/plant_calls`` of the repository."""
    env = os.environ.get("GCMPC_PLANT_CALLS_CACHE")
    return Path(env) if env else REPO_ROOT / "build" / "plant_calls"


def _compile_cmd(cc: str, out: Path) -> list[str]:
    return [cc, *CFLAGS, "-shared", str(SOURCE), "-o", str(out)]


def build_key(cc: str) -> str:
    """SHA-256 of what the library depends on: the source, the compile command, the compiler's
    version, the Python platform and the machine (two architectures can share a cache folder
    and a compiler version line)."""
    h = hashlib.sha256(SOURCE.read_bytes())
    for part in (*_compile_cmd("CC", Path("OUT")), compiler_version(cc), sys.platform,
                 platform.machine()):
        h.update(b"\0" + part.encode())
    return h.hexdigest()


def library(cache_root: Path | None = None) -> ctypes.CDLL:
    """The helper library (``plant_calls_step2`` / ``plant_calls_step3``), compiled into
    ``cache_root/<build key[:16]>/`` when missing and loaded once per process and root.
    Concurrent processes are safe: each compiles in a folder of its own and renames it into
    place; a loser of that race loads the winner's."""
    root = Path(cache_root) if cache_root is not None else default_cache_root()
    with _LOCK:
        lib = _LOADED.get(str(root))
        if lib is not None:
            return lib
        cc = compiler()  # FmuBuildError: none
        final = root / build_key(cc)[:16]
        path = final / LIB_NAME
        if not path.is_file():
            _build(cc, final)
        lib = ctypes.CDLL(str(path))
        for name in ("plant_calls_step2", "plant_calls_step3"):
            f = getattr(lib, name)
            f.restype, f.argtypes = ctypes.c_int, None  # called with prepared ctypes objects
        _LOADED[str(root)] = lib
        return lib


def _build(cc: str, final: Path) -> None:
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=".build-"))
    try:
        tmp.chmod(0o755)  # a shared cache (mkdtemp makes it private)
        out = subprocess.run(_compile_cmd(cc, tmp / LIB_NAME), capture_output=True, text=True,
                             check=False)
        if out.returncode != 0:
            raise FmuBuildError(f"compiling {SOURCE.name} failed:\n{out.stdout}{out.stderr}")
        BUILD_COUNT["builds"] += 1
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / LIB_NAME).is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
