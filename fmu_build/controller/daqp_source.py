"""DAQP's C library from its published source distribution, fetched at build time.

The version is the installed Python package's (``importlib.metadata.version("daqp")``), so the C
controller and the Python controller run the same solver code. ``pip download daqp==<version>
--no-binary daqp --no-deps`` fetches the sdist from the package index into ``build/daqp/``
(only DAQP itself from source; its build requirements, needed by pip to read the sdist's
metadata, come as wheels); it is unpacked there and its ``csrc/`` compiled with the flags of
the Python package's own build (``setup.py``: ``-O3 -DPROFILING -fassociative-math
-fno-signed-zeros -fno-trapping-math``). Nothing of DAQP is kept in this repository; its
``LICENSE`` (MIT) goes into the FMU.
"""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import tarfile
from dataclasses import dataclass
from pathlib import Path

from gcmpc_fmu.gcmpc.backend_daqp import check_daqp_version

__all__ = ["DAQP_CFLAGS", "DaqpSource", "daqp_source", "daqp_version"]

DAQP_CFLAGS: tuple[str, ...] = ("-O3", "-DPROFILING", "-fassociative-math", "-fno-signed-zeros",
                                "-fno-trapping-math")


@dataclass(frozen=True)
class DaqpSource:
    version: str
    root: Path  # the unpacked sdist

    @property
    def include(self) -> Path:
        return self.root / "csrc" / "include"

    @property
    def sources(self) -> list[Path]:
        return sorted((self.root / "csrc" / "src").glob("*.c"))

    @property
    def headers(self) -> list[Path]:
        return sorted(self.include.glob("*.h"))

    @property
    def license(self) -> Path:
        return self.root / "LICENSE"


def daqp_version() -> str:
    """The installed DAQP Python package's version."""
    return importlib.metadata.version("daqp")


def daqp_source(build_dir: Path, version: str | None = None) -> DaqpSource:
    """The unpacked DAQP sdist of ``version`` (default: the installed one) under
    ``build_dir/daqp/``, downloaded with pip if it is not there yet."""
    ver = version or daqp_version()
    check_daqp_version(ver, "the DAQP sdist")  # PIVOT_TOL's semantics (backend_daqp)
    base = Path(build_dir) / "daqp"
    base.mkdir(parents=True, exist_ok=True)
    root = base / f"daqp-{ver}"
    tarball = base / f"daqp-{ver}.tar.gz"
    if not (root / "csrc" / "src" / "daqp.c").is_file():
        if not tarball.is_file():
            cmd = [sys.executable, "-m", "pip", "download", f"daqp=={ver}", "--no-binary", "daqp",
                   "--no-deps", "--disable-pip-version-check", "-q", "-d", str(base)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0 or not tarball.is_file():
                raise RuntimeError(f"could not fetch the DAQP {ver} source distribution "
                                   f"({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")
        with tarfile.open(tarball) as tf:
            tf.extractall(base, filter="data")
    src = DaqpSource(ver, root)
    if not src.sources or not src.license.is_file():
        raise RuntimeError(f"{root}: not a DAQP source distribution (csrc/src/*.c, LICENSE)")
    return src
