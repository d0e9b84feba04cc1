"""The C controller: the GCMPC DAS as libgcmpc_das and as the co-simulation FMU ``GCMPC_DAS``.

``python -m fmu_build.controller`` (or ``python -m fmu_build --controller``) designs (or loads
from the cache) the schedule of the default controller, exports its online data as C
(:mod:`.export`), fetches DAQP's source distribution (:mod:`.daqp_source`) and builds
``build/fmus/GCMPC_DAS-fmi2.fmu``, ``GCMPC_DAS-fmi3.fmu`` and ``build/libgcmpc_das/``
(:mod:`.build`). See docs/controller_fmu.md.
"""
