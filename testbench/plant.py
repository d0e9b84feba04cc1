"""The plant registry: :func:`open_plant` picks co-simulation (:mod:`testbench.plant_cs`) or
Model Exchange (:mod:`testbench.plant_me`) for an FMU. Both implementations are imported here and
neither imports this module, so there is no import circle; the names the bench uses
(``FmuPlant``, ``MePlant``, ``PlantError``, ``PlantInfo``) are re-exported."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from testbench.plant_cs import FmuPlant, PlantError, PlantInfo, model_description
from testbench.plant_interface import PlantInterface
from testbench.plant_me import MePlant

__all__ = ["PLANT_KINDS", "FmuPlant", "MePlant", "PlantError", "PlantInfo", "open_plant"]

PLANT_KINDS = ("auto", "cs", "me")


def open_plant(
    path: str | Path,
    interface: PlantInterface | None = None,
    parameters: dict[str, float | bool] | None = None,
    kind: str = "auto",
    **options: Any,
) -> FmuPlant:
    """The plant for an FMU: co-simulation (:class:`FmuPlant`, the FMU's own solver) or Model
    Exchange (:class:`MePlant`, FMI 2.0 or 3.0, integrated by the bench between the
    communication points).

    ``kind``: ``"auto"`` prefers co-simulation when the FMU has both, ``"cs"`` / ``"me"`` force
    one. ``options`` go to the plant class (e.g. ``rtol`` for Model Exchange). Raises
    :class:`PlantError` (unreadable FMU, missing interface kind) or
    :class:`~testbench.plant_interface.InterfaceError` (variables that do not fit).
    """
    if kind not in PLANT_KINDS:
        raise ValueError(f"plant kind {kind!r}: expected one of {', '.join(PLANT_KINDS)}")
    p = Path(path)
    if not p.exists():
        raise PlantError(f"plant FMU not found: {p}")
    try:
        md = model_description(p)
    except Exception as exc:
        raise PlantError(f"cannot read {p}: {exc}") from exc
    has_cs, has_me = md.coSimulation is not None, md.modelExchange is not None
    if kind == "auto":
        kind = "cs" if has_cs else "me" if has_me else "none"
    if kind == "none" or (kind == "cs" and not has_cs) or (kind == "me" and not has_me):
        offered = [n for n, ok in (("co-simulation", has_cs), ("model exchange", has_me)) if ok]
        raise PlantError(f"{p} ({md.modelName}, FMI {md.fmiVersion}) has no "
                         f"{'usable' if kind == 'none' else kind.upper()} interface; it offers: "
                         f"{', '.join(offered) or 'nothing'}")
    if kind == "me":
        return MePlant(p, interface=interface, parameters=parameters, **options)
    return FmuPlant(p, interface=interface, parameters=parameters, **options)
