"""The "gcmpc-kernel" controller: the Python GCMPC DAS with its DAQP solves on our C build of
DAQP (``libdaqp_model.so``, :func:`.daqp_c.daqp_model_library`, compiled on first use) and the
per-solve work in one compiled call (the DAQP option ``kernel``, ``c/qp_kernel.c``;
``docs/running.md``). The same controller as "gcmpc" in every other respect: its settings, its
designs, its fallbacks and backup solver. Its commands equal those of "gcmpc" with the DAQP
option ``library`` bit for bit (``tests/test_qp_kernel.py``); against the default "gcmpc"
(DAQP's PyPI wheel) they agree to the solver's tolerance (another build of DAQP, and the row
screening only the C build can do)."""

from __future__ import annotations

from typing import Any

from fmu_build.controller.daqp_c import daqp_model_library
from gcmpc_fmu import das
from gcmpc_fmu.das import GCMPCController

NAME = "gcmpc-kernel"


def kernel_solver_options(given: dict[str, dict[str, Any]] | None = None
                          ) -> dict[str, dict[str, Any]]:
    """The DAS's default solver options, updated by ``given`` ({backend: {option: value}}),
    with DAQP's ``library`` (the C build, compiled on first use) and ``kernel`` set."""
    so = {k: dict(v) for k, v in das._default_solver_options().items()}
    for backend, opts in dict(given or {}).items():
        so.setdefault(backend, {}).update(dict(opts))
    so["daqp"].update(library=str(daqp_model_library()), kernel=True)
    return so


def make_gcmpc_kernel(vehicle: Any = None, box: Any = None, Ts: float | None = None,
                      **config: Any) -> GCMPCController:
    """Factory of "gcmpc-kernel": the keywords of "gcmpc" (:func:`gcmpc_fmu.das.make_gcmpc`);
    ``solver_options`` given are kept, with DAQP's ``library`` and ``kernel`` set here (a
    ``settings=`` object, which carries its own solver options, is refused)."""
    if "settings" in config:
        raise ValueError(f"{NAME}: pass DasSettings fields as keywords, not settings= (the "
                         "controller sets its DAQP options itself)")
    so = kernel_solver_options(config.pop("solver_options", None))
    ctl = das.make_gcmpc(vehicle, box, Ts, solver_options=so, **config)
    ctl.name = NAME
    return ctl


make_gcmpc_kernel.takes_vehicle = True  # type: ignore[attr-defined]  # the registry's flag
