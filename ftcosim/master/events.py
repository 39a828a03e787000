"""Timed events: override, bias or scale a variable's exchanged value from t1 to t2.

Times are converted once to integer communication-point indices, so an event acts on
exactly the points ``t_j = t0 + j*h`` with ``t1 <= t_j < t2`` (rounding tolerance 1e-9 h).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Event", "to_index"]


def to_index(t: float, t0: float, h: float) -> int:
    """Smallest j with ``t0 + j*h >= t`` (up to 1e-9 h); infinities map to huge indices."""
    if math.isinf(t):
        return -(2**62) if t < 0 else 2**62
    return math.ceil((t - t0) / h - 1e-9)


@dataclass(frozen=True)
class Event:
    component: str
    variable: str
    index: int
    """Position of the variable in the component's input or output buffer."""
    is_input: bool
    action: str
    value: float
    j_start: int
    j_stop: int
    is_parameter: bool = False
    """A tunable parameter: set before the steps k with j_start <= k < j_stop, then restored."""

    def active(self, j: int) -> bool:
        return self.j_start <= j < self.j_stop

    def apply(self, x: float) -> float:
        if self.action == "override":
            return self.value
        if self.action == "bias":
            return x + self.value
        return x * self.value
