"""Test helpers: one bench run from a scenario, a plant FMU and a controller (name or object),
through the run setup as ``gcmpc-bench run`` builds it; a bundled plant model's sources copied
and patched (a variant FMU for a test)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from fmu_build.table import MODELS_DIR
from testbench import input_recorder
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


def patched_model(root: Path, patches: dict[str, list[tuple[str, str]]],
                  model: str = "SingleTrack") -> Path:
    """``MODELS_DIR / model`` copied to ``root / model`` with each file's ``(old, new)``
    replacements made (each ``old`` must occur exactly once); the copy's folder."""
    folder = root / model
    shutil.copytree(MODELS_DIR / model, folder)
    for name, pairs in patches.items():
        text = (folder / name).read_text()
        for old, new in pairs:
            assert text.count(old) == 1, (name, old)
            text = text.replace(old, new)
        (folder / name).write_text(text)
    return folder


def recorded_inputs(controller: Any, scenario: Scenario, out_dir: Path, plant: Path
                    ) -> list[tuple[float, float, float, float]]:
    """The inputs ``controller`` is stepped with in a run of ``scenario`` (its measured vx, vy,
    r and the driver's road-wheel request per step), for replaying them into other
    controllers; the run must complete."""
    with input_recorder.recorded_inputs(controller) as steps:
        assert run_bench(scenario, out_dir, plant, controller=controller).ok
    return steps


def build_cs_variant(folder: Path, spec: str, out_dir: Path) -> Path:
    """The FMI 2 co-simulation FMU of a patched model copy (:func:`patched_model`) whose
    ``variables.toml`` text is ``spec``: the Model Exchange table dropped (a co-simulation
    variant only), its descriptions generated again, built into ``out_dir``."""
    from fmu_build import describe
    from fmu_build.build import build_target
    from fmu_build.table import FLAVORS, Target

    start, end = spec.index("[model_exchange]"), spec.index("[[variable]]")
    (folder / "variables.toml").write_text(spec[:start] + spec[end:])
    for name in ("FMI2ME.xml", "FMI3ME.xml"):
        (folder / name).unlink()
    model, root = folder.name, folder.parent
    for name, text in describe.generate(model, models_dir=root).items():
        (folder / name).write_text(text)
    return build_target(Target(model, FLAVORS["fmi2"], root=root), out_dir).path

