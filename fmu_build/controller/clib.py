"""ctypes access to a built ``libgcmpc_das.so`` (the same C step the FMU runs):
:class:`CController` steps it with the Python controller's signature (the tests, the
benchmark, the "gcmpc-c" controller); :func:`cached_library` compiles the shared library of
exported data into a cache folder keyed by their SHA-256, once per schedule and build."""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fmu_build.build import REPO_ROOT, FmuBuildError, compiler, compiler_version
from fmu_build.controller.build import (
    C_DIR,
    LIB_HEADERS,
    LIB_SOURCES,
    build_fingerprint,
    shared_lib_jobs,
    shared_lib_link_cmd,
)
from fmu_build.controller.daqp_source import DaqpSource, daqp_source
from fmu_build.controller.export import ControllerData, emit_c

__all__ = ["BUILD_COUNT", "CController", "CInput", "COutput", "CachedLibrary", "cached_library"]

LIB_NAME = "libgcmpc_das.so"
# compiles by cached_library in this process (the tests assert a reuse on it, not on time)
BUILD_COUNT = {"builds": 0}


class CInput(ctypes.Structure):
    _fields_ = [("vx", ctypes.c_double), ("vy", ctypes.c_double), ("r", ctypes.c_double),
                ("delta_driver", ctypes.c_double)]


class COutput(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("delta", "Fyf_des", "slack", "r_max",
                                               "alpha_r_max", "Fyf_max", "cost_bound",
                                               "solve_time")] + \
               [(n, ctypes.c_int) for n in ("status", "reason", "iterations", "design")]


class CController:
    """One ``gcmpc_das`` instance of the shared library at ``path`` (its exported data
    ``GCMPC_DAS_DATA``)."""

    def __init__(self, path: str | Path) -> None:
        self._lib = lib = ctypes.CDLL(str(path))
        if not hasattr(lib, "gcmpc_das_xref"):  # the engine reads it before every step
            raise RuntimeError(f"{path}: no gcmpc_das_xref, the library is too old for this "
                               "controller: rebuild it (python -m fmu_build --all)")
        lib.gcmpc_das_new.restype = ctypes.c_void_p
        lib.gcmpc_das_new.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_free.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_reset.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_set_deadline.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_int]
        lib.gcmpc_das_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(CInput),
                                       ctypes.POINTER(COutput)]
        lib.gcmpc_das_step.restype = ctypes.c_int
        if hasattr(lib, "gcmpc_das_prepare"):  # not in builds before it (a benchmark baseline)
            lib.gcmpc_das_prepare.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_prepare.restype = ctypes.c_int
            lib.gcmpc_das_workspace_setups.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_workspace_setups.restype = ctypes.c_long
        if hasattr(lib, "gcmpc_das_cold_restarts"):  # not in builds before it
            lib.gcmpc_das_cold_restarts.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_cold_restarts.restype = ctypes.c_long
        lib.gcmpc_das_xref.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)]
        if hasattr(lib, "gcmpc_das_restart_limit"):  # not in builds before it (a baseline)
            lib.gcmpc_das_restart_limit.argtypes = [ctypes.c_void_p, ctypes.c_double,
                                                    ctypes.c_double]
            lib.gcmpc_das_restart_limit.restype = ctypes.c_double
            lib.gcmpc_das_pivot_tol.argtypes = [ctypes.c_void_p, ctypes.c_int]
            lib.gcmpc_das_pivot_tol.restype = ctypes.c_double
        self._xref = (ctypes.c_double * 2)()
        for f in ("gcmpc_das_schedule_key", "gcmpc_das_data_sha256"):
            getattr(lib, f).restype = ctypes.c_char_p
            getattr(lib, f).argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_exported_data.restype = ctypes.c_void_p
        self._h = lib.gcmpc_das_new(lib.gcmpc_das_exported_data())
        if not self._h:
            raise MemoryError("gcmpc_das_new failed")
        self._in, self._out = CInput(), COutput()
        self._pin, self._pout = ctypes.byref(self._in), ctypes.byref(self._out)
        self._step = lib.gcmpc_das_step  # bound once: no attribute lookup per step

    @property
    def schedule_key(self) -> str:
        return self._lib.gcmpc_das_schedule_key(self._h).decode()

    @property
    def data_sha256(self) -> str:
        return self._lib.gcmpc_das_data_sha256(self._h).decode()

    def set_deadline(self, seconds: float | None, clock: str = "cpu") -> None:
        self._lib.gcmpc_das_set_deadline(self._h, 0.0 if seconds is None else float(seconds),
                                         1 if clock == "wall" else 0)

    def reset(self) -> None:
        """Forget the state and the warm starts (the DAQP workspaces stay set up)."""
        self._lib.gcmpc_das_reset(self._h)

    def prepare(self) -> None:
        """Set every design's DAQP workspace up now (``gcmpc_das_prepare``), so that no step
        allocates; the steps are the same as without it. RuntimeError if one failed."""
        if self._lib.gcmpc_das_prepare(self._h) < 0:
            raise RuntimeError("gcmpc_das_prepare: a DAQP workspace could not be set up")

    @property
    def workspace_setups(self) -> int:
        """DAQP workspaces set up since the instance was made (``gcmpc_das_workspace_setups``)."""
        return int(self._lib.gcmpc_das_workspace_setups(self._h))

    @property
    def cold_restarts(self) -> int:
        """Warm-started DAQP solves that cycled or hit the iteration limit and were solved once
        more from the base working set, since the instance was made or last reset
        (``gcmpc_das_cold_restarts``)."""
        return int(self._lib.gcmpc_das_cold_restarts(self._h))

    def restart_limit(self, t0: float, t: float) -> float | None:
        """[s] The DAQP time limit of a cold restart at ``t`` in a step started at ``t0``
        (inf: none), None if it would not restart (``gcmpc_das_restart_limit``)."""
        lim = float(self._lib.gcmpc_das_restart_limit(self._h, t0, t))
        return None if lim < 0 else (lim or math.inf)

    def pivot_tol(self, design: int) -> float:
        """DAQP's pivot_tol in design ``design``'s workspace (NaN: not set up)."""
        return float(self._lib.gcmpc_das_pivot_tol(self._h, design))

    def xref(self) -> tuple[float, float]:
        """The driver-reference state (vy_ref [m/s], r_ref [rad/s]) the next step starts from
        (``gcmpc_das_xref``)."""
        self._lib.gcmpc_das_xref(self._h, self._xref)
        return self._xref[0], self._xref[1]

    def step(self, vx: float, vy: float, r: float, delta_driver: float) -> COutput:
        """One period; the returned structure is reused by the next call."""
        i = self._in
        i.vx, i.vy, i.r, i.delta_driver = vx, vy, r, delta_driver
        self._step(self._h, self._pin, self._pout)
        return self._out

    def close(self) -> None:
        if self._h:
            self._lib.gcmpc_das_free(self._h)
            self._h = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()


# ---- the shared library of exported data, compiled into a cache -------------------------------

@dataclass(frozen=True)
class CachedLibrary:
    path: Path  # the shared library
    data_sha256: str  # the exported data's SHA-256 (the folder's key)
    build_key: str  # SHA-256 of the sources, flags and compiler it was compiled with
    built: bool  # compiled by this call (False: reused)


def _build_key(data_sha: str, daqp_files: list[Path], cc: str, schedule_key: str) -> str:
    """What the library depends on besides the data (:func:`.build.build_fingerprint`): the
    library's C sources and DAQP's, the flags, the compiler, the C emission, the compile
    commands (build.py), this module, and the schedule's cache key that the library reports
    (equal designs from another design source have another key)."""
    here = Path(__file__)
    return build_fingerprint(
        data_sha, [*(C_DIR / n for n in (*LIB_SOURCES, *LIB_HEADERS)), *daqp_files, here,
                   here.with_name("export.py"), here.with_name("build.py")], cc,
        f"schedule {schedule_key}")


def cached_library(data: ControllerData, cache_root: Path,
                   daqp_dir: Path | None = None) -> CachedLibrary:
    """``libgcmpc_das.so`` of ``data`` in ``cache_root/<data sha256>/<build key[:16]>/``,
    compiled there when missing (shared library only: DAQP, the controller, the data; the
    API exported). Concurrent callers (campaign workers) are safe: each compiles in a folder
    of its own and renames it into place atomically; a loser of that race uses the winner's.
    ``daqp_dir``: where DAQP's source distribution is fetched (default ``build/``, shared with
    ``python -m fmu_build.controller``)."""
    sha = data.strings["data_sha256"]
    cc = compiler()
    try:
        daqp = daqp_source(daqp_dir or REPO_ROOT / "build")
    except RuntimeError as exc:
        raise FmuBuildError(str(exc)) from None
    key = _build_key(sha, daqp.sources + daqp.headers, cc, data.strings["schedule_key"])
    final = Path(cache_root) / sha / key[:16]
    lib = final / LIB_NAME
    if lib.is_file():
        return CachedLibrary(lib, sha, key, built=False)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=".build-"))
    tmp.chmod(0o755)  # a shared cache (mkdtemp makes it private)
    try:
        _compile(data, daqp, cc, tmp)
        (tmp / "stamp.json").write_text(json.dumps(
            {"data_sha256": sha, "build_key": key, "schedule_key": data.strings["schedule_key"],
             "daqp": daqp.version, "compiler": compiler_version(cc)}, indent=1))
        BUILD_COUNT["builds"] += 1
        if not install(tmp, final):
            return CachedLibrary(lib, sha, key, built=False)  # another process was first
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return CachedLibrary(lib, sha, key, built=True)


def install(staged: Path, final: Path, lib_name: str = LIB_NAME) -> bool:
    """Rename the folder ``staged`` to ``final`` (atomic); False when ``final`` holds
    ``lib_name`` already (another process installed the same build first: ``staged`` is left
    to the caller)."""
    try:
        os.rename(staged, final)
    except OSError:
        if (final / lib_name).is_file():
            return False
        raise
    return True


def _compile(data: ControllerData, daqp: DaqpSource, cc: str, out: Path) -> None:
    """Compile the shared library into ``out`` (its objects in ``out/obj``, removed)."""
    src, obj = out / "src", out / "obj"
    src.mkdir()
    obj.mkdir()
    for f in (*daqp.sources, *daqp.headers):
        shutil.copy2(f, src / f.name)
    for n in (*LIB_SOURCES, *LIB_HEADERS):
        shutil.copy2(C_DIR / n, src / n)
    (src / "gcmpc_das_data.c").write_text(emit_c(data))
    jobs = shared_lib_jobs(cc, daqp.sources, src, obj)
    # the data file (MBs of constants) compiles alongside the small ones
    procs = [(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True),
              cmd) for cmd, _ in jobs]
    failed = []
    for p, cmd in procs:
        text, _ = p.communicate()
        if p.returncode != 0:
            failed.append(f"$ {' '.join(cmd)}\n{text}")
    if failed:
        raise FmuBuildError("libgcmpc_das compile failed:\n" + "\n".join(failed))
    objs = [o for _, o in jobs]
    link = subprocess.run(shared_lib_link_cmd(cc, out / LIB_NAME, objs),
                          capture_output=True, text=True, check=False)
    if link.returncode != 0:
        raise FmuBuildError(f"libgcmpc_das link failed:\n{link.stderr}{link.stdout}")
    shutil.rmtree(obj)
    shutil.rmtree(src)
