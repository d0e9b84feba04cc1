"""A co-simulation plant FMU (FMI 2.0 or 3.0) driven through its plant interface.

The FMU is read and validated with fmpy, its variables are checked against the
:class:`~testbench.plant_interface.PlantInterface` before anything runs, and every exchange is in
SI units / ISO 8855 signs (the interface converts). fmpy instantiates and initializes the FMU;
the per-step calls (set the inputs, ``doStep``, get the outputs) then go straight to the FMU's C
functions through ctypes arrays of value references and values built once at ``start``, so a step
allocates no list or array: by default all three in one call of the small C helper
``fmu_build/plant_calls`` (compiled once and cached; ``step_path="c"``), else, without a C
compiler or with ``step_path="ctypes"``, as three ctypes calls. Both give the same floats. The
FMU's log messages are kept (``messages``) so that an error names
what the FMU said. :func:`testbench.plant.open_plant` picks this or Model Exchange.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import functools
import shutil
import struct
from collections.abc import Callable, Mapping
from ctypes import byref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu

from testbench.plant_interface import TIRE_SCALE_ROLES, Binding, PlantInterface, bundled_interface


class PlantError(RuntimeError):
    """The plant FMU failed (load, initialization or a step); the message says where and why."""


@dataclass(frozen=True)
class PlantInfo:
    """What a result names about the plant it was run against."""

    path: str
    model_name: str
    fmi_version: str
    generation_tool: str
    guid: str  # FMI 2 guid or FMI 3 instantiationToken
    interface: str
    kind: str = "co-simulation"  # or "model exchange" (the bench integrates)

    def as_dict(self) -> dict[str, str]:
        return dict(self.__dict__)


def fmi2_callbacks(log: Callable[[int, bytes | None, bytes | None], None]) -> Any:
    """FMI 2 callback functions whose logger hands (status, category, message) to ``log``
    (printf arguments formatted by fmpy's logger proxy where it is available). Keep the returned
    object alive as long as the FMU instance."""
    from fmpy.fmi2 import (  # type: ignore[attr-defined]
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    def logger(env: Any, name: Any, status: int, cat: bytes, msg: bytes) -> None:
        log(status, cat, msg)

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
    except Exception:  # the proxy only formats printf arguments
        pass
    return cb


class FmuPlant:
    """One instance of a co-simulation FMU, stepped at fixed communication points."""

    kind = "co-simulation"

    def __init__(
        self,
        path: str | Path,
        interface: PlantInterface | None = None,
        parameters: dict[str, float | bool] | None = None,
        instance_name: str = "plant",
        validate: bool = True,
        step_path: str = "auto",
    ) -> None:
        if step_path not in STEP_PATHS:
            raise ValueError(f"step_path {step_path!r}: one of {', '.join(STEP_PATHS)}")
        self._step_path = step_path
        self.path = Path(path)
        if not self.path.exists():
            raise PlantError(f"plant FMU not found: {self.path}")
        self.md, self._unzipdir = _unpacked(self.path, validate)
        self._check_kind()
        self.interface = interface or bundled_interface(self.md.modelName)
        self.interface.check(self.md)
        self.fmi_version = self.md.fmiVersion
        self._vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self._fmu: Any = None
        self._parameters = dict(parameters or {})
        for name in self._parameters:
            if name not in self._vars:
                raise PlantError(f"parameter {name!r} is not a variable of {self.md.modelName}")
        self._in = list(self.interface.inputs.values())
        self._out = list(self.interface.outputs.values())
        self._in_vr = [self._vars[b.name].valueReference for b in self._in]
        self._out_vr = [self._vars[b.name].valueReference for b in self._out]
        self._in_gain = [b.gain for b in self._in]
        self._out_gain = [b.gain for b in self._out]
        self._out_roles = [b.role for b in self._out]
        # role -> (index into the input array, gain): one lookup per set_input
        self._in_slot = {b.role: (i, b.gain) for i, b in enumerate(self._in)}
        # the roles of gain exactly 1 (SI = FMU value) -> index: stored without the division
        # (x / 1.0 is x, bit for bit), which is most of them (radians, m/s2, the scales)
        self._in_unit = {b.role: i for i, b in enumerate(self._in) if b.gain == 1.0}
        self.instance_name = instance_name
        self.t = 0.0
        # the per-step C calls and their preallocated arguments (set up by start)
        n_in, n_out = len(self._in_vr), len(self._out_vr)
        self._c_in_vr = (ctypes.c_uint32 * n_in)(*self._in_vr)
        self._c_in = (ctypes.c_double * n_in)(*[self._start_value(b) for b in self._in])
        self._c_out_vr = (ctypes.c_uint32 * n_out)(*self._out_vr)
        self._c_out = (ctypes.c_double * n_out)()
        # the C doubles as a tuple of floats in one call (a quarter of memoryview.tolist()'s
        # cost; the same floats)
        self._out_unpack = struct.Struct(f"{n_out}d").unpack_from
        self._c_calls: FmuCalls | None = None
        # the outputs in _c_out are the FMU's now: read by the last step's fused call, no
        # set_input and no error since (only the "c" step path sets it)
        self._fresh = False

    def _check_kind(self) -> None:
        if self.md.coSimulation is None:
            raise PlantError(
                f"{self.path} has no co-simulation interface (a Model Exchange-only FMU): "
                "open it with testbench.plant.open_plant (the bench then integrates it)"
            )

    # -- description -------------------------------------------------------------------------
    @property
    def info(self) -> PlantInfo:
        return PlantInfo(
            path=str(self.path), model_name=self.md.modelName, fmi_version=self.fmi_version,
            generation_tool=self.md.generationTool or "", guid=self.md.guid or "",
            interface=self.interface.source, kind=self.kind,
        )

    @property
    def output_roles(self) -> list[str]:
        return [b.role for b in self._out]

    @property
    def has_tire_inputs(self) -> bool:
        return all(r in self.interface.inputs for r in TIRE_SCALE_ROLES)

    def _start_value(self, b: Binding) -> float:
        start = self._vars[b.name].start
        return float(start) if start not in (None, "") else 0.0

    # -- lifecycle ---------------------------------------------------------------------------
    def _log(self, status: int, category: bytes | None, message: bytes | None) -> None:
        label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][min(int(status), 5)]
        text = (message or b"").decode("utf-8", "replace")
        self.messages.append(f"[{label}] {(category or b'').decode('utf-8', 'replace')}: {text}")

    def start(self, t0: float = 0.0, role_parameters: dict[str, float] | None = None) -> None:
        """Instantiate, set parameters (by FMU name, and by role in SI units), initialize."""
        md = self.md
        kwargs = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=self.instance_name)
        try:
            if self.fmi_version.startswith("2"):
                from fmpy.fmi2 import FMU2Slave

                cb = self._callbacks = fmi2_callbacks(self._log)
                fmu = FMU2Slave(**kwargs)
                fmu.instantiate(callbacks=cb, loggingOn=False)
                self._fmu = fmu
                fmu.setupExperiment(startTime=t0)
                self._set_parameters(role_parameters)
                fmu.enterInitializationMode()
                fmu.setReal(self._in_vr, self._c_in[:])
                fmu.exitInitializationMode()
                self._bind_calls(fmu)
            else:
                from fmpy.fmi3 import FMU3Slave

                def log3(env: Any, status: int, cat: bytes, msg: bytes) -> None:
                    self._log(status, cat, msg)

                fmu = FMU3Slave(**kwargs)
                fmu.instantiate(logMessage=log3, loggingOn=False)
                self._fmu = fmu
                self._set_parameters(role_parameters)
                fmu.enterInitializationMode(startTime=t0)
                fmu.setFloat64(self._in_vr, self._c_in[:])
                fmu.exitInitializationMode()
                self._bind_calls(fmu)
        except Exception as exc:
            what = f"initialization of {md.modelName} failed"
            raise PlantError(self._describe(what, exc)) from exc
        self.t = t0

    def _bind_calls(self, fmu: Any) -> None:
        """The per-step C calls of the started instance ``fmu`` (with the fused helper for the
        "c" step path, and for "auto" where it builds)."""
        self._fresh = False
        path = self._step_path if self.kind == "co-simulation" else "ctypes"
        self._c_calls = FmuCalls(fmu, self._c_in_vr, self._c_in, self._c_out_vr, self._c_out,
                                 fused=path)
        self._out_dict = _dict_builder(self._out_roles, self._out_gain)

    @property
    def step_path(self) -> str:
        """How :meth:`step` calls the FMU: "c" (one call of the helper
        ``fmu_build/plant_calls``: SetReal + DoStep + GetReal) or "ctypes" (three ctypes calls,
        the outputs read by :meth:`outputs`); before ``start``, the requested one."""
        calls = self._c_calls
        if calls is None:
            return self._step_path
        return "c" if calls.fused is not None else "ctypes"

    def _set_parameters(self, role_parameters: dict[str, float] | None) -> None:
        values: dict[str, float | bool] = dict(self._parameters)
        for role, value in (role_parameters or {}).items():
            b = self.interface.parameters.get(role)
            if b is not None:
                values[b.name] = b.from_si(value)
        for name, value in values.items():
            var = self._vars[name]
            vr = [var.valueReference]
            if var.type == "Boolean":
                self._fmu.setBoolean(vr, [bool(value)])
            elif self.fmi_version.startswith("2"):
                self._fmu.setReal(vr, [float(value)])
            else:
                self._fmu.setFloat64(vr, [float(value)])

    def _describe(self, what: str, exc: BaseException) -> str:
        tail = "\n  ".join(self.messages[-5:])
        said = f"\n  the FMU said:\n  {tail}" if tail else ""
        return f"{what} at t = {self.t:.3f} s: {exc}{said}"

    @property
    def calls(self) -> FmuCalls | None:
        """The bound per-step C calls of the started instance (None before ``start``)."""
        return self._c_calls

    # -- exchange ----------------------------------------------------------------------------
    def set_input(self, role: str, value_si: float) -> None:
        """Queue an input (SI) for the next :meth:`step`; unbound optional roles are ignored."""
        self._fresh = False  # an output may depend on the input directly: read it again
        i = self._in_unit.get(role)
        if i is not None:
            self._c_in[i] = value_si
            return
        slot = self._in_slot.get(role)
        if slot is not None:
            self._c_in[slot[0]] = value_si / slot[1]

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """:meth:`set_input` for every (role, SI value) of ``values``."""
        self._fresh = False
        c_in, unit, slots = self._c_in, self._in_unit, self._in_slot
        for role, value_si in values.items():
            i = unit.get(role)
            if i is not None:
                c_in[i] = value_si
                continue
            slot = slots.get(role)
            if slot is not None:
                c_in[slot[0]] = value_si / slot[1]

    def _failed(self, what: str, status: int) -> PlantError:
        """The error of an FMU call that returned Discard, Error or Fatal."""
        name = ["OK", "Warning", "Discard", "Error", "Fatal"][min(int(status), 4)]
        return PlantError(self._describe(what, RuntimeError(f"status {name}")))

    def outputs(self) -> dict[str, float]:
        """All bound outputs at the current time, in SI units, keyed by role (those the last
        step read, when nothing was set since; else read from the FMU now)."""
        if self._fresh:
            return self._out_dict(self._out_unpack(self._c_out))
        calls = self._c_calls
        if calls is None:
            raise PlantError("reading outputs failed: the plant is not started")
        status = calls.get_outputs()
        if status > 1:
            raise self._failed("reading outputs failed", status)
        return self._out_dict(self._out_unpack(self._c_out))

    def step(self, t: float, h: float) -> None:
        """Set the queued inputs and advance from communication point ``t`` to ``t + h``.

        The master passes ``t = t0 + k h`` so that time never accumulates rounding.
        """
        calls = self._c_calls
        if calls is None:
            raise PlantError("doStep failed: the plant is not started")
        self.t = t
        calls.t.value = t  # the doStep's arguments: ctypes doubles bound into the call
        calls.h.value = h
        fused = calls.fused
        if fused is not None:
            self._fresh = False
            status = fused()
            if status:  # not every call OK: a warning, an error, a request to terminate
                self._fresh = self._fused_status(status, t)
            else:
                self._fresh = True
            self.t = t + h
            return
        status = calls.set_inputs()
        if status > 1:
            raise self._failed("setting inputs failed", status)
        status = calls.do_step()
        if status > 1:
            raise self._failed("doStep failed", status)
        if calls.fmi3 and calls.terminate.value:
            raise self._terminated(t)
        self.t = t + h

    def _terminated(self, t: float) -> PlantError:
        return PlantError(self._describe("the FMU asked to terminate the simulation",
                                         RuntimeError(f"in doStep from t = {t:.6f} s")))

    def _fused_status(self, status: int, t: float) -> bool:
        """Raise the error of the fused call's ``status`` (plant_calls.c: SetReal's FMI status
        in bits 0-3, DoStep's in 4-7, GetReal's in 8-11, bit 12 a request to terminate) as the
        three calls would; else whether the outputs it read are good (GetReal <= Warning)."""
        if status & 15 > 1:
            raise self._failed("setting inputs failed", status & 15)
        if status >> 4 & 15 > 1:
            raise self._failed("doStep failed", status >> 4 & 15)
        if status >> 12 & 1:
            raise self._terminated(t)
        return status >> 8 & 15 <= 1  # else outputs() calls GetReal and raises its error

    def close(self) -> None:
        self._c_calls = None
        self._fresh = False
        if self._fmu is not None:
            # closing after an error: the instance may be unusable, so ignore its complaints
            with contextlib.suppress(Exception):
                self._fmu.terminate()
            with contextlib.suppress(Exception):
                self._fmu.freeInstance()
            self._fmu = None
        # the unpacked FMU stays for the next instance of the same file (removed at exit)

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# (resolved path, size, mtime, validate) -> (model description, unpacked directory): a campaign
# worker opens the same FMU for every run; reading, validating and unzipping it once saves tens
# of milliseconds per run. A changed file (size or mtime) is read again.
_UNPACKED: dict[tuple[str, int, int, bool], tuple[Any, str]] = {}


# (resolved path, size, mtime) -> the unvalidated model description: the run setup and the
# plant registry read the same FMU's description for every run of a campaign worker
_DESCRIPTIONS: dict[tuple[str, int, int], Any] = {}


def model_description(path: str | Path) -> Any:
    """fmpy's ``read_model_description(path, validate=False)``, once per file and process (a
    changed file, by size or mtime, is read again); raises what fmpy raises. The object is
    shared: read it, do not change it."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    md = _DESCRIPTIONS.get(key)
    if md is None:
        md = read_model_description(str(p), validate=False)
        if len(_DESCRIPTIONS) >= 64:  # bounded: a search over many plant files
            _DESCRIPTIONS.pop(next(iter(_DESCRIPTIONS)))
        _DESCRIPTIONS[key] = md
    return md


def _unpacked(path: Path, validate: bool) -> tuple[Any, str]:
    """The FMU's model description (validated with ``validate``) and the directory it is
    unpacked in, once per file and process; a PlantError names an unreadable or invalid FMU."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, validate)
    hit = _UNPACKED.get(key)
    if hit is not None:
        return hit
    try:
        md = read_model_description(str(path), validate=validate)
    except Exception as exc:  # fmpy raises plain Exceptions for invalid XML
        raise PlantError(f"cannot read {path}: {exc}") from exc
    if validate:
        problems = validate_fmu(str(path))
        if problems:
            raise PlantError(f"{path} is not a valid FMU:\n  - " + "\n  - ".join(problems))
    unzipdir = extract(str(path))
    if not _UNPACKED:
        atexit.register(_remove_unpacked)
    _UNPACKED[key] = (md, unzipdir)
    return md, unzipdir


def _remove_unpacked() -> None:
    for _, unzipdir in _UNPACKED.values():
        shutil.rmtree(unzipdir, ignore_errors=True)
    _UNPACKED.clear()


def _dict_builder(roles: list[str], gains: list[float]
                  ) -> Callable[[list[float]], dict[str, float]]:
    """A function of the raw output values (in ``roles`` order) that returns {role: value *
    gain} (the multiplication left out where the gain is 1: the same float), written out as
    one dict display for these roles (a third of ``dict(zip(...))``'s cost per step)."""
    names = [f"v{i}" for i in range(len(roles))]
    items = [f"{r!r}: {n}" if g == 1.0 else f"{r!r}: {n} * {float(g)!r}"
             for r, n, g in zip(roles, names, gains, strict=True)]
    unpack = f"    {', '.join(names)}, = raw\n" if names else ""
    src = f"def out(raw):\n{unpack}    return {{{', '.join(items)}}}\n"
    scope: dict[str, Any] = {}
    exec(src, scope)  # only repr()-quoted role names and float literals of the interface
    return scope["out"]  # type: ignore[no-any-return]


STEP_PATHS = ("auto", "c", "ctypes")  # FmuPlant(step_path=...): see FmuPlant.step_path


class _FusedArgs(ctypes.Structure):
    """The arguments of plant_calls.c's step functions (its struct ``plant_calls``)."""

    _fields_ = [("set", ctypes.c_void_p), ("step", ctypes.c_void_p), ("get", ctypes.c_void_p),
                ("instance", ctypes.c_void_p), ("in_vr", ctypes.c_void_p),
                ("in_values", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("out_vr", ctypes.c_void_p), ("out_values", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("event", ctypes.c_void_p),
                ("terminate", ctypes.c_void_p), ("early", ctypes.c_void_p),
                ("last", ctypes.c_void_p)]


class FmuCalls:
    """The per-step C calls of one started FMU instance (FMI 2 or 3, CS or ME), every argument
    bound once: ``set_inputs()`` writes ``in_values`` at ``in_vr``, ``get_outputs()`` reads
    ``out_vr`` into ``out_values``, and for co-simulation ``do_step()`` advances from ``t`` by
    ``h`` (set ``t.value`` and ``h.value`` first, in s; :meth:`advance` does both); each returns
    the FMI status. After an FMI 3 ``do_step()``, ``terminate.value`` is the FMU's request to
    terminate. The functions are fresh ctypes handles of the FMU's library (fmpy's own keep
    their argument checks and logging for the other calls), called without ``argtypes``: every
    argument is a ctypes object made here, which ctypes passes as it is (declared ``argtypes``
    convert each Python float again per call: ~170 ns more per doStep)."""

    def __init__(self, fmu: Any, in_vr: Any, in_values: Any, out_vr: Any, out_values: Any,
                 fused: str = "ctypes") -> None:
        dll = fmu.dll
        self.fmi3 = fmu.__class__.__name__.startswith("FMU3")
        inst = ctypes.c_void_p(fmu.component)
        n_in, n_out = ctypes.c_size_t(len(in_vr)), ctypes.c_size_t(len(out_vr))
        self.t = ctypes.c_double()  # [s] the communication point doStep starts from
        self.h = ctypes.c_double()  # [s] the communication step size
        self.terminate = ctypes.c_bool()  # FMI 3: the FMU asked to terminate (after do_step)

        def handle(name: str) -> Any:
            f = dll[name]  # a new function object: its restype / argtypes are ours alone
            f.restype, f.argtypes = ctypes.c_int, None
            return f

        if self.fmi3:
            self.set_inputs = functools.partial(handle("fmi3SetFloat64"), inst, in_vr, n_in,
                                                in_values, n_in)
            self.get_outputs = functools.partial(handle("fmi3GetFloat64"), inst, out_vr, n_out,
                                                 out_values, n_out)
            if fmu.__class__.__name__ == "FMU3Slave":
                # (instance, t, h, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded,
                #  terminateSimulation, earlyReturn, lastSuccessfulTime)
                self._keep = (ctypes.c_bool(True), ctypes.c_bool(), ctypes.c_bool(),
                              ctypes.c_double())
                no_prior, event, early, last = self._keep
                self.do_step = functools.partial(
                    handle("fmi3DoStep"), inst, self.t, self.h, no_prior, byref(event),
                    byref(self.terminate), byref(early), byref(last))
        else:
            self.set_inputs = functools.partial(handle("fmi2SetReal"), inst, in_vr, n_in,
                                                in_values)
            self.get_outputs = functools.partial(handle("fmi2GetReal"), inst, out_vr, n_out,
                                                 out_values)
            if fmu.__class__.__name__ == "FMU2Slave":
                # (component, t, h, noSetFMUStatePriorToCurrentCommunicationPoint = true)
                self.do_step = functools.partial(handle("fmi2DoStep"), inst, self.t, self.h,
                                                 ctypes.c_int(1))
        self.fused: Any = None  # the one-call step (plant_calls.c), or None
        if fused != "ctypes" and hasattr(self, "do_step"):
            self.fused = self._bind_fused(dll, inst, in_vr, in_values, out_vr, out_values,
                                          required=fused == "c")

    def _bind_fused(self, dll: Any, inst: Any, in_vr: Any, in_values: Any, out_vr: Any,
                    out_values: Any, required: bool) -> Any:
        """``plant_calls_step2/3(&args, t, h)`` of the helper on this instance's arguments;
        None when the helper cannot be built and not ``required`` (FmuBuildError if it is)."""
        from fmu_build.build import FmuBuildError
        from fmu_build.plant_calls import library

        try:
            lib = library()
        except (FmuBuildError, OSError):
            if required:
                raise
            return None
        v = "3" if self.fmi3 else "2"
        names = (("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64") if self.fmi3
                 else ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"))
        fns = [ctypes.cast(dll[n], ctypes.c_void_p).value for n in names]
        if self.fmi3:
            _, event, early, last = self._keep
            outs = [ctypes.addressof(b) for b in (event, self.terminate, early, last)]
        else:
            outs = [None] * 4
        self._fused_args = _FusedArgs(*fns, inst.value, ctypes.addressof(in_vr),
                                      ctypes.addressof(in_values), len(in_vr),
                                      ctypes.addressof(out_vr), ctypes.addressof(out_values),
                                      len(out_vr), *outs)
        self._fused_keep = (in_vr, in_values, out_vr, out_values)  # the addresses stay valid
        return functools.partial(getattr(lib, f"plant_calls_step{v}"),
                                 byref(self._fused_args), self.t, self.h)

    def advance(self, t: float, h: float) -> int:
        """doStep from ``t`` by ``h`` [s]; the FMI status (FMI 3: see ``terminate``)."""
        self.t.value = t
        self.h.value = h
        return int(self.do_step())
