"""``python -m fmu_build.controller``: build GCMPC_DAS-fmi2.fmu, GCMPC_DAS-fmi3.fmu and
libgcmpc_das from the default controller's schedule (see :mod:`fmu_build.controller.build`);
``--scenario NAME``: from the controller ``gcmpc-bench run NAME`` designs (the scenario's box
and step, the plant interface's vehicle) into ``build/fmus/NAME/`` and
``build/libgcmpc_das-NAME/``."""

from __future__ import annotations

import argparse
import sys

from fmu_build.build import REPO_ROOT, FmuBuildError
from fmu_build.controller.build import build_controller, scenario_controller
from gcmpc_fmu.threads import single_blas_thread


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmu_build.controller",
                                 description="Build the GCMPC_DAS controller FMUs (FMI 2.0 / 3.0 "
                                             "co-simulation) and libgcmpc_das.")
    ap.add_argument("--out-dir", default=None, help="FMU folder (default build/fmus)")
    ap.add_argument("--lib-dir", default=None, help="library folder (default build/libgcmpc_das)")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--scenario", default=None,
                    help="build for this bench scenario's controller (its box and step) "
                         "instead of the default one")
    args = ap.parse_args(argv)
    try:
        with single_blas_thread():
            out_dir, lib_dir, ctrl = args.out_dir, args.lib_dir, None
            if args.scenario is not None:
                ctrl = scenario_controller(args.scenario)
                out_dir = out_dir or str(REPO_ROOT / "build" / "fmus" / args.scenario)
                lib_dir = lib_dir or str(REPO_ROOT / "build" / f"libgcmpc_das-{args.scenario}")
            res = build_controller(out_dir, lib_dir, force=args.force, controller=ctrl)
    except FmuBuildError as exc:
        print(f"fmu_build.controller: error: {exc}", file=sys.stderr)
        return 1
    print(res.describe(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
