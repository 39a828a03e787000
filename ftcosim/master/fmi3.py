"""FMI 3.0 Co-Simulation slaves through fmpy's ``FMU3Slave``, next to the FMI 2.0 ones.

The master's wiring checks speak FMI 2.0 type names (``Real``, ``Integer``); an FMI 3.0
model description is read with fmpy and its scalar types are renamed once by
:func:`normalise_types` (``Float64`` -> ``Real``, ``Int32`` -> ``Integer``), so FMI 2.0 and
3.0 FMUs can be connected in one scenario. Types with no FMI 2.0 counterpart (Float32, the
other integer widths, Binary, Clock) keep their names and are therefore rejected where only
Real is allowed. Arrays (FMI 3 ``Dimension``) are not supported: the master exchanges
scalars.
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master.slaves import (
    RawCall,
    Reader,
    Slave,
    pointer_arg,
)

__all__ = ["Fmi3Slave", "normalise_types", "is_fmi3", "FMI3_TO_FMI2"]

FMI3_TO_FMI2 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean",
                "String": "String", "Enumeration": "Enumeration"}


def is_fmi3(md: ModelDescription) -> bool:
    return md.fmiVersion.startswith("3.")


def normalise_types(md: ModelDescription) -> list[str]:
    """Rename FMI 3.0 scalar types to the master's names in place; return problems found.

    A problem is an array variable among the inputs, outputs or parameters (the master
    exchanges scalars only); other variables are left alone.
    """
    problems = []
    for v in md.modelVariables:
        if v.dimensions and v.causality in ("input", "output", "parameter"):
            problems.append(f"variable '{v.name}' is an array ({v.type}); the master supports "
                            "scalar FMI 3.0 variables only")
        v.type = FMI3_TO_FMI2.get(v.type, v.type)
    return problems


class Fmi3Slave(Slave):
    """FMI 3.0 Co-Simulation through fmpy's ``FMU3Slave`` (no event mode, no early return).

    Enumerations are Int64 in FMI 3.0: an "Integer" write or read (as the master does for
    Enumeration settings and recorded Enumerations) goes through ``fmi3SetInt64`` /
    ``fmi3GetInt64`` for those value references and through the Int32 functions for the
    others, also when one batch holds both.
    """

    SET_NAME, GET_NAME, STEP_NAME = "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"
    N_VALUES_ARG = True
    STATE_FUNCTIONS = ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState")

    def __init__(self, name: str, path: Path, md: ModelDescription):
        super().__init__(name, path, md)
        self._start = 0.0
        self._stop: float | None = None
        self._enum_vrs = {v.valueReference for v in md.modelVariables
                          if v.type == "Enumeration"}
        # doStep's outputs (eventHandlingNeeded, terminateSimulation, earlyReturn,
        # lastSuccessfulTime) and its noSetFMUStatePriorToCurrentPoint argument
        self._flags = (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double())
        self._true = ctypes.c_bool(True)
        self.step_flags = (self._flags[1], self._flags[2])

    def _log(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.record_log(status, (category or b"").decode("utf-8", "replace"),
                        (message or b"").decode("utf-8", "replace"))

    def instantiate(self, start: float, stop: float) -> None:
        from fmpy.fmi3 import FMU3Slave

        # Same rules as Fmi2Slave: one extraction per FMU file per process, and the shared
        # library is never unloaded (a pythonfmu3 binary leaves Python objects behind).
        self._load(FMU3Slave)
        try:
            self._fmu.instantiate(loggingOn=True, logMessage=self._log)
        except Exception:  # fmpy raises a bare Exception when the instance is NULL
            raise self.failure("fmi3InstantiateCoSimulation", "failed") from None
        self._instantiated = True
        self._c = pointer_arg(self._fmu.component)
        # FMI 3.0 has no fmi3SetupExperiment: the times go to fmi3EnterInitializationMode.
        self._start = start
        self._stop = stop if math.isfinite(stop) else None

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if not vrs:
            return
        if kind == "Integer":
            enum = [(r, x) for r, x in zip(vrs, values) if r in self._enum_vrs]
            ints = [(r, x) for r, x in zip(vrs, values) if r not in self._enum_vrs]
            for function, pairs in (("setInt64", enum), ("setInt32", ints)):
                if pairs:
                    self._call(function, [r for r, _ in pairs], [x for _, x in pairs])
            return
        self._call({"Real": "setFloat64", "Boolean": "setBoolean",
                    "String": "setString"}[kind], vrs, values)

    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3Int32, fmi3Int64

        if kind == "Integer":
            # One batch may mix Int32 variables and Enumerations (Int64 in FMI 3.0): each
            # value reference goes to the getter of its own type.
            enum = [p for p, r in enumerate(vrs) if r in self._enum_vrs]
            ints = [p for p, r in enumerate(vrs) if r not in self._enum_vrs]
            groups = [("fmi3GetInt64", fmi3Int64, enum), ("fmi3GetInt32", fmi3Int32, ints)]
        else:
            name, ctype = {"Real": ("fmi3GetFloat64", fmi3Float64),
                           "Boolean": ("fmi3GetBoolean", fmi3Boolean)}[kind]
            groups = [(name, ctype, list(range(len(vrs))))]
        return [self._reader(name, ctype, vrs, positions)
                for name, ctype, positions in groups if positions]

    def enter_initialization(self) -> None:
        self._call("enterInitializationMode", None, self._start, self._stop)

    def exit_initialization(self) -> None:
        # A Co-Simulation FMU instantiated with eventModeUsed=False is in Step Mode now.
        self._call("exitInitializationMode")

    def _step_call(self) -> RawCall:
        refs = tuple(ctypes.byref(f) for f in self._flags)
        return RawCall(self._fn(self.STEP_NAME),
                       (self._c, self.t_arg, self.h_arg, self._true, *refs),
                       self.STEP_NAME)

    def check_step_flags(self) -> None:
        if self._flags[1].value:  # terminateSimulation: the FMU cannot go on
            raise self.failure("fmi3DoStep", "terminateSimulation")
        if self._flags[2].value:  # earlyReturn was not allowed, so this is a broken FMU
            raise self.failure("fmi3DoStep", f"early return at t = {self._flags[3].value!r}")

    def terminate(self) -> None:
        self._call("terminate")

    def free(self) -> None:
        freed = False
        try:
            # Not after Fatal: pythonfmu3 0.3.4, like pythonfmu 0.7.0, then frees the Python
            # slave twice (measured: segfault within 30 fatal/free cycles). Not fmpy's
            # freeInstance() either: it also unloads the library.
            if self._fmu is not None and self._instantiated and not self.fatal:
                self._fmu.fmi3FreeInstance(self._fmu.component)
                freed = True
        finally:
            self._release(freed)
            self._instantiated = False
            self._dir = None
            self._c = None
