"""Timed events: override, bias or scale a variable's exchanged value from t1 to t2.

Times are converted once to integer communication-point indices, so an event acts on
exactly the points ``t_j = t0 + j*h`` with ``t1 <= t_j < t2`` (rounding tolerance 1e-9 h).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

__all__ = ["NEVER", "Event", "to_index"]

#: The index of an infinite time (an event window open at one end): beyond any grid.
NEVER = 2**62


def to_index(t: float, t0: float, h: float) -> int:
    """Smallest j with ``t0 + j*h >= t`` (up to 1e-9 h); infinities map to +-NEVER."""
    if math.isinf(t):
        return -NEVER if t < 0 else NEVER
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

    def regridded(self, ratio: int) -> Event:
        """The same window on a grid ``ratio`` times finer (open ends stay open)."""
        def scale(j: int) -> int:
            return j if abs(j) >= NEVER else j * ratio

        return replace(self, j_start=scale(self.j_start), j_stop=scale(self.j_stop))

    def active(self, j: int) -> bool:
        return self.j_start <= j < self.j_stop

    def apply(self, x: float) -> float:
        if self.action == "override":
            return self.value
        if self.action == "bias":
            return x + self.value
        return x * self.value
