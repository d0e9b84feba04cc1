"""The controller registry sits one floor above the interface and the implementations: no
import circle between them (read from the sources' import statements)."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "gcmpc_fmu"


def imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_registry_is_one_floor_up() -> None:
    reg = imports(PKG / "controllers.py")
    assert {"gcmpc_fmu.controller", "gcmpc_fmu.das"} <= reg
    for low in ("controller.py", "das.py", "status.py", "schedule.py"):
        mods = imports(PKG / low)
        assert not any(m.startswith("gcmpc_fmu.controllers") for m in mods), low
    assert not any(m.startswith("gcmpc_fmu.das") for m in imports(PKG / "controller.py"))
    # the library imports nothing of the vehicle, the registry or the vocabulary
    for f in (PKG / "gcmpc").glob("*.py"):
        assert not any(m.startswith("gcmpc_fmu.") and not m.startswith("gcmpc_fmu.gcmpc")
                       for m in imports(f)), f.name
