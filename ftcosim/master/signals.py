"""Signal sources for unconnected inputs: constant, sine, step, ramp, table (CSV, linear).

Each source is a small callable ``f(t) -> float``. The master samples it at the start of
every communication step (inputs are held constant over a step). :func:`on_grid` gives a
source's values on a stretch of the time grid ``t_j = t0 + j*h`` at once, bit-identical to
calling it point by point: the stepper fills its signal tables with it a block of steps at
a time instead of calling every source at every step.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Constant", "Sine", "Step", "Ramp", "Table", "make_sources", "on_grid",
           "read_table"]


@dataclass(frozen=True)
class Constant:
    value: float

    def __call__(self, t: float) -> float:
        return self.value


@dataclass(frozen=True)
class Sine:
    """``offset + amplitude * sin(omega * t + phase)``."""

    amplitude: float
    omega: float = 1.0
    phase: float = 0.0
    offset: float = 0.0

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(self.omega * t + self.phase)


@dataclass(frozen=True)
class Step:
    """``before`` for t < time, ``after`` from t >= time."""

    time: float
    after: float
    before: float = 0.0

    def __call__(self, t: float) -> float:
        return self.after if t >= self.time else self.before


@dataclass(frozen=True)
class Ramp:
    """``offset + slope * (t - start)`` between ``start`` and ``stop``, held outside."""

    slope: float
    start: float = 0.0
    offset: float = 0.0
    stop: float = math.inf

    def __call__(self, t: float) -> float:
        return self.offset + self.slope * (min(max(t, self.start), self.stop) - self.start)


class Table:
    """Linear interpolation in a (time, value) table; end values are held outside its range."""

    def __init__(self, times: np.ndarray, values: np.ndarray):
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))


def read_table(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a CSV whose first row is a header and first column is time (strictly increasing)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and any(cell.strip() for cell in r)]
    if len(rows) < 2:
        raise ValueError(f"table {path.name}: needs a header row and at least one data row")
    header = [h.strip() for h in rows[0]]
    for number, row in enumerate(rows[1:], start=1):
        if len(row) != len(header):
            raise ValueError(f"table {path.name}: every row must have {len(header)} columns "
                             f"(data row {number} has {len(row)})")
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:]], dtype=float)
    except ValueError as exc:
        raise ValueError(f"table {path.name}: non-numeric cell ({exc})") from None
    if not np.all(np.isfinite(data)):
        raise ValueError(f"table {path.name}: contains NaN or Inf")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"table {path.name}: time column must be strictly increasing")
    return header, data


def _pick(value: Any, i: int, n: int) -> Any:
    if isinstance(value, list):
        if len(value) != n:
            raise ValueError(f"list has {len(value)} entries, the target has {n} elements")
        return value[i]
    return value


def make_sources(kind: str, params: dict[str, Any], n: int) -> list[Any]:
    """One source per element of an ``n``-element target; a list parameter gives one per element.

    Raises ValueError with a message fit for a scenario problem.
    """
    if kind == "table":
        header, data = read_table(Path(params["file"]))
        column = params.get("column", header[1] if len(header) > 1 else None)
        cols = []
        for i in range(n):
            col = _pick(column, i, n)
            if isinstance(col, int) and not isinstance(col, bool):
                if not 1 <= col < len(header):
                    raise ValueError(f"table column index {col} out of range 1..{len(header) - 1}")
                cols.append(col)
            elif isinstance(col, str) and col in header[1:]:
                cols.append(header.index(col, 1))  # a value column, even if named as time
            else:
                raise ValueError(f"table column {col!r} not in {header[1:]}")
        if n > 1 and not isinstance(column, list) and len(header) - 1 >= n:
            cols = list(range(1, n + 1)) if "column" not in params else cols
        return [Table(data[:, 0], data[:, c]) for c in cols]
    cls = {"constant": Constant, "sine": Sine, "step": Step, "ramp": Ramp}[kind]
    return [cls(**{k: float(_pick(v, i, n)) for k, v in params.items()}) for i in range(n)]


def on_grid(source: Any, t0: float, h: float, j0: int, n: int) -> list[float]:
    """``[source(t0 + j*h) for j in range(j0, j0 + n)]``, the same doubles, computed faster.

    The known sources evaluate their formula, written exactly as in ``__call__`` (same
    operations in the same order), over the points; a table interpolates all points in one
    ``np.interp`` call (the same arithmetic per point as a scalar call); anything else is
    called point by point.
    """
    ts = [t0 + j * h for j in range(j0, j0 + n)]
    kind = type(source)
    if kind is Sine:
        sin, a, w, p, o = math.sin, source.amplitude, source.omega, source.phase, source.offset
        return [o + a * sin(w * t + p) for t in ts]
    if kind is Constant:
        return [source.value] * n
    if kind is Step:
        at, after, before = source.time, source.after, source.before
        return [after if t >= at else before for t in ts]
    if kind is Ramp:
        slope, start, offset, stop = source.slope, source.start, source.offset, source.stop
        return [offset + slope * (min(max(t, start), stop) - start) for t in ts]
    if kind is Table:
        return np.interp(np.array(ts), source.times, source.values).tolist()
    return [float(source(t)) for t in ts]
