"""The build table of ``fmu_build``: which FMUs exist and what goes into each.

One row per (model, FMI version, interface). Adding a model (e.g. a two-track vehicle) means adding
its folder under ``models/`` and a name to ``MODELS``; adding Model Exchange means adding an
interface to ``INTERFACES`` and its glue file. Nothing else in the build is model specific.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
COMMON_DIR = PACKAGE_DIR / "common"
MODELS_DIR = PACKAGE_DIR / "models"

MODELS: tuple[str, ...] = ("SingleTrack",)

# shared model-independent sources (common/) compiled into every FMU
COMMON_SOURCES: tuple[str, ...] = ("cosimulation.c",)
COMMON_HEADERS: tuple[str, ...] = ("model.h",)
# model sources (models/<model>/)
MODEL_SOURCES: tuple[str, ...] = ("model.c",)
MODEL_HEADERS: tuple[str, ...] = ("config.h",)


@dataclass(frozen=True)
class FmiFlavor:
    """What differs between FMI versions: glue, headers, description, defines."""

    version: str  # "2" or "3"
    glue: str  # file in common/
    fmi_headers: tuple[str, ...]  # from fmpy/c-code
    model_description: str  # file in models/<model>/
    extra_source_files: tuple[str, ...]  # files in models/<model>/ copied to sources/
    defines: tuple[str, ...]  # -D flags (without the -D)


FLAVORS: dict[str, FmiFlavor] = {
    "fmi2": FmiFlavor(
        version="2",
        glue="fmi2Functions.c",
        fmi_headers=("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
        model_description="FMI2.xml",
        extra_source_files=(),
        defines=(),
    ),
    "fmi3": FmiFlavor(
        version="3",
        glue="fmi3Functions.c",
        fmi_headers=("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
        model_description="FMI3.xml",
        extra_source_files=("buildDescription.xml",),
        # shared library: export the plain fmi3 names
        defines=("FMI3_FUNCTION_PREFIX=",),
    ),
}

INTERFACES: tuple[str, ...] = ("cs",)  # Model Exchange ("me") later


@dataclass(frozen=True)
class Target:
    """One FMU to build."""

    model: str
    flavor: FmiFlavor
    interface: str = "cs"

    @property
    def key(self) -> str:
        """``fmi2`` / ``fmi3`` (with a suffix for interfaces other than co-simulation)."""
        base = f"fmi{self.flavor.version}"
        return base if self.interface == "cs" else f"{base}-{self.interface}"

    @property
    def filename(self) -> str:
        return f"{self.model}-{self.key}.fmu"

    @property
    def model_dir(self) -> Path:
        return MODELS_DIR / self.model

    def source_files(self) -> list[Path]:
        """C sources to compile, in a fixed order."""
        return (
            [COMMON_DIR / self.flavor.glue]
            + [COMMON_DIR / f for f in COMMON_SOURCES]
            + [self.model_dir / f for f in MODEL_SOURCES]
        )

    def header_files(self) -> list[Path]:
        common = [COMMON_DIR / f for f in COMMON_HEADERS]
        return common + [self.model_dir / f for f in MODEL_HEADERS]


def targets(models: list[str] | tuple[str, ...] | None = None) -> list[Target]:
    """The build table for ``models`` (all when None); unknown names raise ValueError."""
    chosen = tuple(MODELS if models is None else models)
    unknown = [m for m in chosen if m not in MODELS]
    if unknown:
        raise ValueError(f"unknown model(s) {unknown}; known: {list(MODELS)}")
    return [
        Target(model=m, flavor=FLAVORS[k], interface=i)
        for m in chosen
        for k in ("fmi2", "fmi3")
        for i in INTERFACES
    ]
