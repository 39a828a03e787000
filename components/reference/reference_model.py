"""Reference trajectory: yd_i = offset_i + amp_i sin(omega_i t + phase_i), analytic derivatives.

Pure functions, no FMI. ``reference`` works on arrays of times (analysis, plots);
``reference_scalar`` is its plain-float twin for the FMU hot path (numpy's per-call
overhead on 2-element arrays exceeds the arithmetic). Tests check one against the other.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ReferenceParams", "reference", "reference_scalar"]


@dataclass(frozen=True)
class ReferenceParams:
    """Per-joint sine parameters; the default gives yd = (sin t, cos t) (Section 4.1)."""

    amp: tuple[float, ...] = (1.0, 1.0)
    omega: tuple[float, ...] = (1.0, 1.0)
    phase: tuple[float, ...] = (0.0, math.pi / 2)
    offset: tuple[float, ...] = (0.0, 0.0)

    def problems(self) -> list[str]:
        """Every rule the parameters break, one message each (empty when valid)."""
        found = []
        for name in ("amp", "omega", "phase", "offset"):
            for i, value in enumerate(getattr(self, name), start=1):
                if not math.isfinite(value):
                    found.append(f"parameter {name}[{i}] = {value!r} must be finite")
        lengths = {len(getattr(self, n)) for n in ("amp", "omega", "phase", "offset")}
        if len(lengths) != 1:
            found.append("parameters amp, omega, phase and offset must have one entry per joint")
        return found

    def check(self) -> None:
        """Raise ValueError naming every parameter that breaks its rule."""
        found = self.problems()
        if found:
            raise ValueError("; ".join(found))


def reference(t: float | np.ndarray, p: ReferenceParams) -> tuple[np.ndarray, ...]:
    """(yd, dyd, ddyd) at time(s) t; each has shape (joints,) or (joints, len(t))."""
    t = np.asarray(t, dtype=float)
    shape = (-1,) + (1,) * t.ndim
    amp, omega, phase, offset = (np.asarray(x, dtype=float).reshape(shape)
                                 for x in (p.amp, p.omega, p.phase, p.offset))
    arg = omega * t + phase
    s, c = np.sin(arg), np.cos(arg)
    return offset + amp * s, amp * omega * c, -amp * omega * omega * s


def reference_scalar(t: float, p: ReferenceParams) -> tuple[list[float], list[float],
                                                             list[float]]:
    """:func:`reference` at one time, as lists of plain floats."""
    yd, dyd, ddyd = [], [], []
    for a, w, ph, off in zip(p.amp, p.omega, p.phase, p.offset):
        arg = w * t + ph
        s, c = math.sin(arg), math.cos(arg)
        yd.append(off + a * s)
        dyd.append(a * w * c)
        ddyd.append(-a * w * w * s)
    return yd, dyd, ddyd
