"""Test helper: one bench run from a scenario, a plant FMU and a controller (name or object),
through the run setup as ``gcmpc-bench run`` builds it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from testbench.master import RunResult, run_scenario
from testbench.plant_interface import PlantInterface
from testbench.run_setup import build_setup
from testbench.scenario import Scenario


def run_bench(scenario: Scenario, out_dir: Path, plant: Path, controller: Any = "gcmpc", *,
              seed: int = 0, interface: PlantInterface | None = None, plant_kind: str = "auto",
              controller_settings: dict[str, Any] | None = None, **options: Any) -> RunResult:
    name = controller if isinstance(controller, str) else controller.name
    setup = build_setup(scenario, plant, name, seed=seed, interface=interface,
                        plant_kind=plant_kind, controller_settings=controller_settings)
    return run_scenario(setup, out_dir, controller=None if isinstance(controller, str)
                        else controller, **options)
