"""Benchmarks of the project: ``python -m testbench.perf [NAME ...]``.

Each submodule (``fmu``, ``gcmpc``, ``bench``, ``can``, ...) has a ``main(argv) -> int`` that
prints its figures. With no name, every benchmark runs in turn.
"""
