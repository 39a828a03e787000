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
    _size,
    array_arg,
    double_view,
    pointer_arg,
    raw_function,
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
    STATE_FUNCTIONS = ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState")

    def __init__(self, name: str, path: Path, md: ModelDescription):
        super().__init__(name, path, md)
        self._instantiated = False
        self._start = 0.0
        self._stop: float | None = None
        self._n_in = self._n_out = 0
        self._enum_vrs = {v.valueReference for v in md.modelVariables
                          if v.type == "Enumeration"}
        self._raw: dict[str, Any] = {}
        self._c: Any = None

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

    def _fn(self, name: str) -> Any:
        fn = self._raw.get(name)
        if fn is None:
            fn = self._raw[name] = raw_function(getattr(self._fmu.dll, name),
                                                hold_gil="DoStep" not in name)
        return fn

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
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3Int32, fmi3Int64, fmi3ValueReference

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
        readers: list[Reader] = []
        for name, ctype, positions in groups:
            if not positions:
                continue
            n = len(positions)
            buf = (ctype * n)()
            refs = (fmi3ValueReference * n)(*(vrs[p] for p in positions))
            args = (self._c, array_arg(refs), _size(n), array_arg(buf), _size(n))
            readers.append((self._fn(name), args, name, buf, positions))
        return readers

    def enter_initialization(self) -> None:
        self._call("enterInitializationMode", None, self._start, self._stop)

    def exit_initialization(self) -> None:
        # A Co-Simulation FMU instantiated with eventModeUsed=False is in Step Mode now.
        self._call("exitInitializationMode")

    def bind_io(self, in_vrs: list[int], out_vrs: list[int], out_buf: Any = None) -> None:
        from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3ValueReference

        self._n_in, self._n_out = len(in_vrs), len(out_vrs)
        self._in_vr = (fmi3ValueReference * len(in_vrs))(*in_vrs)
        self._out_vr = (fmi3ValueReference * len(out_vrs))(*out_vrs)
        self.in_buf = (fmi3Float64 * len(in_vrs))()
        self.out_buf = (fmi3Float64 * len(out_vrs))() if out_buf is None else out_buf
        self.in_mv, self.out_mv = double_view(self.in_buf), double_view(self.out_buf)
        n_in, n_out = _size(self._n_in), _size(self._n_out)
        # Raw C calls, status checked by the caller (> fmi3Warning fails, as fmpy checks).
        self.set_call = (self._fn("fmi3SetFloat64"),
                         (self._c, array_arg(self._in_vr), n_in, array_arg(self.in_buf), n_in),
                         self.SET_NAME)
        self.get_call = (self._fn("fmi3GetFloat64"),
                         (self._c, array_arg(self._out_vr), n_out, array_arg(self.out_buf),
                          n_out), self.GET_NAME)
        self._flags = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
        self._true = fmi3Boolean(True)
        self.step_flags = (self._flags[1], self._flags[2])
        self.step_call = self._step_call()

    def _step_call(self) -> RawCall:
        refs = tuple(ctypes.byref(f) for f in self._flags)
        return (self._fn("fmi3DoStep"), (self._c, self.t_arg, self.h_arg, self._true, *refs),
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
