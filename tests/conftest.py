"""Shared fixtures of the test suite.

``plant_fmus``: the SingleTrack co-simulation FMUs ``{"fmi2": Path, "fmi3": Path}``, built by
``fmu_build`` once per session when missing or stale (a no-op after ``python -m fmu_build``).
``twotrack_fmus``: the TwoTrack co-simulation FMUs, same shape. ``me_fmus``: the FMI 2.0 Model
Exchange builds ``{"SingleTrack": Path, "TwoTrack": Path}`` (the FMI 3.0 ones:
``fmu_build.plant_fmus(model, interface="me")["fmi3"]``).
``slalom_steps``: the inputs (vx, vy, r, road-wheel request) of a bench run of the slalom with
the Python controller the C export mirrors (``make_controller("gcmpc", deadline=None,
**C_SETTINGS)``), for replaying them into other controllers.
``make_plant``: a factory of initialized FMU2Slave / FMU3Slave runners (``PlantRunner``) that are
freed at the end of the test.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

import fmu_build


@pytest.fixture(scope="session")
def plant_fmus() -> dict[str, Path]:
    """Paths of the SingleTrack FMUs, ``{"fmi2": Path, "fmi3": Path}``."""
    return fmu_build.plant_fmus("SingleTrack")


@pytest.fixture(scope="session")
def slalom_steps(plant_fmus, tmp_path_factory) -> list[tuple[float, float, float, float]]:
    """The slalom's step inputs under the C export's Python twin (recorded once a session)."""
    from _bench_helpers import recorded_inputs

    from fmu_build.controller.export import C_SETTINGS
    from gcmpc_fmu.controllers import make_controller
    from gcmpc_fmu.threads import single_blas_thread
    from testbench.scenario import load_scenario

    with single_blas_thread():
        return recorded_inputs(make_controller("gcmpc", deadline=None, **C_SETTINGS),
                               load_scenario("slalom"), tmp_path_factory.mktemp("slalom"),
                               plant_fmus["fmi2"])


@pytest.fixture(scope="session")
def twotrack_fmus() -> dict[str, Path]:
    """Paths of the TwoTrack co-simulation FMUs, ``{"fmi2": Path, "fmi3": Path}``."""
    return fmu_build.plant_fmus("TwoTrack")


@pytest.fixture(scope="session")
def me_fmus() -> dict[str, Path]:
    """Paths of the FMI 2.0 Model Exchange FMUs, ``{"SingleTrack": Path, "TwoTrack": Path}``."""
    return {m: fmu_build.plant_fmus(m, interface="me")["fmi2"] for m in ("SingleTrack", "TwoTrack")}


class PlantRunner:
    """One initialized co-simulation instance of a plant FMU, addressed by variable name.

    ``start`` values (Real/Float64 and Boolean, by name) are applied before initialization;
    ``messages`` collects (status, message) of every log call of the FMU.
    """

    def __init__(self, fmu: Path, start: dict[str, float | bool] | None = None,
                 initialize: bool = True) -> None:
        self.md = read_model_description(str(fmu))
        self.version = self.md.fmiVersion
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self._dir = extract(str(fmu), unzipdir=tempfile.mkdtemp(prefix="plant-"))
        kwargs: dict[str, Any] = dict(guid=self.md.guid, unzipDirectory=self._dir,
                                      modelIdentifier=self.md.coSimulation.modelIdentifier,
                                      instanceName="plant")
        if self.version.startswith("2"):
            self.slave: Any = FMU2Slave(**kwargs)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log2)
            self.slave.instantiate(callbacks=self._callbacks)
        else:
            self.slave = FMU3Slave(**kwargs)
            self.slave.instantiate(logMessage=self._log3)
        self.t = 0.0
        if start:
            self.set(**start)
        if initialize:
            self.initialize()

    def _log2(self, env: Any, name: bytes, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    def _log3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    def initialize(self) -> None:
        if self.version.startswith("2"):
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
        else:
            self.slave.enterInitializationMode(startTime=0.0)
        self.slave.exitInitializationMode()

    def set(self, **values: float | bool) -> None:
        """Set variables by name (Real/Float64 in one call, Booleans in another)."""
        reals = {k: v for k, v in values.items() if self.types[k] != "Boolean"}
        bools = {k: v for k, v in values.items() if self.types[k] == "Boolean"}
        if reals:
            vrs, vals = [self.vr[k] for k in reals], [float(v) for v in reals.values()]
            if self.version.startswith("2"):
                self.slave.setReal(vrs, vals)
            else:
                self.slave.setFloat64(vrs, vals)
        if bools:
            self.slave.setBoolean([self.vr[k] for k in bools], [bool(v) for v in bools.values()])

    def get(self, *names: str) -> list[float]:
        vrs = [self.vr[n] for n in names]
        if self.version.startswith("2"):
            return self.slave.getReal(vrs)
        return self.slave.getFloat64(vrs)

    def step(self, h: float) -> None:
        self.slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self) -> None:
        with contextlib.suppress(Exception):  # an instance in an error state is still freed
            self.slave.terminate()
        self.slave.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)


@pytest.fixture
def make_plant() -> Iterator[Callable[..., PlantRunner]]:
    """Factory ``make_plant(fmu_path, start=None, initialize=True) -> PlantRunner``."""
    made: list[PlantRunner] = []

    def factory(fmu: Path, start: dict[str, float | bool] | None = None,
                initialize: bool = True) -> PlantRunner:
        runner = PlantRunner(fmu, start=start, initialize=initialize)
        made.append(runner)
        return runner

    yield factory
    for runner in made:
        runner.close()
