"""The GCMPC_DAS FMUs (FMI 2 and FMI 3) and libgcmpc_das on bad calls and bad input.

* The deadline: a ``deadline`` / ``deadline_clock`` set before ExitInitializationMode (in
  Instantiated or in Initialization Mode, the latter what ``fmu_controller.py`` does for FMI 3)
  is the one the steps run with; a spent budget (1 ns) gives reason "deadline" on every
  optimizing step. Reset returns both to their start values.
* The call sequence: ExitInitializationMode without EnterInitializationMode, a second
  EnterInitializationMode, DoStep before initialization, after Terminate or at t = NaN are
  errors with a logged message (the FMI 2.0 / 3.0 state machines), and Reset recovers.
* Raw outputs: on a rejected step (bad measurement) and a pass-through step (low speed), every
  Real output the FMU itself reports (read through fmpy, not through ``fmu_controller.py``,
  which replaces the undefined ones by NaN on purpose) is finite; Fyf_des, the bounds and
  cost_bound are 0 there (``fmu_core.c``).
* The rack: the first step after new / reset with a rejected measurement (nothing to hold) and a
  driver request of +-1.0 rad, and a pass-through step with the same request, command at most
  the rack limit (``steering_limits.ANGLE_MAX``), in the library and in both FMUs, equal to the
  Python controller's command.

Deterministic: no seeds, no timing (the 1 ns budget is spent before any solve on any machine).
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

from fmu_build.controller.build import build_controller
from fmu_build.controller.clib import CController
from fmu_build.controller.export import C_SETTINGS
from gcmpc_fmu import das, steering_limits
from gcmpc_fmu import status as vocabulary
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.fmu_controller import FmuController
from gcmpc_fmu.threads import single_blas_thread

TOL_RAD = 5e-9  # rad: as tests/test_controller_fmu.py (DAQP's tolerance in the angle)
VR_IN = [1, 2, 3, 4]  # vx [m/s], vy [m/s], r [rad/s], delta_driver [rad]
VR_REAL_OUT = {"delta": 10, "Fyf_des": 11, "slack": 14, "r_max": 15, "alpha_r_max": 16,
               "Fyf_max": 17, "cost_bound": 18, "solve_time": 19}
VR_STATUS, VR_REASON, VR_DEADLINE, VR_CLOCK = 12, 13, 30, 31
GOOD = (20.0, 0.1, 0.05, 0.02)


@pytest.fixture(scope="module")
def cbuild():
    with single_blas_thread():
        return build_controller()


class Raw:
    """One GCMPC_DAS instance through fmpy's raw slave classes; ``messages`` collects the
    (status, message) pairs the FMU logs; every call returns "ok" or "error"."""

    def __init__(self, fmu: Path) -> None:
        self.md = read_model_description(str(fmu))
        self.v3 = self.md.fmiVersion.startswith("3")
        self.start = {x.name: x.start for x in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self._dir = extract(str(fmu), unzipdir=tempfile.mkdtemp(prefix="gcmpc-raw-"))
        kw = dict(guid=self.md.guid, unzipDirectory=self._dir, modelIdentifier="GCMPC_DAS",
                  instanceName="raw")
        if self.v3:
            self.f: Any = FMU3Slave(**kw)
            self.f.instantiate(logMessage=self._log3)
        else:
            self.f = FMU2Slave(**kw)
            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            self.f.instantiate(callbacks=self._cb)
        self.t = 0.0

    def _log2(self, env, name, status, category, message) -> None:
        self.messages.append((status, message.decode()))

    def _log3(self, env, status, category, message) -> None:
        self.messages.append((status, message.decode()))

    @staticmethod
    def _call(fn, *args, **kw) -> str:
        try:
            fn(*args, **kw)
        except FMICallException:
            return "error"
        return "ok"

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s >= 3]

    def enter(self) -> str:
        if self.v3:
            return self._call(self.f.enterInitializationMode, startTime=0.0)
        return self._call(self.f.enterInitializationMode)

    def exit(self) -> str:
        return self._call(self.f.exitInitializationMode)

    def init(self) -> None:
        if not self.v3:
            assert self._call(self.f.setupExperiment, startTime=0.0) == "ok"
        assert self.enter() == "ok" and self.exit() == "ok"
        self.t = 0.0

    def set_deadline(self, seconds: float, clock: int) -> None:
        if self.v3:
            self.f.setFloat64([VR_DEADLINE], [seconds])
            self.f.setInt32([VR_CLOCK], [clock])
        else:
            self.f.setReal([VR_DEADLINE], [seconds])
            self.f.setInteger([VR_CLOCK], [clock])

    def reals(self, vrs: list[int]) -> list[float]:
        return list(self.f.getFloat64(vrs) if self.v3 else self.f.getReal(vrs))

    def ints(self, vrs: list[int]) -> list[int]:
        return list(self.f.getInt32(vrs) if self.v3 else self.f.getInteger(vrs))

    def do_step(self, t: float, h: float) -> str:
        return self._call(self.f.doStep, currentCommunicationPoint=t, communicationStepSize=h)

    def step(self, u: tuple[float, float, float, float], h: float) -> dict[str, float]:
        """Inputs at t, doStep(t, h) (must succeed), the raw outputs."""
        if self.v3:
            self.f.setFloat64(VR_IN, list(u))
        else:
            self.f.setReal(VR_IN, list(u))
        assert self.do_step(self.t, h) == "ok", self.messages
        self.t += h
        out = dict(zip(VR_REAL_OUT, self.reals(list(VR_REAL_OUT.values())), strict=True))
        out["status"], out["reason"] = self.ints([VR_STATUS, VR_REASON])
        return out

    def close(self) -> None:
        try:
            self.f.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


@pytest.fixture
def raw(cbuild):
    made: list[Raw] = []

    def factory(v: str) -> Raw:
        r = Raw(cbuild.fmus[v])
        made.append(r)
        return r

    yield factory
    for r in made:
        r.close()


def _reason(code: int) -> str:
    return das.REASONS[code - 1] if code > 0 else ""


# ---- the deadline ------------------------------------------------------------------------------


@pytest.mark.parametrize("clock", ["cpu", "wall"])
@pytest.mark.parametrize("v", ["2", "3"])
def test_fmu_controller_deadline_is_applied(cbuild, v, clock):
    """The project's own master (FMI 3: set in Initialization Mode): a 1 ns budget gives reason
    "deadline" on every step, as the library does (test_controller_fmu.py)."""
    f = FmuController(cbuild.fmus[v], deadline=1e-9, deadline_clock=clock)
    try:
        reasons = [f.step(VehicleMeasurement(t=0.0, vx=20.0, vy=0.1, r=0.05), 0.02).reason
                   for _ in range(30)]
    finally:
        f.close()
    assert reasons == [das.DEADLINE] * 30, reasons


@pytest.mark.parametrize("when", ["instantiated", "initialization"])
@pytest.mark.parametrize("v", ["2", "3"])
def test_deadline_set_before_exit_of_initialization_is_applied(raw, v, when):
    r = raw(v)
    if not r.v3:
        r.f.setupExperiment(startTime=0.0)
    if when == "instantiated":
        r.set_deadline(1e-9, 1)
    assert r.enter() == "ok"
    if when == "initialization":
        r.set_deadline(1e-9, 1)
    assert r.exit() == "ok"
    assert r.reals([VR_DEADLINE]) == [1e-9] and r.ints([VR_CLOCK]) == [1]
    for _ in range(20):
        o = r.step(GOOD, 0.02)
        assert _reason(o["reason"]) == das.DEADLINE, o
        assert math.isfinite(o["delta"]) and abs(o["delta"]) <= steering_limits.ANGLE_MAX
    # not settable once initialized (a fixed parameter)
    with pytest.raises(FMICallException):
        r.set_deadline(0.0, 0)


@pytest.mark.parametrize("v", ["2", "3"])
def test_reset_returns_the_deadline_to_its_start_value(raw, v):
    r = raw(v)
    start_dl, start_clock = float(r.start["deadline"]), int(r.start["deadline_clock"])
    assert r.reals([VR_DEADLINE]) == [start_dl] and r.ints([VR_CLOCK]) == [start_clock]
    r.set_deadline(1e-9, 1)
    r.init()
    assert _reason(r.step(GOOD, 0.02)["reason"]) == das.DEADLINE
    assert r._call(r.f.reset) == "ok"
    assert r.reals([VR_DEADLINE]) == [start_dl] and r.ints([VR_CLOCK]) == [start_clock]
    # a budget set again after the reset is applied (the same 1 ns: deadline)
    r.set_deadline(1e-9, 0)
    r.init()
    assert _reason(r.step(GOOD, 0.02)["reason"]) == das.DEADLINE


# ---- the call sequence ---------------------------------------------------------------------------


@pytest.mark.parametrize("v", ["2", "3"])
def test_illegal_call_sequences_are_errors_with_a_message(raw, v):
    Ts = 0.02
    r = raw(v)
    # DoStep in Instantiated, ExitInitializationMode without EnterInitializationMode
    assert r.do_step(0.0, Ts) == "error"
    assert r.exit() == "error"
    assert any("ExitInitializationMode" in m for m in r.errors()), r.messages
    # the deadline set before that rejected exit is still applied by the real one
    r.set_deadline(1e-9, 0)
    assert r.enter() == "ok"
    n = len(r.errors())
    assert r.enter() == "error"  # twice
    assert len(r.errors()) > n and "EnterInitializationMode" in r.errors()[-1]
    assert r.exit() == "ok"
    assert _reason(r.step(GOOD, Ts)["reason"]) == das.DEADLINE
    # DoStep at t = NaN / inf: refused, the FMU's time unchanged
    for bad in (math.nan, math.inf):
        n = len(r.errors())
        assert r.do_step(bad, Ts) == "error"
        assert len(r.errors()) > n and "DoStep" in r.errors()[-1], r.messages
    if r.v3:  # the independent variable (value reference 0): still the time after one step
        assert r.reals([0]) == [Ts]
    assert _reason(r.step(GOOD, Ts)["reason"]) == das.DEADLINE  # and it keeps stepping
    # Terminate, then DoStep: refused
    assert r._call(r.f.terminate) == "ok"
    n = len(r.errors())
    assert r.do_step(r.t, Ts) == "error"
    assert len(r.errors()) > n and "DoStep" in r.errors()[-1]
    # Reset recovers: a new initialization steps again
    assert r._call(r.f.reset) == "ok"
    r.init()
    assert math.isfinite(r.step(GOOD, Ts)["delta"])


@pytest.mark.parametrize("v", ["2", "3"])
def test_the_glue_compiles_without_warnings(cbuild, v, tmp_path):
    """The FMU's own sources (fmu_core.c and the FMI glue) with the build's flags and -Werror:
    no warning (e.g. a static function named like a C library builtin, ``log2``)."""
    import subprocess
    import zipfile

    from fmu_build.controller.build import CFLAGS, FMU_SOURCES
    from fmu_build.controller.build import compiler as cc

    zipfile.ZipFile(cbuild.fmus[v]).extractall(tmp_path)
    src = tmp_path / "sources"
    for name in FMU_SOURCES[v]:
        run = subprocess.run([cc(), *CFLAGS, "-Werror", f"-I{src}", "-c", str(src / name), "-o",
                              str(tmp_path / f"{name}.o")], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr


# ---- raw outputs on rejected and pass-through steps ----------------------------------------------


@pytest.mark.parametrize("v", ["2", "3"])
def test_raw_outputs_are_finite_on_rejected_and_pass_through_steps(raw, v):
    r = raw(v)
    r.set_deadline(0.0, 0)
    r.init()
    seq = [(math.nan, 0.0, 0.0, 0.02)]  # the first step: rejected, nothing before it
    for i in range(4):
        for b in (math.nan, math.inf, -math.inf):
            x = list(GOOD)
            x[i] = b
            seq += [GOOD, tuple(x)]
    seq += [GOOD, (2.0, 0.0, 0.0, 0.3), (2.0, 0.0, 0.0, 1.0), GOOD]
    low = vocabulary.code_of(das.LOW_SPEED)
    n_rejected = n_low = 0
    for u in seq:
        o = r.step(u, 0.02)
        assert all(math.isfinite(o[k]) for k in VR_REAL_OUT), (u, o)
        if _reason(o["reason"]) == das.INVALID or o["status"] == low:
            n_rejected += _reason(o["reason"]) == das.INVALID
            n_low += o["status"] == low
            for k in ("Fyf_des", "r_max", "alpha_r_max", "Fyf_max", "cost_bound"):
                assert o[k] == 0.0, (u, k, o)
    assert n_rejected == 13 and n_low == 2


# ---- the rack limit on the first rejected step and on pass-through -------------------------------


def _py_twin():
    return make_controller("gcmpc", deadline=None, **C_SETTINGS)


@pytest.mark.parametrize("dd", [1.0, -1.0])
@pytest.mark.parametrize("case", ["rejected", "pass-through"])
def test_first_step_and_pass_through_stay_inside_the_rack(cbuild, raw, case, dd):
    """The first step after new and after reset (no previous command to hold) with vx = NaN
    (rejected) or vx = 2 m/s (pass-through) and a driver request of dd = +-1.0 rad (beyond the
    rack): |delta| <= ANGLE_MAX, in the library, both FMUs and Python alike."""
    amax = steering_limits.ANGLE_MAX
    u = (math.nan if case == "rejected" else 2.0, 0.0, 0.0, dd)
    c = CController(cbuild.shared_lib)
    c.set_deadline(None)
    py = _py_twin()
    fmus = {v: raw(v) for v in ("2", "3")}
    for f in fmus.values():
        f.set_deadline(0.0, 0)
        f.init()
    try:
        for after_reset in (False, True):
            if after_reset:  # a few good steps, then the reset forgets them
                for _ in range(5):
                    c.step(*GOOD)
                    py.step(VehicleMeasurement(t=0.0, vx=GOOD[0], vy=GOOD[1], r=GOOD[2]),
                            GOOD[3])
                    for f in fmus.values():
                        f.step(GOOD, 0.02)
                c.reset()
                py.reset()
                for f in fmus.values():
                    assert f._call(f.f.terminate) == "ok" and f._call(f.f.reset) == "ok"
                    f.set_deadline(0.0, 0)
                    f.init()
            q = py.step(VehicleMeasurement(t=0.0, vx=u[0], vy=u[1], r=u[2]), u[3])
            o = c.step(*u)
            if case == "rejected":
                assert _reason(o.reason) == das.INVALID and q.reason == das.INVALID
            else:
                assert q.status == das.LOW_SPEED == vocabulary.name_of(o.status)
            assert abs(o.delta) <= amax, (after_reset, o.delta)
            assert abs(o.delta - q.delta) <= TOL_RAD, (after_reset, o.delta, q.delta)
            for v, f in fmus.items():
                d = f.step(u, 0.02)["delta"]
                assert abs(d) <= amax and abs(d - o.delta) <= TOL_RAD, (v, after_reset, d)
    finally:
        c.close()


# ---- the communication point, the Set rules, EnterStepMode ---------------------------------------


def _setup(r: Raw, start: float) -> None:
    """SetupExperiment (FMI 2) / EnterInitializationMode (FMI 3) at ``start`` [s], then Exit."""
    if r.v3:
        assert r._call(r.f.enterInitializationMode, startTime=start) == "ok"
    else:
        assert r._call(r.f.setupExperiment, startTime=start) == "ok"
        assert r.enter() == "ok"
    assert r.exit() == "ok"
    r.t = start


@pytest.mark.parametrize("start", [0.0, 1.5])
@pytest.mark.parametrize("v", ["2", "3"])
def test_do_step_away_from_the_fmus_time_is_an_error_naming_both(raw, v, start):
    """DoStep(t, Ts) must start at the FMU's time (the start time, then t + Ts of the last step):
    a repeated or skipped step, or a first step away from the start time, is refused with a
    message naming both times; the FMU's time is unchanged and the right t steps on. Rounding
    (1e-15 s) is not a mismatch."""
    Ts = 0.02
    r = raw(v)
    r.set_deadline(0.0, 0)
    _setup(r, start)
    if start != 0.0:
        assert r.do_step(0.0, Ts) == "error"
        assert "currentCommunicationPoint = 0 s" in r.errors()[-1], r.messages
        assert "1.5 s" in r.errors()[-1], r.messages
    r.step(GOOD, Ts)  # at the start time
    now = r.t
    for bad in (now - Ts, now + Ts, now + Ts / 2):  # repeated, skipped, half a period off
        n = len(r.errors())
        assert r.do_step(bad, Ts) == "error"
        assert len(r.errors()) == n + 1, r.messages
        msg = r.errors()[-1]
        assert "DoStep" in msg and "skipped or repeated" in msg, msg
        got = [float(x) for x in re.findall(r"(-?[0-9.e+-]+) s\b", msg)]
        assert got[:2] == pytest.approx([bad, now], rel=1e-15, abs=1e-15), msg  # 16 digits
    if r.v3:
        assert r.reals([0]) == [now]
    r.t = now + 1e-15  # an importer's own rounding: accepted
    assert math.isfinite(r.step(GOOD, Ts)["delta"])
    assert math.isfinite(r.step(GOOD, Ts)["delta"])


def _set(r: Raw, kind: str, vr: int, value: float) -> str:
    if kind == "real":
        fn = r.f.setFloat64 if r.v3 else r.f.setReal
    else:
        fn = r.f.setInt32 if r.v3 else r.f.setInteger
    return r._call(fn, [vr], [float(value) if kind == "real" else int(value)])


def _set_error(r: Raw, kind: str, vr: int, value: float, *words: str) -> None:
    n = len(r.errors())
    assert _set(r, kind, vr, value) == "error", (kind, vr)
    assert len(r.errors()) == n + 1, r.messages
    msg = r.errors()[-1]
    assert ("fmi3Set" if r.v3 else "fmi2Set") in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("v", ["2", "3"])
def test_set_follows_the_fmi_rules_of_each_state(raw, v):
    """Inputs: settable in Instantiated, Initialization Mode and Step Mode; the fixed parameters
    (deadline, deadline_clock): in Instantiated and Initialization Mode only (no tunable
    parameter); outputs, the constant Ts and (FMI 3) the independent time: never; nothing in
    Terminated. Each refusal is an error whose message names the call, the variable and the
    state; a value out of a parameter's range, a value reference of another type, likewise."""
    r = raw(v)
    never = [("real", 10, "delta", "an output"), ("real", 19, "solve_time", "an output"),
             ("int", 12, "status", "an output"), ("real", 32, "Ts", "a constant")]
    if r.v3:
        never.append(("real", 0, "time", "the independent variable"))

    def legal_in_setup() -> None:
        for vr in VR_IN:
            assert _set(r, "real", vr, 0.5) == "ok"
        assert _set(r, "real", VR_DEADLINE, 0.0) == "ok"
        assert _set(r, "int", VR_CLOCK, 0) == "ok"

    def never_settable(out_of_range: bool = True) -> None:
        for kind, vr, name, what in never:
            _set_error(r, kind, vr, 1.0, name, what, "not settable")
        _set_error(r, "real", VR_CLOCK, 1.0, "value reference 31", "of this type")
        _set_error(r, "int", VR_DEADLINE, 0, "value reference 30", "of this type")
        if out_of_range:
            _set_error(r, "real", VR_DEADLINE, 2.0, "deadline = 2 s", "[0, 1)")
            _set_error(r, "int", VR_CLOCK, 2, "deadline_clock = 2")

    legal_in_setup()  # Instantiated
    never_settable()
    if not r.v3:
        assert r._call(r.f.setupExperiment, startTime=0.0) == "ok"
    assert r.enter() == "ok"
    legal_in_setup()  # Initialization Mode
    never_settable()
    assert r.exit() == "ok"
    for vr in VR_IN:  # Step Mode: the inputs only
        assert _set(r, "real", vr, 0.5) == "ok"
    _set_error(r, "real", VR_DEADLINE, 0.0, "deadline", "fixed", "Step Mode")
    _set_error(r, "int", VR_CLOCK, 0, "deadline_clock", "fixed", "Step Mode")
    never_settable(out_of_range=False)
    assert math.isfinite(r.step(GOOD, 0.02)["delta"])
    assert r._call(r.f.terminate) == "ok"
    for vr in VR_IN:  # Terminated: nothing
        _set_error(r, "real", vr, 0.5, "an input", "Terminated")
    _set_error(r, "real", VR_DEADLINE, 0.0, "deadline", "Terminated")
    assert r._call(r.f.reset) == "ok"  # and Reset makes all of it settable again
    legal_in_setup()


def test_fmi3_enter_step_mode_is_an_error_in_every_state(raw):
    """The FMU has no Event Mode (hasEventMode = false), so Step Mode is entered by
    ExitInitializationMode and fmi3EnterStepMode (the way out of Event Mode) is illegal in every
    state: an error with a message naming the state, the state unchanged."""
    r = raw("3")

    def refused(state: str) -> None:
        n = len(r.errors())
        assert r._call(r.f.enterStepMode) == "error"
        assert len(r.errors()) == n + 1, r.messages
        assert "fmi3EnterStepMode" in r.errors()[-1] and state in r.errors()[-1], r.messages

    refused("Instantiated")
    assert r.enter() == "ok"
    refused("Initialization Mode")
    assert r.exit() == "ok"
    refused("Step Mode")
    assert math.isfinite(r.step(GOOD, 0.02)["delta"])  # still in Step Mode
    assert r._call(r.f.terminate) == "ok"
    refused("Terminated")


@pytest.mark.parametrize("v", ["2", "3"])
def test_a_step_past_the_stop_time_is_an_error(raw, v):
    """A stop time given at SetupExperiment (FMI 2) / EnterInitializationMode (FMI 3): the steps
    up to it run (the last one ends on it), the next one is refused with a message naming the
    stop time (FMI 2.0 / 3.0: "the FMU has to return fmi2Error / fmi3Error"); Reset forgets it."""
    Ts, stop = 0.02, 0.06
    r = raw(v)
    r.set_deadline(0.0, 0)
    if r.v3:
        assert r._call(r.f.enterInitializationMode, startTime=0.0, stopTime=stop) == "ok"
    else:
        assert r._call(r.f.setupExperiment, startTime=0.0, stopTime=stop) == "ok"
        assert r.enter() == "ok"
    assert r.exit() == "ok"
    for _ in range(3):
        r.step(GOOD, Ts)
    n = len(r.errors())
    assert r.do_step(r.t, Ts) == "error"
    assert len(r.errors()) == n + 1 and "past the stop time 0.06 s" in r.errors()[-1], r.messages
    assert r._call(r.f.terminate) == "ok" and r._call(r.f.reset) == "ok"
    r.set_deadline(0.0, 0)
    r.init()  # no stop time
    for _ in range(5):
        r.step(GOOD, Ts)


def test_fmi3_get_set_with_a_wrong_number_of_values_is_an_error_with_a_message(raw):
    """Every variable is a scalar: nValues != nValueReferences in fmi3Get/SetFloat64 and
    fmi3Get/SetInt32 is an error whose message names the call and both counts (it was an error
    without a message); the right counts still work."""
    r = raw("3")
    cases = [("GetFloat64", lambda: r.f.getFloat64([10, 11], nValues=3)),
             ("GetInt32", lambda: r.f.getInt32([12], nValues=2)),
             ("SetFloat64", lambda: r.f.fmi3SetFloat64(
                 r.f.component, (ctypes.c_uint32 * 2)(1, 2), 2, (ctypes.c_double * 1)(0.0), 1)),
             ("SetInt32", lambda: r.f.fmi3SetInt32(
                 r.f.component, (ctypes.c_uint32 * 1)(31), 1, (ctypes.c_int32 * 2)(0, 0), 2))]
    for name, call in cases:
        n = len(r.errors())
        assert r._call(call) == "error", name
        assert len(r.errors()) == n + 1, (name, r.messages)
        assert f"fmi3{name}" in r.errors()[-1] and "nValues" in r.errors()[-1], r.errors()[-1]
    assert r.ints([12]) == [int(r.start["status"])]
