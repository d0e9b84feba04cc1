"""The build table of ``fmu_build``: which FMUs exist and what goes into each.

One row per (model, FMI version, interface): 2 models x FMI 2.0 / 3.0 x co-simulation / Model
Exchange. Adding a model means adding its folder under ``models/`` (``config.h``, ``model.c``,
``variables.toml`` and the files ``python -m fmu_build.describe`` generates from it) and a name to
``MODELS``. Interfaces are ``cs`` (co-simulation: the core's fixed-step RK4 inside each step) and
``me`` (Model Exchange: the importer integrates); a model has ME builds when its
``variables.toml`` has a ``[model_exchange]`` table (its folder then holds ``FMI2ME.xml`` /
``FMI3ME.xml``). Which interface, FMI version and token a build is, is written into the
generated ``variant.h`` among the FMU's sources, so that ``sources/`` rebuilds the same FMU with a
plain compiler and no flags. Nothing else in the build is model specific.

``targets()`` without arguments is the default set (SingleTrack, co-simulation: what the bench
runs by default and what ``build_all()`` / ``ensure_built()`` build when given no models);
``targets(MODELS, INTERFACES)`` is everything (``python -m fmu_build --all`` builds that).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
COMMON_DIR = PACKAGE_DIR / "common"
MODELS_DIR = PACKAGE_DIR / "models"

MODELS: tuple[str, ...] = ("SingleTrack", "TwoTrack")
DEFAULT_MODELS: tuple[str, ...] = ("SingleTrack",)

# the shared model-independent core (common/) compiled into every FMU
CORE_SOURCES: tuple[str, ...] = ("core.c",)
CORE_HEADERS: tuple[str, ...] = ("model.h",)
# model sources (models/<model>/); variables.c is generated from variables.toml
MODEL_SOURCES: tuple[str, ...] = ("model.c", "variables.c")
MODEL_HEADERS: tuple[str, ...] = ("config.h",)
# the header fmu_build writes into each FMU's sources/: interface, FMI version, token
VARIANT_HEADER = "variant.h"


def c_source_names(glue: str, common_sources: list[str] | tuple[str, ...]) -> list[str]:
    """The C files an FMU compiles, in order: the FMI glue, the core, the shared sources the
    model uses (``[model] common_sources``), the model's own."""
    return [glue, *CORE_SOURCES, *common_sources, *MODEL_SOURCES]


@dataclass(frozen=True)
class FmiFlavor:
    """What differs between FMI versions: glue, headers, description, defines."""

    version: str  # "2" or "3"
    glue: str  # file in common/
    fmi_headers: tuple[str, ...]  # from fmpy/c-code
    model_description: str  # file in models/<model>/


FLAVORS: dict[str, FmiFlavor] = {
    "fmi2": FmiFlavor(
        version="2",
        glue="fmi2Functions.c",
        fmi_headers=("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
        model_description="FMI2.xml",
    ),
    "fmi3": FmiFlavor(
        version="3",
        glue="fmi3Functions.c",
        fmi_headers=("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
        model_description="FMI3.xml",
    ),
}

INTERFACES: tuple[str, ...] = ("cs", "me")
DEFAULT_INTERFACES: tuple[str, ...] = ("cs",)
# what an interface changes on top of the FMI flavor: description file name, extra -D flags
ME_DESCRIPTIONS: dict[str, str] = {"fmi2": "FMI2ME.xml", "fmi3": "FMI3ME.xml"}
# value references the core answers itself in Model Exchange (model.h): der(x_i) =
# DER_VR_BASE + i, the states that are no model variable x_i = STATE_VR_BASE + i, and (FMI 3)
# the event indicators z_i = EVENT_VR_BASE + i
DER_VR_BASE = 1000
STATE_VR_BASE = 2000
EVENT_VR_BASE = 3000


@dataclass(frozen=True)
class Target:
    """One FMU to build."""

    model: str
    flavor: FmiFlavor
    interface: str = "cs"
    root: Path | None = None  # folder holding <model>/ (default: fmu_build/models)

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
        return (self.root if self.root is not None else MODELS_DIR) / self.model

    @property
    def model_description(self) -> str:
        """The description file (in the model folder) of this target."""
        if self.interface == "me":
            return ME_DESCRIPTIONS[f"fmi{self.flavor.version}"]
        return self.flavor.model_description

    @property
    def common_sources(self) -> tuple[str, ...]:
        """Shared sources of common/ this model uses (``[model] common_sources``)."""
        spec = tomllib.loads((self.model_dir / "variables.toml").read_text())
        return tuple(spec["model"].get("common_sources", ()))

    def source_files(self) -> list[Path]:
        """C sources to compile, in a fixed order (``c_source_names``)."""
        return [(COMMON_DIR if n not in MODEL_SOURCES else self.model_dir) / n
                for n in c_source_names(self.flavor.glue, self.common_sources)]

    def header_files(self) -> list[Path]:
        common = [COMMON_DIR / f for f in CORE_HEADERS]
        common += [COMMON_DIR / (Path(f).stem + ".h") for f in self.common_sources]
        return common + [self.model_dir / f for f in MODEL_HEADERS]


def targets(
    models: list[str] | tuple[str, ...] | None = None,
    interfaces: list[str] | tuple[str, ...] | None = None,
) -> list[Target]:
    """The build table for ``models`` and ``interfaces`` (defaults: ``DEFAULT_MODELS``,
    ``DEFAULT_INTERFACES``); unknown names raise ValueError. An ME row exists only when the model
    has the ME description of that FMI version."""
    chosen = tuple(DEFAULT_MODELS if models is None else models)
    kinds = tuple(DEFAULT_INTERFACES if interfaces is None else interfaces)
    unknown = [m for m in chosen if m not in MODELS]
    if unknown:
        raise ValueError(f"unknown model(s) {unknown}; known: {list(MODELS)}")
    bad = [i for i in kinds if i not in INTERFACES]
    if bad:
        raise ValueError(f"unknown interface(s) {bad}; known: {list(INTERFACES)}")
    rows = [
        Target(model=m, flavor=FLAVORS[k], interface=i)
        for m in chosen
        for i in kinds
        for k in ("fmi2", "fmi3")
    ]
    return [t for t in rows if t.interface == "cs" or (t.model_dir / t.model_description).is_file()]
