"""The members of a Model Exchange group: one ME FMU instance each, on its version's slave
(loading, typed access, FMU states as for Co-Simulation), with the raw Model Exchange calls
of the group's evaluations bound on prebuilt arguments and the mode changes of an event.
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master.fmi2 import Fmi2Slave
from ftcosim.master.fmi3 import Fmi3Slave
from ftcosim.master.slaves import RawCall

__all__ = ["member"]

class _MemberMixin:
    """What a Model Exchange member adds to its version's slave (loading, modes, raw ME
    calls on prebuilt arguments)."""

    INTERFACE = "modelExchange"
    #: FMI function names: setTime, setContinuousStates, derivatives, event indicators,
    #: getContinuousStates, nominals, completedIntegratorStep
    ME_NAMES: tuple[str, ...] = ()
    BOOL: Any = ctypes.c_int

    name: str
    md: ModelDescription
    _fmu: Any
    _c: Any

    def me_calls(self, t: Any, x: Any, dx: Any, z: Any, x_off: int, z_off: int
                 ) -> dict[str, RawCall]:
        nx, nz = self.nx, self.nz  # type: ignore[attr-defined]
        fn = self._fn  # type: ignore[attr-defined]
        st, sx, gd, gz, gx, gn, ci = self.ME_NAMES
        c = self._c

        def at(buf: Any, offset: int, n: int) -> tuple[Any, ...]:
            return (c, ctypes.byref(buf, 8 * offset), ctypes.c_size_t(n))

        calls = {"time": RawCall(fn(st), (c, t), st)}
        if nx:
            calls["states"] = RawCall(fn(sx), at(x, x_off, nx), sx)
            calls["derivatives"] = RawCall(fn(gd), at(dx, x_off, nx), gd)
            calls["get_states"] = RawCall(fn(gx), at(x, x_off, nx), gx)
        if nz:
            calls["indicators"] = RawCall(fn(gz), at(z, z_off, nz), gz)
        self._enter, self._terminate = self.BOOL(), self.BOOL()
        calls["completed"] = RawCall(fn(ci), (c, self.BOOL(0), ctypes.byref(self._enter),
                                              ctypes.byref(self._terminate)), ci)
        return calls

    def _step_call(self) -> RawCall:
        # a member is never stepped on its own: the group integrates it
        return RawCall(None, (), "")

    def completed(self, call: RawCall) -> tuple[bool, bool]:
        fn, args, name = call
        status = fn(*args)
        if status > 1:
            raise self.failure(name, status)  # type: ignore[attr-defined]
        return bool(self._enter.value), bool(self._terminate.value)

    def nominals(self, n: int) -> list[float]:
        buf = (ctypes.c_double * max(1, n))()
        if n:
            fn = self._fn(self.ME_NAMES[5])  # type: ignore[attr-defined]
            status = fn(self._c, buf, ctypes.c_size_t(n))
            if status > 1:
                raise self.failure(self.ME_NAMES[5], status)  # type: ignore[attr-defined]
        return [x if math.isfinite(x) and x > 0 else 1.0 for x in buf[:n]]

    def enter_event_mode(self) -> None:
        self._call("enterEventMode")  # type: ignore[attr-defined]

    def enter_continuous_time_mode(self) -> None:
        self._call("enterContinuousTimeMode")  # type: ignore[attr-defined]


class _Me2Member(_MemberMixin, Fmi2Slave):
    ME_NAMES = ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
                "fmi2GetEventIndicators", "fmi2GetContinuousStates",
                "fmi2GetNominalsOfContinuousStates", "fmi2CompletedIntegratorStep")

    def instantiate(self, start: float, stop: float) -> None:
        from fmpy.fmi2 import FMU2Model

        from ftcosim.master.slaves import _LIVE, _shared_callbacks, pointer_arg

        self._load(FMU2Model)
        self._callbacks = _shared_callbacks()
        _LIVE[self.name] = self
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            raise self.failure("fmi2Instantiate (ModelExchange)", "failed") from None
        self._instantiated = True
        self._c = pointer_arg(self._fmu.component)
        self._call("setupExperiment", None, start, stop)

    def new_discrete_states(self) -> tuple[Any, ...]:
        return self._call("newDiscreteStates")


class _Me3Member(_MemberMixin, Fmi3Slave):
    ME_NAMES = ("fmi3SetTime", "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives",
                "fmi3GetEventIndicators", "fmi3GetContinuousStates",
                "fmi3GetNominalsOfContinuousStates", "fmi3CompletedIntegratorStep")
    BOOL = ctypes.c_bool

    def instantiate(self, start: float, stop: float) -> None:
        from fmpy.fmi3 import FMU3Model

        from ftcosim.master.slaves import pointer_arg

        self._load(FMU3Model)
        try:
            self._fmu.instantiate(loggingOn=True, logMessage=self._log)
        except Exception:
            raise self.failure("fmi3InstantiateModelExchange", "failed") from None
        self._instantiated = True
        self._c = pointer_arg(self._fmu.component)
        self._start = start
        self._stop = stop if math.isfinite(stop) else None

    def new_discrete_states(self) -> tuple[Any, ...]:
        return self._call("updateDiscreteStates")


def member(name: str, path: Path, md: ModelDescription) -> Any:
    cls = _Me3Member if md.fmiVersion.startswith("3.") else _Me2Member
    m = cls(name, path, md)
    m.nx = int(md.numberOfContinuousStates or 0)
    m.nz = int(md.numberOfEventIndicators or 0)
    return m
