"""The plant FMUs (SingleTrack and TwoTrack, FMI 2.0 and 3.0, the shared core) on calls that
cannot give a meaningful step: each is an error with a logged message, never OK with a silent
no-op, a hang or a non-finite value.

* A communication step longer than the documented maximum of 1e6 fixed RK4 substeps
  (``MAX_SUBSTEPS`` of ``fmu_build/common/core.c``: 1000 s at the default h_int = 1 ms); before,
  h = 1e19 or 1e300 cast a double beyond LONG_MAX to ``long`` (undefined) and returned OK
  without a step, h = 1e10 would have run 1e13 substeps.
* A step that makes no progress: t + h == t (t = 1e300, h = 0.02).
* Parameters inside their declared ranges whose outputs are not finite (g = 1e308 gives
  Fz = inf): refused at ExitInitializationMode, and by the next doStep when set in Step Mode.
* Model Exchange: SetContinuousStates with NaN / inf is refused and the state kept.

Deterministic (no seeds, no timing).
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Model

from fmu_build import plant_fmus as plant_fmus_of

FMI = ["fmi2", "fmi3"]
MODELS = ["SingleTrack", "TwoTrack"]
MAX_SUBSTEPS = 1_000_000  # core.c: the most fixed RK4 substeps of one communication step


@pytest.fixture(scope="module")
def cs_fmus():
    return {m: plant_fmus_of(m) for m in MODELS}


def _errors(plant) -> list[str]:
    return [m for s, m in plant.messages if s >= 3]


@pytest.mark.parametrize("h", [2000.0, 1e10, 1e19, 1e300], ids=["2e3s", "1e10s", "1e19s", "1e300s"])
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("fmi", FMI)
def test_a_step_beyond_the_substep_limit_is_refused(cs_fmus, make_plant, fmi, model, h):
    plant = make_plant(cs_fmus[model][fmi])
    x0 = plant.get("X", "vx")
    with pytest.raises(FMICallException):
        plant.step(h)
    msg = _errors(plant)[-1]
    assert "substeps" in msg and "1e+06" in msg, plant.messages
    assert plant.get("X", "vx") == x0  # no state change


@pytest.mark.parametrize("fmi", FMI)
def test_the_longest_allowed_step_is_taken(cs_fmus, make_plant, fmi):
    """At h_int = 0.1 s (its largest value) the limit is 1e5 s: a 1000 s step (1e4 substeps) is
    taken and lands on t + h; one beyond 1e6 h_int is refused."""
    plant = make_plant(cs_fmus["SingleTrack"][fmi], start={"h_int": 0.1, "vx0": 0.0})
    plant.step(1000.0)
    assert plant.get("X") == [0.0] and not _errors(plant)
    with pytest.raises(FMICallException):
        plant.step(MAX_SUBSTEPS * 0.1 * (1 + 1e-9))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("fmi", FMI)
def test_a_step_without_progress_is_refused(cs_fmus, make_plant, fmi, model):
    plant = make_plant(cs_fmus[model][fmi])
    plant.t = 1e300  # t + 0.02 == t in double precision
    with pytest.raises(FMICallException):
        plant.step(0.02)
    assert any("t + h == t" in m for m in _errors(plant)), plant.messages


@pytest.mark.parametrize("name", ["g", "m"])
@pytest.mark.parametrize("fmi", FMI)
def test_in_range_parameters_with_non_finite_outputs_are_refused(cs_fmus, make_plant, fmi, name):
    """g = 1e308 (or m = 1e308) is inside (0, inf), but the static normal load m g b / L is
    not finite: refused at ExitInitializationMode by the output's name."""
    for model, out in (("SingleTrack", "Fzf"), ("TwoTrack", "Fz_fl")):
        plant = make_plant(cs_fmus[model][fmi], start={name: 1e308}, initialize=False)
        with pytest.raises(FMICallException):
            plant.initialize()
        assert any(f"output {out} = " in m and "is not finite" in m
                   for m in _errors(plant)), plant.messages


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("fmi", FMI)
def test_a_step_with_non_finite_outputs_is_an_error(cs_fmus, make_plant, fmi, model):
    plant = make_plant(cs_fmus[model][fmi], start={"vx0": 20.0})
    plant.step(0.02)
    plant.set(g=1e308)  # tunable and in range: accepted in Step Mode
    with pytest.raises(FMICallException):
        plant.step(0.02)
    # a non-finite output (SingleTrack: Fzf = inf) or state (TwoTrack: NaN forces) is named
    assert any(("not finite" in m and "output" in m) or "became non-finite" in m
               for m in _errors(plant)), plant.messages


# ---- Model Exchange: SetContinuousStates -----------------------------------------------------


class _ME:
    def __init__(self, path) -> None:
        md = read_model_description(str(path))
        self.v3 = md.fmiVersion.startswith("3")
        self.nx = md.numberOfContinuousStates
        self.messages: list[tuple[int, str]] = []
        self._dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="plant-me-"))
        kw = dict(guid=md.guid, unzipDirectory=self._dir,
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
        if self.v3:
            self.f = FMU3Model(**kw)
            self.f.instantiate(logMessage=lambda env, st, cat, msg: self.messages.append(
                (st, msg.decode())))
            self.f.enterInitializationMode(startTime=0.0)
            self.f.exitInitializationMode()
            self.f.enterContinuousTimeMode()
        else:
            self.f = FMU2Model(**kw)
            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(
                lambda env, name, st, cat, msg: self.messages.append((st, msg.decode())))
            self.f.instantiate(callbacks=self._cb)
            self.f.setupExperiment(startTime=0.0)
            self.f.enterInitializationMode()
            self.f.exitInitializationMode()
            self.f.newDiscreteStates()
            self.f.enterContinuousTimeMode()

    def states(self) -> list[float]:
        x = (ctypes.c_double * self.nx)()
        self.f.getContinuousStates(x, self.nx)
        return list(x)

    def set_states(self, xs: list[float]) -> None:
        self.f.setContinuousStates((ctypes.c_double * self.nx)(*xs), self.nx)

    def derivatives(self) -> list[float]:
        dx = (ctypes.c_double * self.nx)()
        if self.v3:
            self.f.getContinuousStateDerivatives(dx, self.nx)
        else:
            self.f.getDerivatives(dx, self.nx)
        return list(dx)

    def close(self) -> None:
        try:
            self.f.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("fmi", FMI)
def test_me_set_continuous_states_refuses_non_finite(fmi, model, bad):
    me = _ME(plant_fmus_of(model, interface="me")[fmi])
    try:
        x0 = me.states()
        good = [v + 0.5 for v in x0]
        me.set_states(good)
        assert me.states() == good
        for i in (0, 3):  # X and vx
            xs = list(good)
            xs[i] = bad
            with pytest.raises(FMICallException):
                me.set_states(xs)
            assert any(f"state {i}" in m and "not finite" in m
                       for s, m in me.messages if s >= 3), me.messages
            assert me.states() == good  # refused: the state kept
        assert all(math.isfinite(d) for d in me.derivatives())
    finally:
        me.close()
