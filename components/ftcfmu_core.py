"""What every component FMU does the same way, whatever the FMI version.

Pure Python (no pythonfmu import), so the FMI 2.0 layer (``ftcfmu_support``, pythonfmu)
and the FMI 3.0 layer (``ftcfmu3_support``, pythonfmu3) bundle this one file and share
it byte for byte when FMUs of both kinds live in one process (one ``sys.modules``).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

__all__ = ["SlaveCore", "StepFailure", "PY_TYPES", "rk4_steps", "substeps"]

#: Python type each interface-table type is stored as.
PY_TYPES: dict[str, type] = {"Real": float, "Integer": int, "Enumeration": int,
                             "Boolean": bool, "String": str}


class StepFailure(ArithmeticError):
    """A step cannot produce a valid result (non-finite input or state).

    pythonfmu 0.7.0 (and pythonfmu3) turn every Python exception into Fatal and drop the
    instance, so :meth:`SlaveCore.do_step` catches this one, logs it with Error status
    and returns False, which they report as Discard: the master stops with the message
    and can still free the instance.
    """


def substeps(h: float, h_max: float) -> int:
    """Number of equal substeps no longer than ``h_max`` (tolerating rounding of h/h_max)."""
    return max(1, math.ceil(h / h_max - 1e-9))


def rk4_steps(f: Callable[[float, list[float]], list[float]], t: float, x: list[float],
              h: float, n: int) -> list[float]:
    """Classic fourth-order Runge-Kutta, ``n`` equal substeps over [t, t + h].

    Hand-written because a communication step is a few substeps on a 4-state system:
    a scipy solver call costs more than the whole step budget. Substep times are
    ``t + k * (h / n)``, not a running sum.
    """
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


class SlaveCore:
    """Values, lazy outputs, the step template, checks and FMU state of a component.

    Values live in ``self.values`` keyed by FMI name. Setting an input or parameter
    marks the outputs stale; reading an output first calls :meth:`update_outputs`
    when stale, which is how direct feedthrough outputs are valid right after an
    input is set. Components override :meth:`step` (the model's work over
    [t, t + h]), :meth:`update_outputs`, :meth:`check` and
    :meth:`extra_state` / :meth:`restore_extra_state`. The FMI layer mixes this in
    before its slave base class and sets ``STATUS`` to its status enumeration.
    """

    interface: ModuleType  # set by the component
    STATUS: Any  # Fmi2Status or Fmi3Status, set by the FMI layer

    def _init_core(self, itf: ModuleType) -> dict[str, Any]:
        """Set name, description and start time from ``itf``; return the experiment."""
        self.modelName = itf.MODEL_NAME
        self.description = itf.DESCRIPTION
        exp = itf.DEFAULT_EXPERIMENT
        self.time = float(exp["start"])
        self.values: dict[str, Any] = {}
        self._stale = True
        self._warned: set[str] = set()
        return exp

    def _accessors(self, row: dict[str, Any]) -> tuple[Callable[[], Any],
                                                       Callable[[Any], None] | None]:
        """Store the row's start value; return its getter and setter (None for outputs)."""
        name, causality = row["name"], row["causality"]
        cast = PY_TYPES[row["type"]]
        values = self.values
        values[name] = cast(row.get("start", cast()))

        if causality == "output":
            def getter() -> Any:
                if self._stale:
                    self._refresh()
                return values[name]
            return getter, None

        def plain_getter() -> Any:
            return values[name]

        def setter(value: Any) -> None:
            values[name] = cast(value)
            self._stale = True
        return plain_getter, setter

    def _refresh(self) -> None:
        self._stale = False
        self.update_outputs()

    # -- helpers for components ------------------------------------------------------
    def vec(self, names: Sequence[str]) -> list[float]:
        """Values of several variables, in order."""
        values = self.values
        return [values[n] for n in names]

    def put(self, names: Sequence[str], data: Sequence[Any]) -> None:
        """Store computed outputs (does not mark them stale)."""
        values = self.values
        for n, x in zip(names, data):
            values[n] = x

    def warn_once(self, key: str, msg: str) -> None:
        """Log ``msg`` with Warning status the first time ``key`` is seen."""
        if key not in self._warned:
            self._warned.add(key)
            self.log(msg, self.STATUS.warning)

    def refuse(self, problems: Sequence[str]) -> None:
        """Raise one ValueError listing every parameter problem (none: return)."""
        if problems:
            raise ValueError(f"{self.modelName}: {len(problems)} invalid parameter(s): "
                             + "; ".join(problems))

    def require_finite(self, what: str, data: Sequence[float]) -> None:
        """Raise StepFailure naming ``what`` if any entry is NaN or Inf."""
        for x in data:
            if not math.isfinite(x):
                raise StepFailure(f"{self.modelName} at t = {self.time!r}: {what} is not "
                                  f"finite ({list(data)!r})")

    # -- the step: template method over the component's step() ----------------------
    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            self.step(current_time, step_size)
        except StepFailure as exc:
            self.log(str(exc), self.STATUS.error)
            return False
        self.time = current_time + step_size
        self._stale = True
        return True

    def step(self, current_time: float, step_size: float) -> None:
        """Advance the model from ``current_time`` over ``step_size``."""
        raise NotImplementedError

    # -- hooks -------------------------------------------------------------------------
    def update_outputs(self) -> None:
        """Compute outputs from the current inputs and state (default: nothing)."""

    def check(self) -> None:
        """Raise ValueError naming the parameter and its value when one breaks its rule."""

    def extra_state(self) -> dict[str, Any]:
        """Internal state beyond the FMI variables, as JSON-able data."""
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`."""

    def exit_initialization_mode(self) -> None:
        self.check()
        self._refresh()

    # -- FMU state: FMI variables plus the component's internal state -----------------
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
