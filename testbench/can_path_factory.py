"""The CAN bridge as a run's control path: :class:`CanPathFactory` and :func:`make_path_factory`.

``gcmpc-bench run`` (:mod:`testbench.cli`) and the campaign engine's runs
(:mod:`testbench.campaign.runner`, the campaign and falsification runs) build their control path
here, so a campaign run with a CAN path is the run ``gcmpc-bench run --bus ...`` makes of the
same scenario file (its ``[can]`` table: fault injection and its seed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from testbench.run_setup import SetupError, bus_cycle_mismatches, check_period


@dataclass(frozen=True)
class CanPathFactory:
    """The CAN bridge as a run's control path, on python-can interface ``bus`` (lockstep, or
    the ECU on its own clock with ``realtime``), with the ECU and the rack node at the run's
    step. The DBC's cycle times fix the step a CAN path can run at. ``log``: record the bus to
    ``sbw.log`` / ``sbw.blf`` in the run's folder (the recording does not change the run)."""

    bus: str
    channel: str | None = None
    realtime: bool = False
    ecu: str = "inprocess"
    can_settings: dict[str, Any] = field(default_factory=dict)
    log: bool = True

    def check(self, step: float) -> None:
        bad = bus_cycle_mismatches(step)
        if bad:
            raise SetupError(f"the CAN path cannot run at the {1e3 * step:g} ms step: the DBC "
                             f"(can_dbc/sbw.dbc) cycle times are {', '.join(bad)}")
        from testbench.can_path import CanPathConfig

        try:  # refuse bad fault-injection / key settings before anything is written
            CanPathConfig.from_mapping({**self.can_settings, "interface": self.bus})
        except ValueError as exc:
            raise SetupError(f"CAN settings: {exc}") from None

    def __call__(self, controller: Any, out_dir: Path, step: float) -> Any:
        from testbench.can_path import CanPath

        cfg: dict[str, Any] = {**self.can_settings, "interface": self.bus, "ecu": self.ecu,
                               "period": step,
                               "mode": "realtime" if self.realtime else "lockstep"}
        if self.channel is not None:
            cfg["channel"] = self.channel
        path = CanPath(controller, cfg, log_dir=out_dir if self.log else None)
        check_period("the ECU (EcuConfig.period)", path.config.ecu_config.period, step)
        check_period("the rack actuator node", path.rack.period, step)
        return path


def make_path_factory(bus: str, channel: str | None, realtime: bool,
                      ecu: str = "inprocess",
                      can_settings: dict[str, Any] | None = None,
                      log: bool = True) -> CanPathFactory | None:
    """The control path: ``none`` = controller in-process without CAN; otherwise the CAN bridge
    (:class:`CanPathFactory`); ``can_settings``: more CanPathConfig settings (a scenario's
    ``[can]`` table, fault injection, the SecOC key)."""
    if bus == "none":
        return None
    return CanPathFactory(bus, channel, realtime, ecu, dict(can_settings or {}), log)
