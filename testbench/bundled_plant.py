"""The bundled plant FMUs (``fmu_build``), found or built on demand: the default plant of
``gcmpc-bench run``, of campaigns and of the benchmarks."""

from __future__ import annotations

from pathlib import Path


def default_plant(model: str = "SingleTrack", fmi: str = "2") -> Path:
    """The bundled co-simulation FMU of ``model`` for FMI ``fmi`` ("2" | "3"), built by
    ``fmu_build`` if missing or stale."""
    import fmu_build

    built = fmu_build.plant_fmus(model)
    try:
        return Path(built[f"fmi{fmi}"])
    except KeyError:
        raise FileNotFoundError(f"fmu_build did not produce a {model} FMI {fmi} FMU: {built}"
                                ) from None
