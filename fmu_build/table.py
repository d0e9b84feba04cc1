"""The build table of ``fmu_build``: which FMUs exist and what goes into each.

One row per (model, FMI version, interface). Adding a model means adding its folder under
``models/`` and a name to ``MODELS``. Interfaces are ``cs`` (co-simulation, the glue's own
fixed-step RK4) and ``me`` (Model Exchange: the same glue compiled with ``-DMODEL_EXCHANGE``, the
importer integrates); a model has an ME build for an FMI version when its folder holds that
version's ME description (``FMI2ME.xml`` / ``FMI3ME.xml``). Nothing else in the build is model
specific.

``targets()`` without arguments is the default set (SingleTrack, co-simulation: what the bench
runs by default and what ``build_all()`` / ``ensure_built()`` build when given no models);
``targets(MODELS, INTERFACES)`` is everything (``python -m fmu_build`` builds that).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
COMMON_DIR = PACKAGE_DIR / "common"
MODELS_DIR = PACKAGE_DIR / "models"

MODELS: tuple[str, ...] = ("SingleTrack", "TwoTrack")
DEFAULT_MODELS: tuple[str, ...] = ("SingleTrack",)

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

INTERFACES: tuple[str, ...] = ("cs", "me")
DEFAULT_INTERFACES: tuple[str, ...] = ("cs",)
# what an interface changes on top of the FMI flavor: description file name, extra -D flags
ME_DESCRIPTIONS: dict[str, str] = {"fmi2": "FMI2ME.xml", "fmi3": "FMI3ME.xml"}
ME_DEFINES: tuple[str, ...] = ("MODEL_EXCHANGE",)
# value references the ME glue answers itself (model.h): der(x_i) = DER_VR_BASE + i and the
# states that are no model variable, x_i = STATE_VR_BASE + i
DER_VR_BASE = 1000
STATE_VR_BASE = 2000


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
    def defines(self) -> tuple[str, ...]:
        """-D flags (without the -D)."""
        return self.flavor.defines + (ME_DEFINES if self.interface == "me" else ())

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
