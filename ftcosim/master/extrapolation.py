"""Polynomial extrapolation of a producer's past communication-point outputs.

Our FMUs, like most, cannot interpolate inputs (``canInterpolateInputs = false``): an
input is held constant over a step. The constant handed to the FMU is therefore the
step-average of the extrapolation polynomial: an FMU that integrates its input over the
step then integrates the polynomial exactly (order 1 is exact for a linear signal, order 2
for a quadratic one). The polynomial's value at the step's end is the prediction that the
adaptive step control compares with the producer's actual output (:mod:`stepcontrol`).

Times are integer indices on the master's grid (``t = t0 + n h_min``), so the Lagrange
weights are computed as exact fractions of those integers and rounded once.
"""
from __future__ import annotations

from collections import deque
from fractions import Fraction
from functools import lru_cache

__all__ = ["MAX_ORDER", "History", "weights"]

MAX_ORDER = 2


def _poly_mul(a: list[Fraction], b: list[Fraction]) -> list[Fraction]:
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


@lru_cache(maxsize=4096)
def weights(offsets: tuple[int, ...], length: int) -> tuple[tuple[float, ...],
                                                            tuple[float, ...]]:
    """Lagrange weights of the points at ``offsets`` (grid units, relative to the step's
    start) for the polynomial's average over ``[0, length]`` and its value at ``length``.

    ``sum(w * y)`` over the points' values gives either; one point gives a hold.
    """
    if len(set(offsets)) != len(offsets) or length <= 0:
        raise ValueError(f"extrapolation needs distinct points and a step > 0: "
                         f"{offsets}, {length}")
    avg, end = [], []
    for j, xj in enumerate(offsets):
        basis = [Fraction(1)]
        for i, xi in enumerate(offsets):
            if i != j:
                # (x - xi) / (xj - xi) as coefficients in increasing powers of x
                basis = _poly_mul(basis, [Fraction(-xi, xj - xi), Fraction(1, xj - xi)])
        integral = sum(c * Fraction(length) ** (p + 1) / (p + 1) for p, c in enumerate(basis))
        avg.append(float(integral / length))
        end.append(float(sum(c * Fraction(length) ** p for p, c in enumerate(basis))))
    return tuple(avg), tuple(end)


class History:
    """A producer's last published outputs: ``(grid index, values)``, newest last."""

    def __init__(self, depth: int = MAX_ORDER + 1):
        self.points: deque[tuple[int, tuple[float, ...]]] = deque(maxlen=depth)

    def push(self, n: int, values: tuple[float, ...]) -> None:
        if self.points and self.points[-1][0] == n:
            self.points[-1] = (n, values)  # republished at the same point (a refresh)
        else:
            self.points.append((n, values))

    def restart(self) -> None:
        """Forget all but the newest point (after a discontinuity: an event time)."""
        while len(self.points) > 1:
            self.points.popleft()

    def coefficients(self, order: int, start: int, length: int
                     ) -> tuple[list[tuple[float, ...]], tuple[float, ...], tuple[float, ...]]:
        """(values of the points used, average weights, end weights) for a step
        ``[start, start + length]`` with at most ``order`` (fewer while the history is
        short)."""
        used = list(self.points)[-(order + 1):]
        offsets = tuple(n - start for n, _ in used)
        avg, end = weights(offsets, length)
        return [v for _, v in used], avg, end
