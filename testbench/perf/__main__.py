"""Run the project's benchmarks: ``python -m testbench.perf [NAME ...] [-- ARGS]``."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import testbench.perf as perf_pkg


def available() -> list[str]:
    mods = pkgutil.iter_modules(perf_pkg.__path__)
    return sorted(m.name for m in mods if not m.name.startswith("_"))


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    names = argv or available()
    unknown = [n for n in names if n not in available()]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    rc = 0
    for name in names:
        print(f"== benchmark {name} ==")
        rc |= importlib.import_module(f"testbench.perf.{name}").main(extra)
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
