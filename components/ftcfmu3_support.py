"""FMI 3.0 twin of ``ftcfmu_support``: the same ``InterfaceSlave`` API over pythonfmu3.

A component wrapper written for ``ftcfmu_support`` (values dict, ``step``,
``update_outputs``, ``check``, ``extra_state``) runs unchanged on top of this class; the
FMI 3 build (``ftcosim.build3``) only rewrites its import line. The module has its own
name because FMI 2 and FMI 3 FMUs may share one process and so one ``sys.modules``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

from pythonfmu3 import (
    Boolean,
    DefaultExperiment,
    Enumeration,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Status,
    Fmi3Variability,
    Int32,
    String,
)

__all__ = ["InterfaceSlave", "StepFailure", "rk4_steps", "substeps", "Fmi2Status",
           "Fmi3Slave", "Fmi3Status"]

# Wrappers log with ``Fmi2Status.warning`` etc.; the member names are the same in FMI 3.
Fmi2Status = Fmi3Status


class StepFailure(ArithmeticError):
    """A step cannot produce a valid result (non-finite input or state).

    :meth:`InterfaceSlave.do_step` logs it with Error status and returns False, which
    pythonfmu3 reports as fmi3Discard, so the master can stop with the message.
    """


class _Enumeration(Enumeration):
    """pythonfmu3 0.3.4's ``Enumeration`` is not ``Arrayable``: its ``get_int64`` and
    ``set_int64`` read ``dimensions`` and call ``size()``, which it lacks (AttributeError on
    every access). A scalar enumeration has no dimensions and size 1."""

    dimensions: list = []

    def size(self, _vars: Any) -> int:
        return 1


_PY_TYPES: dict[str, type] = {"Real": float, "Integer": int, "Enumeration": int,
                              "Boolean": bool, "String": str}
# FMI 2 Integer is 32 bit; an FMI 2 Enumeration is an FMI 3 Enumeration (Int64 access).
_FMI_TYPES: dict[str, type] = {"Real": Float64, "Integer": Int32, "Enumeration": _Enumeration,
                               "Boolean": Boolean, "String": String}


def substeps(h: float, h_max: float) -> int:
    """Number of equal substeps no longer than ``h_max`` (tolerating rounding of h/h_max)."""
    return max(1, math.ceil(h / h_max - 1e-9))


def rk4_steps(f: Callable[[float, list[float]], list[float]], t: float, x: list[float],
              h: float, n: int) -> list[float]:
    """Classic RK4, ``n`` equal substeps over [t, t + h] (same arithmetic as ftcfmu_support)."""
    dt = h / n
    for k in range(n):
        tk = t + k * dt
        k1 = f(tk, x)
        x2 = [xi + 0.5 * dt * ki for xi, ki in zip(x, k1)]
        k2 = f(tk + 0.5 * dt, x2)
        x3 = [xi + 0.5 * dt * ki for xi, ki in zip(x, k2)]
        k3 = f(tk + 0.5 * dt, x3)
        x4 = [xi + dt * ki for xi, ki in zip(x, k3)]
        k4 = f(tk + dt, x4)
        x = [xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d)
             for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
    return x


class InterfaceSlave(Fmi3Slave):
    """An ``Fmi3Slave`` whose variables come from ``interface.VARIABLES``.

    Value reference 0 is the independent variable ``time``; the table's rows follow in
    order. Everything else behaves as ``ftcfmu_support.InterfaceSlave``.
    """

    interface: ModuleType  # set by the subclass

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        itf = self.interface
        self.modelName = itf.MODEL_NAME
        self.description = itf.DESCRIPTION
        exp = itf.DEFAULT_EXPERIMENT
        self.default_experiment = DefaultExperiment(
            start_time=exp["start"], stop_time=exp["stop"], step_size=exp["step"])
        self.time = float(exp["start"])
        self.values: dict[str, Any] = {}
        self._stale = True
        self._warned: set[str] = set()
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=lambda: self.time), nested=False)
        for row in itf.VARIABLES:
            self._register_row(row)

    def _register_row(self, row: dict[str, Any]) -> None:
        name, causality = row["name"], row["causality"]
        cast = _PY_TYPES[row["type"]]
        self.values[name] = cast(row.get("start", cast()))
        values = self.values

        if causality == "output":
            def getter() -> Any:
                if self._stale:
                    self._refresh()
                return values[name]
        else:
            def getter() -> Any:
                return values[name]

        def setter(value: Any) -> None:
            values[name] = cast(value)
            self._stale = True

        kwargs: dict[str, Any] = {}
        if row["type"] == "Enumeration":
            kwargs["declared_type"] = row["declared_type"]
        var = _FMI_TYPES[row["type"]](
            name, causality=Fmi3Causality[causality],
            variability=Fmi3Variability[row["variability"]],
            description=row.get("description"), getter=getter,
            setter=None if causality == "output" else setter, **kwargs)
        self.register_variable(var, nested=False)

    def _refresh(self) -> None:
        self._stale = False
        self.update_outputs()

    # -- helpers for subclasses ------------------------------------------------
    def vec(self, names: Sequence[str]) -> list[float]:
        values = self.values
        return [values[n] for n in names]

    def put(self, names: Sequence[str], data: Sequence[Any]) -> None:
        values = self.values
        for n, x in zip(names, data):
            values[n] = x

    def warn_once(self, key: str, msg: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.log(msg, Fmi3Status.warning)

    def require_finite(self, what: str, data: Sequence[float]) -> None:
        for x in data:
            if not math.isfinite(x):
                raise StepFailure(f"{self.modelName} at t = {self.time!r}: {what} is not "
                                 f"finite ({list(data)!r})")

    # -- the step -------------------------------------------------------------------
    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            self.step(current_time, step_size)
        except StepFailure as exc:
            self.log(str(exc), Fmi3Status.error)
            return False
        self.time = current_time + step_size
        self._stale = True
        return True

    def step(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    # -- hooks -------------------------------------------------------------------
    def update_outputs(self) -> None:
        """Compute outputs from the current inputs and state (default: nothing)."""

    def check(self) -> None:
        """Raise ValueError naming the parameter and its value when one breaks its rule."""

    def extra_state(self) -> dict[str, Any]:
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`."""

    # pythonfmu3 passes only the start time (FMI 3 has no fmi3SetupExperiment).
    def setup_experiment(self, start_time: float, *_: Any) -> None:
        self.time = float(start_time)

    def exit_initialization_mode(self) -> None:
        self.check()
        self._refresh()

    # -- FMU state ----------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"values": dict(self.values), "time": self.time, "stale": self._stale,
                "warned": sorted(self._warned), "extra": self.extra_state()}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self.values.clear()
        self.values.update(state["values"])
        self.time = state["time"]
        self._stale = state["stale"]
        self._warned = set(state["warned"])
        self.restore_extra_state(state["extra"])
