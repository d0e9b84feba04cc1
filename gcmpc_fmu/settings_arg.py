"""One parser for the ``--set KEY=VALUE`` controller settings of every command line.

``gcmpc-bench run --set``, ``gcmpc-ecu --set``, ``python -m fmu_build.controller --set``,
``python -m testbench.slack_use --set``, ``python -m testbench.perf horizon``'s items and
``python -m testbench.perf.terminal_diagnose --set`` read their settings here: VALUE is JSON
(``qp_norm='"polygon"'``, ``rate_fraction=null``, ``soft=false``) or a Python literal
(``switch_rule="hold"``, ``rate_horizon=False``, ``rate_fraction=None``). The keys are those of
the controller's settings (``DasSettings``, the ``DesignSpec`` fields it passes on); the
controller refuses an unknown one by name.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Iterable
from typing import Any


def parse_settings(pairs: Iterable[str]) -> dict[str, Any]:
    """``{KEY: value}`` of ``KEY=VALUE`` items (the last one of a key wins); a ValueError that
    names the item for one without ``=``, with a key that is not an identifier, or whose
    VALUE is neither JSON nor a Python literal."""
    out: dict[str, Any] = {}
    for item in pairs:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. qp_norm='\"polygon\"'")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            try:
                value = ast.literal_eval(text.strip())
            except (ValueError, SyntaxError):
                raise ValueError(f"--set {item!r}: VALUE must be JSON or a Python literal (a "
                                 f"string needs quotes: {key}='\"{text}\"')") from None
        out[key] = value
    return out
