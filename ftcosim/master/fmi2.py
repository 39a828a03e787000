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
    _size,
    array_arg,
    double_view,
    pointer_arg,
    raw_function,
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
        self._instantiated = False
        self._n_in = self._n_out = 0
        self._raw: dict[str, Any] = {}
        self._c: Any = None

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

    def _fn(self, name: str) -> Any:
        fn = self._raw.get(name)
        if fn is None:
            fn = self._raw[name] = raw_function(getattr(self._fmu.dll, name),
                                                hold_gil="DoStep" not in name)
        return fn

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if vrs:
            self._call({"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                        "String": "setString"}[kind], vrs, values)

    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        from fmpy.fmi2 import fmi2ValueReference

        name, ctype = _GETTERS[kind]
        buf = (ctype * len(vrs))()
        refs = (fmi2ValueReference * len(vrs))(*vrs)
        args = (self._c, array_arg(refs), _size(len(vrs)), array_arg(buf))
        return [(self._fn(name), args, name, buf, list(range(len(vrs))))]

    def enter_initialization(self) -> None:
        self._call("enterInitializationMode")

    def exit_initialization(self) -> None:
        self._call("exitInitializationMode")

    def bind_io(self, in_vrs: list[int], out_vrs: list[int], out_buf: Any = None) -> None:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        self._n_in, self._n_out = len(in_vrs), len(out_vrs)
        self._in_vr = (fmi2ValueReference * len(in_vrs))(*in_vrs)
        self._out_vr = (fmi2ValueReference * len(out_vrs))(*out_vrs)
        self.in_buf = (fmi2Real * len(in_vrs))()
        self.out_buf = (fmi2Real * len(out_vrs))() if out_buf is None else out_buf
        self.in_mv, self.out_mv = double_view(self.in_buf), double_view(self.out_buf)
        # The hot path calls the library's functions without fmpy's per-call Python
        # wrapper and without ctypes argument conversion (slaves.raw_function); the status
        # is checked by the caller.
        self.set_call = (self._fn("fmi2SetReal"),
                         (self._c, array_arg(self._in_vr), _size(self._n_in),
                          array_arg(self.in_buf)), self.SET_NAME)
        self.get_call = (self._fn("fmi2GetReal"),
                         (self._c, array_arg(self._out_vr), _size(self._n_out),
                          array_arg(self.out_buf)), self.GET_NAME)
        self._true = 1  # fmi2Boolean is a C int: a Python int is passed as one
        self.step_call = self._step_call()

    def _step_call(self) -> RawCall:
        return (self._fn("fmi2DoStep"), (self._c, self.t_arg, self.h_arg, self._true),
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
