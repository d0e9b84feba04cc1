"""Plant FMUs of gcmpc-fmu: C sources (``models/``, ``common/``) and their build.

``python -m fmu_build`` (or ``gcmpc-fmu-build``) builds, packages and validates the FMI 2.0 and
FMI 3.0 co-simulation FMUs into ``build/fmus/``; ``ensure_built()`` does the same on demand.
"""

from fmu_build.build import (
    DEFAULT_OUT_DIR,
    BuildResult,
    FmuBuildError,
    build_all,
    build_target,
    ensure_built,
    plant_fmus,
)
from fmu_build.table import MODELS, targets

__all__ = [
    "DEFAULT_OUT_DIR",
    "MODELS",
    "BuildResult",
    "FmuBuildError",
    "build_all",
    "build_target",
    "ensure_built",
    "plant_fmus",
    "targets",
]
