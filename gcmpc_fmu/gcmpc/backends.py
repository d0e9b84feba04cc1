"""The registry of online solver backends, by name.

A backend solves one formulation kind of the online problem (:mod:`.formulation`): "qp", the
sound polyhedral QP (1-norm outer bound of the disturbance norms), or "socp", the exact one with
second-order cones. Built in: "daqp" and "osqp" (qp), "clarabel" (socp). Like OSQP's algebras,
an entry names the module that implements it and is imported only when it is used, so a
missing solver package makes only its backend unavailable (:func:`available_backends`).

A backend class is built as ``cls(form, options)`` from a :class:`.formulation.Formulation`
and a dict of solver options, and offers ``solve(time_limit) -> PathResult`` (reading the
formulation's per-step vectors, already updated in place), ``reset()`` (forget warm starts)
and ``solver_time`` (the solver's own reported time of the last solve [s], NaN if unknown).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

__all__ = ["BackendEntry", "SetupRefusedError", "available_backends", "backend_kind",
           "backend_names", "load_backend", "register_backend"]

KINDS = ("qp", "socp")


class SetupRefusedError(RuntimeError):
    """A solver refused the set-up of a problem because of the problem's data (DAQP: a row with
    blower > bupper, a singular H): the same data is refused every time. Raised by a backend's
    set-up (``prepare`` or a solve's lazy set-up); other exceptions there are errors of the
    code or the configuration."""


@dataclass(frozen=True)
class BackendEntry:
    name: str
    kind: str  # formulation kind: "qp" or "socp"
    module: str  # module implementing it (imported on first use)
    cls: str  # class name in that module
    requires: str  # the solver package it needs (for available_backends)


_BACKENDS: dict[str, BackendEntry] = {}


def register_backend(name: str, kind: str, module: str, cls: str, requires: str) -> None:
    """Register (or replace) backend ``name`` solving the ``kind`` formulation."""
    if kind not in KINDS:
        raise ValueError(f"backend kind must be one of {KINDS}, got {kind!r}")
    _BACKENDS[name] = BackendEntry(name, kind, module, cls, requires)


register_backend("daqp", "qp", "gcmpc_fmu.gcmpc.backend_daqp", "DaqpBackend", "daqp")
register_backend("osqp", "qp", "gcmpc_fmu.gcmpc.backend_osqp", "OsqpBackend", "osqp")
register_backend("clarabel", "socp", "gcmpc_fmu.gcmpc.backend_clarabel", "ClarabelBackend",
                 "clarabel")


def backend_names() -> list[str]:
    """Every registered backend name."""
    return sorted(_BACKENDS)


def _entry(name: str) -> BackendEntry:
    try:
        return _BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; known: {backend_names()}") from None


def backend_kind(name: str) -> str:
    """The formulation kind ("qp" or "socp") backend ``name`` solves."""
    return _entry(name).kind


def available_backends() -> list[str]:
    """The registered backends whose solver package imports."""
    out = []
    for name, e in sorted(_BACKENDS.items()):
        try:
            importlib.import_module(e.requires)
        except ImportError:
            continue
        out.append(name)
    return out


def load_backend(name: str) -> type:
    """The class of backend ``name`` (importing its module)."""
    e = _entry(name)
    return getattr(importlib.import_module(e.module), e.cls)
