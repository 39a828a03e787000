"""Recording: chosen variables every n-th communication point, into a preallocated array.

Real outputs are copied from the buffers the algorithm has just read (no extra FMI call);
other variables (inputs, locals, Integer/Boolean outputs) cost one extra get per component
and type per recorded point.
Files: a CSV with a quoted header and time first (FMI cross-check rules) and a JSON with
the resolved scenario, versions, wall time and final status.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master.system import NonFinite, System

__all__ = ["Recorder", "Result", "read_csv", "write_csv", "write_json"]


@dataclass
class Result:
    """Results of a run. ``data`` is a structured array with ``time`` first."""

    data: np.ndarray
    status: str
    meta: dict[str, Any] = field(default_factory=dict)
    csv_path: Path | None = None
    json_path: Path | None = None

    @property
    def names(self) -> list[str]:
        return list(self.data.dtype.names or ())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]


class Recorder:
    def __init__(self, system: System, n_steps: int, every: int):
        self.every = every
        self.names = ["time"] + [p.name for p in system.wiring.record]
        rows = n_steps // every + 2
        self.buf = np.empty((rows, len(self.names)), dtype=float)
        self.n = 0
        self._plan: list[tuple[Any, np.ndarray, np.ndarray]] = []
        self._extra: list[tuple[Any, str, list[int], list[str], np.ndarray]] = []
        self.sync: Any = None
        """``sync(node, j)`` sets a node's changed inputs before its values are read."""
        nodes = {n.name: n for n in system.nodes}
        by_node: dict[str, tuple[list[int], list[int]]] = {}
        extra: dict[tuple[str, str], tuple[list[int], list[int]]] = {}
        names: dict[tuple[str, str], list[str]] = {}
        for col, port in enumerate(system.wiring.record, start=1):
            node = nodes[port.component]
            if port.var.name in node.out_names:
                idx, cols = by_node.setdefault(port.component, ([], []))
                idx.append(node.out_names.index(port.var.name))
            else:
                kind = "Integer" if port.var.type == "Enumeration" else port.var.type
                idx, cols = extra.setdefault((port.component, kind), ([], []))
                idx.append(port.var.valueReference)
                names.setdefault((port.component, kind), []).append(port.var.name)
            cols.append(col)
        self._views: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for comp, (idx, cols) in by_node.items():
            node = nodes[comp]
            self._plan.append((node, np.array(idx), np.array(cols)))
        for (comp, kind), (vrs, cols) in extra.items():
            self._extra.append((nodes[comp], kind, vrs, names[(comp, kind)], np.array(cols)))

    def bind(self) -> None:
        """Take numpy views of the output buffers (they exist once the slaves are bound)."""
        self._views = [(np.ctypeslib.as_array(node.slave.out_buf), idx, cols)
                       for node, idx, cols in self._plan]

    def sample(self, k: int, t: float, final: bool = False) -> None:
        if k % self.every and not final:
            return
        if self.n and self.buf[self.n - 1, 0] == t:
            return
        row = self.buf[self.n]
        row[0] = t
        for view, idx, cols in self._views:
            row[cols] = view[idx]
        for node, kind, vrs, var_names, cols in self._extra:
            if self.sync is not None:
                self.sync(node, k)
            values = node.slave.get_typed(kind, vrs)
            if kind == "Real" and not all(math.isfinite(v) for v in values):
                raise NonFinite(node, [n for n, v in zip(var_names, values)
                                       if not math.isfinite(v)])
            row[cols] = values
        self.n += 1

    def array(self) -> np.ndarray:
        dtype = np.dtype([(n, "f8") for n in self.names])
        return np.ascontiguousarray(self.buf[: self.n]).view(dtype).reshape(-1)


def write_csv(path: Path, data: np.ndarray) -> None:
    names = data.dtype.names or ()
    header = ",".join('"' + n.replace('"', '""') + '"' for n in names)
    plain = data.view("f8").reshape(len(data), len(names)) if len(data) else \
        np.empty((0, len(names)))
    # %.17g round-trips every double, so reruns are bit-identical and readers lose nothing.
    np.savetxt(path, plain, fmt="%.17g", delimiter=",", header=header, comments="")


def read_csv(path: str | Path) -> np.ndarray:
    """A result CSV read back as the structured array :func:`write_csv` wrote."""
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        names = next(csv.reader(fh))
    plain = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return np.ascontiguousarray(plain).view(np.dtype([(n, "f8") for n in names])).reshape(-1)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def write_json(path: Path, meta: dict[str, Any]) -> None:
    path.write_text(json.dumps(_jsonable(meta), indent=2) + "\n", encoding="utf-8")
