"""DAQP of the C controller's build for the Python controller: ``libdaqp_model.so``, DAQP's
sources (the sdist, :mod:`.daqp_source`) compiled with the same commands as in libgcmpc_das
(:func:`.build.daqp_jobs`) plus ``c/daqp_model.c`` (an API shaped like ``daqp.Model``) and
``c/qp_kernel.c`` (the per-solve kernel of the DaqpBackend option ``kernel``), cached
under ``<cache>/clib/daqp_model/<build key[:16]>/`` like the gcmpc-c libraries.

``DaqpBackend`` takes it with the option ``library`` (``solver_options={"daqp": {"library":
str(daqp_model_library())}}``; ``gcmpc_fmu.gcmpc.backend_daqp.CDaqpModel``): the Python
controller then solves with the same DAQP machine code as the C controller, so that the two
take the same path at a nearly degenerate step where the PyPI wheel's build and ours part at
the rounding level (docs/controller_fmu.md "Deviation")."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from fmu_build.build import REPO_ROOT, FmuBuildError, compiler
from fmu_build.controller.build import C_DIR, CFLAGS, build_fingerprint, daqp_jobs
from fmu_build.controller.clib import install
from fmu_build.controller.daqp_source import daqp_source
from gcmpc_fmu.schedule import cache_dir

__all__ = ["LIB_NAME", "daqp_model_library"]

LIB_NAME = "libdaqp_model.so"
SHIM = "daqp_model.c"
KERNEL = "qp_kernel.c"
HEADER = "daqp_model.h"


def _python_include() -> Path | None:
    """This interpreter's C headers (``Python.h``), where installed: qp_kernel.c is then
    compiled with its per-solve call as a Python function too (module ``_qp_kernel``, in the
    same library: :class:`gcmpc_fmu.gcmpc.backend_daqp.QpKernel`; without them, ctypes'
    call). The library is then for this interpreter's version (its ``pyconfig.h`` is in the
    build key)."""
    import sysconfig

    inc = sysconfig.get_paths().get("include")
    if inc and (Path(inc) / "Python.h").is_file() and (Path(inc) / "pyconfig.h").is_file():
        return Path(inc)
    return None


def daqp_model_library(cache_root: Path | None = None, daqp_dir: Path | None = None) -> Path:
    """The path of ``libdaqp_model.so`` (compiled on first use; concurrent callers safe as in
    :func:`.clib.cached_library`). ``cache_root``: default ``<schedule cache>/clib``."""
    root = Path(cache_root) if cache_root else cache_dir() / "clib"
    cc = compiler()
    try:
        daqp = daqp_source(daqp_dir or REPO_ROOT / "build")
    except RuntimeError as exc:
        raise FmuBuildError(str(exc)) from None
    here = Path(__file__)
    py_inc = _python_include()
    key = build_fingerprint("daqp_model", [C_DIR / SHIM, C_DIR / KERNEL, C_DIR / HEADER,
                                           *daqp.sources, *daqp.headers, here,
                                           here.with_name("build.py"),
                                           *([py_inc / "pyconfig.h"] if py_inc else [])], cc,
                            extra=f"python {py_inc}")
    final = root / "daqp_model" / key[:16]
    lib = final / LIB_NAME
    if lib.is_file():
        return lib
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=".build-"))
    tmp.chmod(0o755)
    try:
        src, obj = tmp / "src", tmp / "obj"
        src.mkdir()
        obj.mkdir()
        for f in (*daqp.sources, *daqp.headers):
            shutil.copy2(f, src / f.name)
        for name in (SHIM, KERNEL, HEADER):
            shutil.copy2(C_DIR / name, src / name)
        jobs = daqp_jobs(cc, daqp.sources, src, obj)
        for name, o in ((SHIM, "shim.o"), (KERNEL, "qp_kernel.o")):
            py = ["-DQK_PYTHON", f"-I{py_inc}"] if (name == KERNEL and py_inc) else []
            jobs.append(([cc, *CFLAGS, *py, f"-I{src}", "-c", str(src / name), "-o",
                          str(obj / o)], str(obj / o)))
        for cmd, _ in jobs:
            p = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if p.returncode != 0 and "-DQK_PYTHON" in cmd:
                # Python's headers there but unusable: the kernel without its module (the
                # ctypes call, which needs no header; the library's behaviour is the same)
                cmd = [c for c in cmd if c != "-DQK_PYTHON" and c != f"-I{py_inc}"]
                p = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if p.returncode != 0:
                raise FmuBuildError(f"$ {' '.join(cmd)}\n{p.stderr}{p.stdout}")
        link = subprocess.run([cc, "-shared", "-o", str(tmp / LIB_NAME), *(o for _, o in jobs),
                               "-lm"], capture_output=True, text=True, check=False)
        if link.returncode != 0:
            raise FmuBuildError(f"libdaqp_model link failed:\n{link.stderr}{link.stdout}")
        shutil.rmtree(obj)
        shutil.rmtree(src)
        install(tmp, final, LIB_NAME)  # (another process may have been first)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return lib
