"""FMI 2.0 Co-Simulation slave through fmpy's ``FMU2Slave`` (see :mod:`ftcosim.master.slaves`)."""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master.slaves import (
    _LIVE,
    RawCall,
    Reader,
    Slave,
    _shared_callbacks,
    pointer_arg,
)

__all__ = ["Fmi2Slave"]

_GETTERS = {"Real": ("fmi2GetReal", ctypes.c_double), "Integer": ("fmi2GetInteger", ctypes.c_int),
            "Boolean": ("fmi2GetBoolean", ctypes.c_int)}


class Fmi2Slave(Slave):
    """FMI 2.0 Co-Simulation through fmpy's ``FMU2Slave``."""

    SET_NAME, GET_NAME, STEP_NAME = "fmi2SetReal", "fmi2GetReal", "fmi2DoStep"
    STATE_FUNCTIONS = ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")

    def __init__(self, name: str, path: Path, md: ModelDescription):
        super().__init__(name, path, md)
        self._callbacks: Any = None

    def instantiate(self, start: float, stop: float) -> None:
        from fmpy.fmi2 import FMU2Slave

        self._load(FMU2Slave)
        self._callbacks = _shared_callbacks()
        _LIVE[self.name] = self
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            raise self.failure("fmi2Instantiate", "failed") from None
        self._instantiated = True
        self._c = pointer_arg(self._fmu.component)
        self._call("setupExperiment", None, start, stop)

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if vrs:
            self._call({"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                        "String": "setString"}[kind], vrs, values)

    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        name, ctype = _GETTERS[kind]
        return [self._reader(name, ctype, vrs, list(range(len(vrs))))]

    def enter_initialization(self) -> None:
        self._call("enterInitializationMode")

    def exit_initialization(self) -> None:
        self._call("exitInitializationMode")

    def _step_call(self) -> RawCall:
        # noSetFMUStatePriorToCurrentPoint = fmi2True, a C int: a Python int passes as one
        return RawCall(self._fn(self.STEP_NAME), (self._c, self.t_arg, self.h_arg, 1),
                       self.STEP_NAME)

    def terminate(self) -> None:
        self._call("terminate")

    def free(self) -> None:
        freed = False
        try:
            if self._fmu is not None and self._instantiated and not self.fatal:
                # fmpy's freeInstance() would also dlclose the library: a pythonfmu binary
                # then leaves Python objects pointing into unmapped code (segfault at the
                # next garbage collection), so the library stays loaded.
                self._fmu.fmi2FreeInstance(self._fmu.component)
                freed = True
        finally:
            if _LIVE.get(self.name) is self:
                del _LIVE[self.name]
            # Only a cleanly freed object is handed to the next run (not after Fatal).
            self._release(freed)
            self._instantiated = False
            self._dir = None
            self._c = None
