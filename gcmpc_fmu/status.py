"""The controller-status vocabulary, read from the DBC's ``St_SolverStatus`` value table.

``can_dbc/sbw.dbc`` is the single source: its ``VAL_`` table of ``SBW_EcuStatus.St_SolverStatus``
gives every status name a code on the bus, and :class:`SolverStatus` is built from it at import
(nothing here retypes the table). Names are the strings controllers put in
``SteeringCommand.status`` (e.g. "optimal", "passthrough-low-speed"); the enum members are the
same names upper-cased with ``-`` as ``_`` (``SolverStatus.PASSTHROUGH_LOW_SPEED``).

:data:`SEVERITY` orders the optimizing statuses from best to worst (the DAS reports the worst
over the designs it blends); it names members, so a status missing from the DBC is an import
error, not a silent "other".
"""

from __future__ import annotations

import re
from enum import IntEnum
from functools import lru_cache
from pathlib import Path

__all__ = ["DBC_PATH", "SEVERITY", "SolverStatus", "code_of", "name_of", "severity"]

# the DBC next to the package, found as gcmpc_fmu.can.dbc finds it (repository root/can_dbc)
DBC_PATH = Path(__file__).resolve().parents[1] / "can_dbc" / "sbw.dbc"
_MESSAGE = "SBW_EcuStatus"
_SIGNAL = "St_SolverStatus"


@lru_cache(maxsize=2)
def _value_table(path: Path = DBC_PATH) -> dict[int, str]:
    """{code: name} of the solver-status signal, from the DBC's ``VAL_`` line for it."""
    text = path.read_text(encoding="utf-8", errors="replace")
    msg = re.search(rf"^BO_\s+(\d+)\s+{_MESSAGE}\s*:", text, re.M)
    if msg is None:
        raise RuntimeError(f"{path}: no message {_MESSAGE}")
    val = re.search(rf"^VAL_\s+{msg.group(1)}\s+{_SIGNAL}\s+(.*?);", text, re.M | re.S)
    if val is None:
        raise RuntimeError(f"{path}: no VAL_ table for {_MESSAGE}.{_SIGNAL}")
    pairs = re.findall(r'(\d+)\s+"([^"]*)"', val.group(1))
    table = {int(c): name for c, name in pairs}
    if len(table) != len(pairs) or len(set(table.values())) != len(table):
        raise RuntimeError(f"{path}: duplicate code or name in the {_SIGNAL} value table")
    return table


SolverStatus = IntEnum(  # type: ignore[misc]
    "SolverStatus",
    {name.upper().replace("-", "_"): code for code, name in sorted(_value_table().items())},
    module=__name__,
)
SolverStatus.__doc__ = "Controller status codes of St_SolverStatus (from can_dbc/sbw.dbc)."

_NAME = {int(s): _value_table()[int(s)] for s in SolverStatus}
_CODE = {name: code for code, name in _NAME.items()}

# best to worst; the DAS reports the worst status over its blended solves
SEVERITY: tuple[SolverStatus, ...] = (
    SolverStatus.OPTIMAL, SolverStatus.SOFT, SolverStatus.INFEASIBLE, SolverStatus.FALLBACK,
)
_RANK = {_NAME[int(s)]: i for i, s in enumerate(SEVERITY)}


def name_of(status: SolverStatus | int) -> str:
    """The status string of a code (the DBC's name; "other" for a code it does not name)."""
    return _NAME.get(int(status), _NAME[int(SolverStatus.OTHER)])


def code_of(name: str) -> int:
    """The bus code of a status string ("other" for a string the DBC does not name)."""
    return _CODE.get(name, int(SolverStatus.OTHER))


def severity(name: str) -> int:
    """Rank of an optimizing status in :data:`SEVERITY` (unknown strings rank as the worst)."""
    return _RANK.get(name, len(SEVERITY) - 1)
