"""The C code's failed DAQP set-up paths free what they allocated (LeakSanitizer).

DAQP's ``setup_daqp_main`` drops, but does not free, a settings block its caller allocated when
it refuses a problem; ``setup_work`` in ``c/gcmpc_das.c`` (libgcmpc_das, the FMUs) and
``dm_setup`` in ``c/daqp_model.c`` (the Python backend's C DAQP) free it themselves.
``fmu_build/controller/tools/setup_failure.c`` drives both paths on a copy of the exported data
whose design (the one of a 20 m/s straight-ahead state) has a row DAQP refuses (blower >
bupper), built with ``-fsanitize=address`` from this build's sources: LeakSanitizer fails the
process at exit on any block left. Checked by hand that it does: with either
``free(settings)`` removed the process exits 1 with "272 bytes leaked in 2 allocations" (two
set-ups of the design: gcmpc_das_prepare and the step) or "136 bytes in 1" (dm_setup).
Takes ~20-30 s on this loaded machine (load ~15; DAQP and the controller compiled with ASan at
-O0, two at a time; the exported data object is taken from the static library): a slow test.
"""

from __future__ import annotations

import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmu_build.build import REPO_ROOT, compiler
from fmu_build.controller.build import C_DIR, build_controller
from fmu_build.controller.daqp_source import daqp_source
from gcmpc_fmu import das
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.threads import single_blas_thread

ASAN = ("-g", "-O0", "-fsanitize=address", "-fno-omit-frame-pointer")  # -O0: compiles fastest


def _compile(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


@pytest.fixture(scope="module")
def setup_failure(tmp_path_factory) -> Path:
    with single_blas_thread():
        cb = build_controller()
    cc = compiler()
    tmp = tmp_path_factory.mktemp("leaks")
    (tmp / "probe.c").write_text("int main(void) { return 0; }\n")
    probe = _compile([cc, "-fsanitize=address", str(tmp / "probe.c"), "-o", str(tmp / "probe")])
    if probe.returncode != 0:
        pytest.skip(f"{cc} has no -fsanitize=address: {probe.stderr[-300:]}")
    data_obj = tmp / "gcmpc_das_data.o"
    subprocess.run(["ar", "x", str(cb.static_lib), data_obj.name], cwd=tmp, check=True)
    daqp = daqp_source(REPO_ROOT / "build")
    inc = [f"-I{daqp.include}", f"-I{C_DIR}"]
    sources = [*daqp.sources, C_DIR / "gcmpc_das.c", C_DIR / "daqp_model.c",
               C_DIR.parent / "tools" / "setup_failure.c"]
    objs = [tmp / f"{i}_{s.stem}.o" for i, s in enumerate(sources)]
    jobs = [[cc, "-std=c99", *ASAN, *inc, "-c", str(s), "-o", str(o)]
            for s, o in zip(sources, objs, strict=True)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        for p in pool.map(_compile, jobs):
            assert p.returncode == 0, p.stderr
    exe = tmp / "setup_failure"
    link = _compile([cc, *ASAN, *map(str, objs), str(data_obj), "-lm", "-o", str(exe)])
    assert link.returncode == 0, link.stderr
    return exe


def test_a_refused_daqp_setup_frees_its_blocks(setup_failure):
    run = subprocess.run([str(setup_failure), "20", "0", "0", "0"], capture_output=True,
                         text=True, check=False,
                         env={"ASAN_OPTIONS": "detect_leaks=1:exitcode=23"})
    print(run.stdout, run.stderr[-2000:])
    assert run.returncode == 0, run.stderr[-3000:]
    f = run.stdout.split()
    got = dict(zip(f[0::2], f[1::2], strict=True))
    assert int(got["design"]) >= 0
    assert got["prepare"] == "-1"  # the refused design reported by gcmpc_das_prepare
    # prepare tries every design once; the refused one is not tried again by the steps on it,
    # before or after a reset (the Python controller's setup_refused)
    assert int(got["setups"]) == int(got["designs"]) and got["steps_setups"] == "0"
    assert vocabulary.name_of(int(got["status"])) == "fallback"
    assert das.REASONS[int(got["reason"]) - 1] == "solver-failed"
    assert int(got["dm_flag"]) < 0 and got["dm_model"] == "0"  # dm_setup refused it too
