"""The solvers' time limits within a step's deadline: one rule for the Python backends
(``cut_time_limit``), ``GCMPC.solve``'s second solves and the C controller's cold restart
(``gcmpc_das_restart_limit`` in ``fmu_build/controller/c/gcmpc_das.c`` mirrors
:func:`second_solve_limit`; ``TIME_LIMIT_FLOOR`` is exported into its data)."""

from __future__ import annotations

import math

__all__ = ["TIME_LIMIT_FLOOR", "as_daqp", "cut_limit", "second_solve_limit"]

# [s] the least limit a cut gives a solver: a limit must stay > 0 (DAQP reads 0 as none), and a
# second solve started with no time left then stops at its first clock check
TIME_LIMIT_FLOOR = 1e-6


def cut_limit(base: float, seconds: float | None) -> float:
    """[s] The configured limit ``base`` (inf: none) cut to ``seconds``, at least
    ``TIME_LIMIT_FLOOR``; ``base`` itself for ``seconds=None``."""
    return base if seconds is None else min(base, max(seconds, TIME_LIMIT_FLOOR))


def second_solve_limit(now: float, start_before: float, solvers_end: float | None,
                       base: float) -> float | None:
    """[s] The time limit of a second solve (a cold restart, the backup) started at ``now``,
    or None if it is not started: only before ``start_before`` (``GCMPC.solve``'s
    ``deadline``: the step's deadline less ``DasSettings.backup_room``), with ``base`` (inf:
    none) cut to end at ``solvers_end`` (``DasSettings.solvers_room`` after the step's start;
    None: not cut)."""
    if not now < start_before:
        return None
    return cut_limit(base, None if solvers_end is None else solvers_end - now)


def as_daqp(limit: float) -> float:
    """DAQP's spelling of a limit: 0 is none."""
    return 0.0 if math.isinf(limit) else limit
