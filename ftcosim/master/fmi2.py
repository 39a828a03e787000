"""FMI 2.0 Co-Simulation slave through fmpy's ``FMU2Slave`` (see :mod:`ftcosim.master.slaves`)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master.slaves import _LIVE, Slave, _shared_callbacks

__all__ = ["Fmi2Slave"]


class Fmi2Slave(Slave):
    """FMI 2.0 Co-Simulation through fmpy's ``FMU2Slave``."""

    def __init__(self, name: str, path: Path, md: ModelDescription):
        super().__init__(name, path, md)
        self._dir: str | None = None
        self._fmu: Any = None
        self._callbacks: Any = None
        self._instantiated = False
        self._n_in = self._n_out = 0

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
        self._call("setupExperiment", None, start, stop)

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if vrs:
            self._call({"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                        "String": "setString"}[kind], vrs, values)

    def get_typed(self, kind: str, vrs: list[int]) -> list[Any]:
        if not vrs:
            return []
        return self._call({"Real": "getReal", "Integer": "getInteger", "Boolean": "getBoolean",
                           "String": "getString"}[kind], vrs)

    def enter_initialization(self) -> None:
        self._call("enterInitializationMode")

    def exit_initialization(self) -> None:
        self._call("exitInitializationMode")

    def bind_io(self, in_vrs: list[int], out_vrs: list[int]) -> None:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        self._n_in, self._n_out = len(in_vrs), len(out_vrs)
        self._in_vr = (fmi2ValueReference * len(in_vrs))(*in_vrs)
        self._out_vr = (fmi2ValueReference * len(out_vrs))(*out_vrs)
        self.in_buf = (fmi2Real * len(in_vrs))()
        self.out_buf = (fmi2Real * len(out_vrs))()
        # The hot path calls the library's functions as fmpy loaded them (with fmpy's
        # argtypes) but without fmpy's per-call Python wrapper, which costs more than the
        # ctypes call itself; the status is checked here instead.
        dll = self._fmu.dll
        self._set = dll.fmi2SetReal
        self._get = dll.fmi2GetReal
        self._step = dll.fmi2DoStep
        self._c = self._fmu.component

    def set_inputs(self, values: Any = None) -> None:
        status = self._set(self._c, self._in_vr, self._n_in,
                           self.in_buf if values is None else values)
        if status > 1:
            raise self.failure("fmi2SetReal", status)

    def get_outputs(self) -> None:
        status = self._get(self._c, self._out_vr, self._n_out, self.out_buf)
        if status > 1:
            raise self.failure("fmi2GetReal", status)

    def do_step(self, t: float, h: float) -> None:
        status = self._step(self._c, t, h, 1)
        if status > 1:
            raise self.failure("fmi2DoStep", status)

    def terminate(self) -> None:
        self._call("terminate")

    def free(self) -> None:
        try:
            if self._fmu is not None and self._instantiated and not self.fatal:
                # fmpy's freeInstance() would also dlclose the library: a pythonfmu binary
                # then leaves Python objects pointing into unmapped code (segfault at the
                # next garbage collection), so the library stays loaded.
                self._fmu.fmi2FreeInstance(self._fmu.component)
        finally:
            if _LIVE.get(self.name) is self:
                del _LIVE[self.name]
            self._fmu = None
            self._instantiated = False
            self._dir = None
