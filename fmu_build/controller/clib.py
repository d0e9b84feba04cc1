"""ctypes access to a built ``libgcmpc_das.so`` (the same C step the FMU runs), for the tests and
the benchmark: :class:`CController` steps it with the Python controller's signature."""

from __future__ import annotations

import contextlib
import ctypes
from pathlib import Path

__all__ = ["CController", "CInput", "COutput"]


class CInput(ctypes.Structure):
    _fields_ = [("vx", ctypes.c_double), ("vy", ctypes.c_double), ("r", ctypes.c_double),
                ("delta_driver", ctypes.c_double)]


class COutput(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("delta", "Fyf_des", "slack", "r_max",
                                               "alpha_r_max", "Fyf_max", "cost_bound",
                                               "solve_time")] + \
               [(n, ctypes.c_int) for n in ("status", "reason", "iterations", "design")]


class CController:
    """One ``gcmpc_das`` instance of the shared library at ``path`` (its exported data
    ``GCMPC_DAS_DATA``)."""

    def __init__(self, path: str | Path) -> None:
        self._lib = lib = ctypes.CDLL(str(path))
        lib.gcmpc_das_new.restype = ctypes.c_void_p
        lib.gcmpc_das_new.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_free.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_reset.argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_set_deadline.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_int]
        lib.gcmpc_das_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(CInput),
                                       ctypes.POINTER(COutput)]
        lib.gcmpc_das_step.restype = ctypes.c_int
        if hasattr(lib, "gcmpc_das_prepare"):  # not in builds before it (a benchmark baseline)
            lib.gcmpc_das_prepare.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_prepare.restype = ctypes.c_int
            lib.gcmpc_das_workspace_setups.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_workspace_setups.restype = ctypes.c_long
        if hasattr(lib, "gcmpc_das_cold_restarts"):  # not in builds before it
            lib.gcmpc_das_cold_restarts.argtypes = [ctypes.c_void_p]
            lib.gcmpc_das_cold_restarts.restype = ctypes.c_long
        for f in ("gcmpc_das_schedule_key", "gcmpc_das_data_sha256"):
            getattr(lib, f).restype = ctypes.c_char_p
            getattr(lib, f).argtypes = [ctypes.c_void_p]
        lib.gcmpc_das_exported_data.restype = ctypes.c_void_p
        self._h = lib.gcmpc_das_new(lib.gcmpc_das_exported_data())
        if not self._h:
            raise MemoryError("gcmpc_das_new failed")
        self._in, self._out = CInput(), COutput()
        self._pin, self._pout = ctypes.byref(self._in), ctypes.byref(self._out)

    @property
    def schedule_key(self) -> str:
        return self._lib.gcmpc_das_schedule_key(self._h).decode()

    @property
    def data_sha256(self) -> str:
        return self._lib.gcmpc_das_data_sha256(self._h).decode()

    def set_deadline(self, seconds: float | None, clock: str = "cpu") -> None:
        self._lib.gcmpc_das_set_deadline(self._h, 0.0 if seconds is None else float(seconds),
                                         1 if clock == "wall" else 0)

    def reset(self) -> None:
        """Forget the state and the warm starts (the DAQP workspaces stay set up)."""
        self._lib.gcmpc_das_reset(self._h)

    def prepare(self) -> None:
        """Set every design's DAQP workspace up now (``gcmpc_das_prepare``), so that no step
        allocates; the steps are the same as without it. RuntimeError if one failed."""
        if self._lib.gcmpc_das_prepare(self._h) < 0:
            raise RuntimeError("gcmpc_das_prepare: a DAQP workspace could not be set up")

    @property
    def workspace_setups(self) -> int:
        """DAQP workspaces set up since the instance was made (``gcmpc_das_workspace_setups``)."""
        return int(self._lib.gcmpc_das_workspace_setups(self._h))

    @property
    def cold_restarts(self) -> int:
        """Warm-started DAQP solves that cycled or hit the iteration limit and were solved once
        more from the base working set, since the instance was made or last reset
        (``gcmpc_das_cold_restarts``)."""
        return int(self._lib.gcmpc_das_cold_restarts(self._h))

    def step(self, vx: float, vy: float, r: float, delta_driver: float) -> COutput:
        """One period; the returned structure is reused by the next call."""
        i = self._in
        i.vx, i.vy, i.r, i.delta_driver = vx, vy, r, delta_driver
        self._lib.gcmpc_das_step(self._h, self._pin, self._pout)
        return self._out

    def close(self) -> None:
        if self._h:
            self._lib.gcmpc_das_free(self._h)
            self._h = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()
