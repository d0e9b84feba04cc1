"""The co-simulation plant's per-step C calls (``testbench.plant_cs.FmuPlant`` / ``FmuCalls``),
both step paths (``"c"``: the fused helper ``fmu_build/plant_calls``; ``"ctypes"``: three ctypes
calls), against fmpy's own calls and each other: the same outputs bit for bit over a run with
changing inputs, on the FMI 2 and the FMI 3 SingleTrack FMUs; an FMU error is still a
PlantError, and outputs() reads the FMU again wherever a kept value could be stale."""

from __future__ import annotations

import math
import shutil
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

import fmu_build.plant_calls as plant_calls
from testbench.plant_cs import FmuPlant, PlantError
from testbench.plant_interface import PlantInterface

FMI = ["fmi2", "fmi3"]
PATHS = ["c", "ctypes"]
TS = 0.02  # s, communication step
SCALES = ("Cf_scale", "Cr_scale", "mu_f_scale", "mu_r_scale", "Rmu_f_scale", "Rmu_r_scale")
INTERFACE = Path(__file__).resolve().parents[1] / "testbench" / "interfaces" / "SingleTrack.toml"


def _inputs(rng: np.random.Generator, k: int) -> tuple[float, float, dict[str, float]]:
    """Steering [rad], traction demand [m/s2] and the six tire scales of step ``k``: a sine
    with noise, a demand that jumps, scales that change every 25 steps."""
    steer = 0.06 * math.sin(2 * math.pi * 0.4 * k * TS) + float(rng.normal(0.0, 0.004))
    accel = float(rng.uniform(-2.0, 1.5)) if k % 7 == 0 else 0.3
    scales = {r: (float(rng.uniform(0.6, 1.2)) if k % 25 == 0 else 1.0) for r in SCALES}
    return steer, accel, scales


class Reference:
    """The same FMU through fmpy's ``FMU2Slave`` / ``FMU3Slave`` (``setReal`` / ``setFloat64``,
    ``doStep``, ``getReal`` / ``getFloat64``), addressed by FMU variable name."""

    def __init__(self, path: Path, start: dict[str, float]) -> None:
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="test-plant-calls-"))
        self.fmi2 = md.fmiVersion.startswith("2")
        cls = FMU2Slave if self.fmi2 else FMU3Slave
        self.slave = cls(guid=md.guid, unzipDirectory=self.dir,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
        self.slave.instantiate()
        self.set({**start, **dict.fromkeys(SCALES, 1.0), "delta_cmd": 0.0, "ax_cmd": 0.0})
        if self.fmi2:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
        else:
            self.slave.enterInitializationMode(startTime=0.0)
        self.slave.exitInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        vrs, vals = [self.vr[n] for n in values], list(values.values())
        (self.slave.setReal if self.fmi2 else self.slave.setFloat64)(vrs, vals)

    def get(self, names: list[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return list((self.slave.getReal if self.fmi2 else self.slave.getFloat64)(vrs))

    def step(self, t: float) -> None:
        self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=TS)

    def close(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def _signed_interface() -> PlantInterface:
    """The bundled SingleTrack interface with the steering and two outputs bound with sign -1
    (gain -1: the plant divides / multiplies, the unit-gain roles are stored as they are)."""
    data = tomllib.loads(INTERFACE.read_text())
    data["inputs"]["steering"] = {"name": "delta_cmd", "unit": "rad", "sign": -1}
    data["outputs"]["r"] = {"name": "r", "unit": "rad/s", "sign": -1}
    data["outputs"]["vy"] = {"name": "vy", "unit": "m/s", "sign": -1}
    return PlantInterface.from_dict(data, source="signed SingleTrack")


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("signed", [False, True], ids=["bundled", "signed"])
@pytest.mark.parametrize("fmi", FMI)
def test_plant_steps_equal_fmpy_calls_bit_for_bit(plant_fmus, fmi, signed, path):
    """300 steps of the master's calls (``set_input`` x2, ``set_inputs`` of the six scales,
    ``step``, ``outputs()``) give the floats fmpy's own calls give (== on every output, times
    the binding's gain), and so do the outputs before the first step."""
    seed = 20261224
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    interface = _signed_interface() if signed else None
    plant = FmuPlant(plant_fmus[fmi], interface=interface, step_path=path)
    ref = Reference(plant_fmus[fmi], {"vx0": 20.0})
    try:
        plant.start(0.0, role_parameters={"vx0": 20.0})
        assert plant.step_path == path
        bindings = plant.interface.outputs
        names = [b.name for b in bindings.values()]
        gains = [b.gain for b in bindings.values()]
        sgain = plant.interface.inputs["steering"].gain

        def expected() -> dict[str, float]:
            return {role: v * g if g != 1.0 else v
                    for role, v, g in zip(bindings, ref.get(names), gains, strict=True)}

        got = plant.outputs()
        assert list(got) == list(bindings) and got == expected()
        for k in range(300):
            t = k * TS
            steer, accel, scales = _inputs(rng, k)
            plant.set_input("steering", steer)
            plant.set_input("accel", accel)
            plant.set_inputs(scales)
            plant.step(t, TS)
            ref.set({"delta_cmd": steer / sgain, "ax_cmd": accel, **scales})
            ref.step(t)
            got, want = plant.outputs(), expected()
            assert got == want, (k, got, want)
            assert plant.outputs() == want  # read again: the same
            assert plant.t == t + TS
    finally:
        plant.close()
        ref.close()


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("fmi", FMI)
def test_outputs_follow_an_input_without_a_step(plant_fmus, fmi, path):
    """With the actuator off the road-wheel angle output is the command (direct feedthrough):
    ``outputs()`` before the first step, after a step and after a ``set_input`` / ``set_inputs``
    without a step reads what the FMU says now, never a value kept from the last step."""
    plant = FmuPlant(plant_fmus[fmi], parameters={"actuator_enabled": False}, step_path=path)

    def behind(value: float) -> None:  # the command set on the FMU behind the plant's back
        fmu = plant._fmu
        (fmu.setReal if fmi == "fmi2" else fmu.setFloat64)([plant._in_vr[0]], [value])

    try:
        plant.set_input("steering", 0.02)
        plant.start(0.0, role_parameters={"vx0": 20.0})
        assert plant.outputs()["delta"] == 0.02  # before any step
        behind(0.25)
        assert plant.outputs()["delta"] == 0.25  # read from the FMU
        plant.set_input("steering", 0.123)
        plant.step(0.0, TS)
        assert plant.outputs()["delta"] == 0.123
        behind(0.3)
        plant.set_input("steering", -0.05)  # no step: the FMU gets it at the next SetReal
        assert plant.outputs()["delta"] == 0.3  # read again after a set_input
        plant.step(TS, TS)
        assert plant.outputs()["delta"] == -0.05
        behind(0.4)
        plant.set_inputs({"steering": 0.07})
        assert plant.outputs()["delta"] == 0.4  # and after a set_inputs
        plant.step(2 * TS, TS)
        assert plant.outputs()["delta"] == 0.07
    finally:
        plant.close()


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("fmi", FMI)
def test_an_fmu_error_is_a_plant_error_and_outputs_still_read(plant_fmus, fmi, path):
    """A tire scale the FMU rejects (status Error from SetReal) is a PlantError naming the FMU's
    message; the outputs are read from the FMU afterwards as before (the actuator off: the
    road-wheel angle output is the command)."""
    plant = FmuPlant(plant_fmus[fmi], parameters={"actuator_enabled": False}, step_path=path)
    try:
        plant.start(0.0, role_parameters={"vx0": 20.0})
        plant.step(0.0, TS)
        before = plant.outputs()
        plant.set_inputs({"Cf_scale": 0.0})
        with pytest.raises(PlantError, match=r"(?s)setting inputs failed.*invalid input Cf_scale"):
            plant.step(TS, TS)
        assert plant.outputs() == before  # the FMU kept its state; read from it
        fmu = plant._fmu  # the command set behind the plant's back: outputs() reads the FMU
        (fmu.setReal if fmi == "fmi2" else fmu.setFloat64)([plant._in_vr[0]], [0.2])
        assert plant.outputs()["delta"] == 0.2
    finally:
        plant.close()


def test_plant_calls_bind_no_argtypes_and_the_step_arguments(plant_fmus):
    """The per-step functions take prepared ctypes objects (no ``argtypes``: no conversion per
    call) and doStep's time arguments are the bound doubles (``calls.t``, ``calls.h``)."""
    for fmi in FMI:
        plant = FmuPlant(plant_fmus[fmi], step_path="c")
        try:
            plant.start(0.0, role_parameters={"vx0": 20.0})
            calls = plant.calls
            assert calls is not None
            for f in (calls.set_inputs, calls.get_outputs, calls.do_step, calls.fused):
                assert f.func.argtypes is None
            plant.step(0.0, TS)
            assert (calls.t.value, calls.h.value) == (0.0, TS)
            assert calls.advance(TS, TS) == 0
        finally:
            plant.close()


def test_perf_baseline_loads_a_tree_plant_class(plant_fmus):
    """``testbench.perf.fmu --baseline TREE`` times TREE's ``FmuPlant`` (here this tree's)."""
    from testbench.perf.fmu import baseline_plant, time_plant

    cls = baseline_plant(Path(__file__).resolve().parents[1])
    assert cls.__module__ == "baseline_plant_cs" and cls is not FmuPlant
    assert time_plant(str(plant_fmus["fmi2"]), 5, plant_cls=cls).shape == (5,)


@pytest.mark.parametrize("fmi", FMI)
def test_the_two_step_paths_give_the_same_run(plant_fmus, fmi):
    """The fused helper and the three ctypes calls: the same outputs, bit for bit, over 400
    steps with changing inputs (the same seeded inputs for both)."""
    seed = 1224
    print(f"seed {seed}")
    runs = {}
    for path in PATHS:
        rng = np.random.default_rng(seed)
        plant = FmuPlant(plant_fmus[fmi], step_path=path)
        out = []
        try:
            plant.start(0.0, role_parameters={"vx0": 18.0})
            assert plant.step_path == path
            for k in range(400):
                steer, accel, scales = _inputs(rng, k)
                plant.set_input("steering", steer)
                plant.set_input("accel", accel)
                plant.set_inputs(scales)
                plant.step(k * TS, TS)
                out.append(list(plant.outputs().values()))
        finally:
            plant.close()
        runs[path] = np.array(out)
    assert runs["c"].tobytes() == runs["ctypes"].tobytes()


def test_the_helper_is_compiled_once_and_auto_falls_back_without_a_compiler(
        plant_fmus, tmp_path, monkeypatch):
    """``plant_calls.library`` compiles into its cache once (a second root or process loads the
    file: no compile); with no C compiler, "auto" steps through the three ctypes calls and "c"
    is an error."""
    root = tmp_path / "cache"
    builds = plant_calls.BUILD_COUNT["builds"]
    lib = plant_calls.library(root)
    assert plant_calls.BUILD_COUNT["builds"] == builds + 1
    assert plant_calls.library(root) is lib
    plant_calls._LOADED.pop(str(root))  # as a new process: the cached file, no compile
    plant_calls.library(root)
    assert plant_calls.BUILD_COUNT["builds"] == builds + 1
    assert len(list(root.glob("*/" + plant_calls.LIB_NAME))) == 1

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("GCMPC_PLANT_CALLS_CACHE", str(tmp_path / "empty"))
    plant = FmuPlant(plant_fmus["fmi2"])
    try:
        plant.start(0.0, role_parameters={"vx0": 20.0})
        assert plant.step_path == "ctypes"
        plant.step(0.0, TS)
        assert plant.outputs()["vx"] > 0.0
    finally:
        plant.close()
    with pytest.raises(PlantError, match="C compiler"):
        FmuPlant(plant_fmus["fmi2"], step_path="c").start(0.0)
    with pytest.raises(ValueError, match="step_path"):
        FmuPlant(plant_fmus["fmi2"], step_path="fast")


def test_perf_times_the_step_path_it_names(plant_fmus):
    """``time_plant(..., step_path=P)`` makes its plant with ``step_path=P``."""
    from testbench.perf.fmu import time_plant

    seen: list[str] = []

    class Recording(FmuPlant):
        def step(self, t: float, h: float) -> None:
            seen.append(self.step_path)
            super().step(t, h)

    for path in PATHS:
        time_plant(str(plant_fmus["fmi2"]), 3, plant_cls=Recording, step_path=path)
    assert seen == ["c"] * 3 + ["ctypes"] * 3
