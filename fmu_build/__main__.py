"""``python -m fmu_build``: build, package and validate the plant FMUs."""

from __future__ import annotations

import argparse
import sys

from fmu_build.build import DEFAULT_OUT_DIR, FmuBuildError, build_all
from fmu_build.table import INTERFACES, MODELS


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the process exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m fmu_build",
        description="Build the plant FMUs (FMI 2.0 / 3.0, co-simulation and Model Exchange) for "
                    "this platform.")
    parser.add_argument("--out-dir", default=str(DEFAULT_OUT_DIR),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--model", action="append", choices=MODELS, dest="models",
                        help="model to build (repeatable; default: SingleTrack)")
    parser.add_argument("--interface", action="append", choices=INTERFACES, dest="interfaces",
                        help="cs or me (repeatable; default: cs)")
    parser.add_argument("--all", action="store_true",
                        help="every model and interface: SingleTrack and TwoTrack x "
                             "FMI 2.0 / 3.0 x "
                             "CS / ME (8 FMUs), and the controller FMUs (--controller)")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    parser.add_argument("--controller", action="store_true",
                        help="also (with --all: anyway; alone: only) the GCMPC_DAS controller "
                             "FMUs and libgcmpc_das (python -m fmu_build.controller)")
    args = parser.parse_args(argv)
    try:
        if not args.controller or args.all or args.models or args.interfaces:
            build_all(out_dir=args.out_dir, force=args.force,
                      models=list(MODELS) if args.all else args.models,
                      interfaces=list(INTERFACES) if args.all else args.interfaces,
                      report=lambda r: print(r.describe(), flush=True))
        if args.controller or args.all:
            from fmu_build.controller.build import build_controller
            from gcmpc_fmu.threads import single_blas_thread

            with single_blas_thread():
                res = build_controller(out_dir=args.out_dir, force=args.force)
            print(res.describe(), flush=True)
    except FmuBuildError as exc:
        print(f"fmu_build: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
