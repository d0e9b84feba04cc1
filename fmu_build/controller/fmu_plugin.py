"""The "fmu:<path>" controller: a GCMPC_DAS FMU (``gcmpc_fmu.fmu_controller.FmuController``)
checked to be the controller the caller asks for (a plugin of :mod:`gcmpc_fmu.controllers`,
declared in ``pyproject.toml``).

``make_controller("fmu:build/fmus/slalom-horizon7/GCMPC_DAS-fmi2.fmu", vehicle=, box=, Ts=,
deadline=, deadline_clock=, horizon=7)``: the keywords beyond the budget are the "gcmpc"
settings the FMU was built with (``python -m fmu_build.controller --set horizon=7``; none for
the default build). Two checks, both by name, in every caller (the bench, ``gcmpc-ecu``, a
script): the FMU's schedule key must be the key of the designs the vehicle, box, period and
those settings give, and its data fingerprint that of the export of the same controller
(``make_gcmpc`` with :data:`.export.C_SETTINGS` and those settings; the default budget is a
run-time parameter, outside the fingerprint: ``export.RUNTIME_DEFAULTS``): the key covers the
designs only, the fingerprint also the online settings, so an FMU built with ``--set ax_max=0``
is refused where the caller does not say so. One export per distinct question in a process
(~0.6 s for the slalom's 350 designs).
"""

from __future__ import annotations

from typing import Any

from fmu_build.controller.export import export_controller, over_c_settings
from gcmpc_fmu import das
from gcmpc_fmu.fmu_controller import FmuController

__all__ = ["make_fmu_controller"]

# the caller's own vehicle, box and period come as vehicle / box / Ts, not as settings
_RUN_OWNED = frozenset({"params", "box", "Ts"})
_OBJECTS = frozenset({"spec", "settings", "schedule"})
# expected data fingerprint by (schedule key, the settings named)
_DATA: dict[tuple[str, str], str] = {}


def make_fmu_controller(target: str, vehicle: Any = None, box: Any = None,
                        Ts: float | None = None, deadline: float | None = 0.005,
                        deadline_clock: str = "cpu", **settings: Any) -> FmuController:
    """The FMU at ``target`` if it holds the designs and the data of ``make_gcmpc(vehicle, box, Ts,
    **settings, **C_SETTINGS)``; a ValueError naming what differs otherwise. ``deadline`` [s]
    (None: no budget) and ``deadline_clock`` ("cpu" / "wall") set its parameters. The settings
    are kept as :attr:`FmuController.built_with`."""
    owned = sorted(set(settings) & _RUN_OWNED)
    if owned:
        raise ValueError(f"the controller FMU: {owned} come from the run, not from settings")
    objects = sorted(set(settings) & _OBJECTS)
    if objects:
        raise ValueError(f"the controller FMU: {objects} are objects; give the settings it was "
                         "built with as KEY=VALUE")
    merged = over_c_settings(settings)  # a C_SETTINGS key with another value: refused
    # the designs "gcmpc" makes for this vehicle, box, period and settings (a box with an
    # additive channel: the refined speed grid); an unknown setting is refused by name here
    key = das.design_spec(vehicle, box, Ts, **settings).key()
    try:
        ctrl = FmuController(target, expected_key=key, deadline=deadline,
                             deadline_clock=deadline_clock)
    except ValueError as exc:
        if settings and "asks for" in str(exc):
            raise ValueError(f"{exc} (the settings given: {settings})") from None
        raise
    try:
        _check_data(ctrl, vehicle, box, Ts, settings, merged)
    except BaseException:
        ctrl.close()
        raise
    ctrl.built_with = dict(settings)
    return ctrl


def _check_data(ctrl: FmuController, vehicle: Any, box: Any, Ts: float | None,
                settings: dict[str, Any], merged: dict[str, Any]) -> None:
    q = (ctrl.schedule_key, repr(sorted(settings.items())))
    if q not in _DATA:
        twin = das.make_gcmpc(vehicle, box, Ts, **merged)
        _DATA[q] = export_controller(twin).strings["data_sha256"]
    want = _DATA[q]
    if ctrl.data_sha256 != want:
        named = f"the settings {settings}" if settings else "no settings: the default build's"
        raise ValueError(
            f"{ctrl.path}: its data {ctrl.data_sha256[:16]}... are not those of the controller "
            f"asked for {want[:16]}... ({named}): it was built with other settings (e.g. --set "
            "ax_max=...); give it the settings it was built with, or rebuild it")


make_fmu_controller.takes_vehicle = True  # type: ignore[attr-defined]  # the registry's flag
