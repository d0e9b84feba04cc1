"""What the plant FMUs declare is what they do: every variable has a unit (the Model Exchange
states and their derivatives too), every declared min / max is the range the C code enforces
(the bound itself accepted, the next double outside refused and rolled back)."""

from __future__ import annotations

import math

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

import fmu_build

MODELS = ("SingleTrack", "TwoTrack")
PER_SECOND = {"m": "m/s", "rad": "rad/s", "m/s": "m/s2", "rad/s": "rad/s2"}


@pytest.fixture(scope="module")
def all_fmus():
    return fmu_build.ensure_built(models=list(MODELS), interfaces=["cs", "me"])


@pytest.mark.parametrize("stem", [f"{m}-{k}" for m in MODELS
                                  for k in ("fmi2", "fmi3", "fmi2-me", "fmi3-me")])
def test_every_variable_has_a_unit_and_derivatives_have_the_state_unit_per_second(all_fmus,
                                                                                   stem):
    md = read_model_description(str(all_fmus[stem]))
    reals = [v for v in md.modelVariables if v.type in ("Real", "Float64")]
    assert [v.name for v in reals if not v.unit] == []
    if stem.endswith("-me"):
        assert md.numberOfContinuousStates == 7
        by_name = {v.name: v for v in md.modelVariables}
        assert by_name["delta_state"].unit == "rad"
        for d in md.derivatives:
            state = d.variable.derivative
            assert d.variable.name == f"der({state.name})"
            assert d.variable.unit == PER_SECOND[state.unit], d.variable.name


def _outside(bound: float, direction: float) -> float:
    return math.nextafter(bound, direction)


@pytest.mark.parametrize("model", MODELS)
def test_declared_ranges_are_the_enforced_ones(all_fmus, make_plant, model):
    """Each tunable parameter and input with a declared min / max: the bound is accepted in step
    mode, the next double beyond it refused with an error naming the variable (and rolled back);
    the fixed vx0's min is checked at the exit of initialization."""
    fmu = all_fmus[f"{model}-fmi2"]
    md = read_model_description(str(fmu))
    plant = make_plant(fmu, start={"vx0": 15.0})
    checked = 0
    for v in md.modelVariables:
        if v.type != "Real" or v.causality not in ("input", "parameter") or \
                v.variability == "fixed":
            continue
        assert v.min is not None or v.max is not None or v.name in ("ax_cmd",), v.name
        for bound, away in ((v.min, -math.inf), (v.max, math.inf)):
            if bound is None:
                continue
            start = plant.get(v.name)[0]
            plant.set(**{v.name: float(bound)})  # the bound itself is valid
            assert plant.get(v.name) == [float(bound)]
            with pytest.raises(FMICallException):
                plant.set(**{v.name: _outside(float(bound), away)})
            assert plant.get(v.name) == [float(bound)]  # rolled back
            assert any(f" {v.name} = " in msg for _, msg in plant.messages[-3:]), v.name
            plant.set(**{v.name: start})
            checked += 1
    assert checked >= (20 if model == "SingleTrack" else 35)
    # a fixed parameter: checked when initialization ends
    bad = make_plant(fmu, start={"vx0": _outside(0.0, -math.inf)}, initialize=False)
    with pytest.raises(FMICallException):
        bad.initialize()
    assert any(" vx0 = " in msg for _, msg in bad.messages)
