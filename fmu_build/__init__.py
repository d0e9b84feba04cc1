"""Plant FMUs of gcmpc-fmu: C sources (``models/``, ``common/``) and their build.

``python -m fmu_build`` (or ``gcmpc-fmu-build``) builds, packages and validates the default set
(SingleTrack, FMI 2.0 and 3.0 co-simulation) into ``build/fmus/``; ``--all`` builds all 8 FMUs
(SingleTrack and TwoTrack x FMI 2.0 / 3.0 x co-simulation / Model Exchange);
``ensure_built()`` does the same on demand.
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
