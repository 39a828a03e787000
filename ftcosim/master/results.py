"""Results of a run: the :class:`Result` type, the readers of result files, the JSON status file.

The JSON holds the resolved scenario, versions, wall time and status: written when the run
starts (status ``running``, room reserved) and rewritten in place when it ends.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master.rawfile import RawFile, file_error

__all__ = ["JSON_RESERVE", "NPY_HEADER_LIMIT", "Result", "StatusFile", "load_npy", "read_csv",
           "read_result", "write_json"]

#: Spaces reserved after the JSON written at start, so the final JSON fits in place.
JSON_RESERVE = 8192


class Result:
    """Results of a run. ``data`` is a structured array with ``time`` first.

    When the run was not kept in memory (``run(..., keep_data=False)``), ``data`` is read
    back from the result file on first use.
    """

    def __init__(self, data: np.ndarray | None, status: str,
                 meta: dict[str, Any] | None = None, csv_path: Path | None = None,
                 json_path: Path | None = None, *,
                 loader: Callable[[], np.ndarray] | None = None,
                 paths: dict[str, Path] | None = None):
        self._data = data
        self._loader = loader
        self.status = status
        self.meta: dict[str, Any] = {} if meta is None else meta
        self.csv_path = csv_path
        self.json_path = json_path
        self.paths: dict[str, Path] = dict(paths or {})
        """Result files by format (``csv``, ``npy``, ``npz``)."""

    @property
    def data(self) -> np.ndarray:
        if self._data is None:
            if self._loader is None:
                raise ValueError("this result holds no data")
            self._data = self._loader()
        return self._data

    @data.setter
    def data(self, value: np.ndarray) -> None:
        self._data = value

    @property
    def names(self) -> list[str]:
        return list(self.data.dtype.names or ())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def __repr__(self) -> str:
        rows = "?" if self._data is None else len(self._data)
        return f"Result(status={self.status!r}, rows={rows}, csv_path={self.csv_path!r})"


def read_csv(path: str | Path) -> np.ndarray:
    """A result CSV read back as the structured array :func:`write_csv` wrote."""
    import csv
    import warnings

    with open(path, newline="", encoding="utf-8") as fh:
        names = next(csv.reader(fh))
    with warnings.catch_warnings():  # a result of no rows is one, not a problem to warn of
        warnings.filterwarnings("ignore", "loadtxt: input contained no data", UserWarning)
        plain = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    if plain.size == 0:
        plain = np.empty((0, len(names)))
    return np.ascontiguousarray(plain).view(np.dtype([(n, "f8") for n in names])).reshape(-1)


#: numpy refuses ``.npy`` headers above 10 000 bytes unless told (a guard against untrusted
#: files); a result with some 400 columns or more has a longer one.
NPY_HEADER_LIMIT = 1 << 24


def load_npy(path: Path, mmap_mode: str | None = None) -> np.ndarray:
    return np.load(path, mmap_mode=mmap_mode, max_header_size=NPY_HEADER_LIMIT)


def read_result(path: str | Path) -> np.ndarray:
    """A result file (``.csv``, ``.npy`` or ``.npz``) as a structured array, time first."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return load_npy(path)
    if suffix == ".npz":
        with np.load(path) as npz:
            names = list(npz.files)
            columns = [npz[n] for n in names]
        out = np.empty(len(columns[0]) if columns else 0,
                       dtype=np.dtype([(n, "f8") for n in names]))
        for name, col in zip(names, columns):
            out[name] = col
        return out
    return read_csv(path)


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


class StatusFile:
    """The run's JSON: written at start with room reserved, rewritten in place at the end.

    The final text overwrites the blocks the first one reserved (trailing spaces are valid
    JSON), so finalising a run on a full disk still succeeds unless the final text outgrows
    the reserve.
    """

    def __init__(self, path: Path, meta: dict[str, Any]):
        self.path = Path(path)
        text = json.dumps(_jsonable(meta), indent=2) + "\n"
        data = text.encode("utf-8") + b" " * JSON_RESERVE + b"\n"
        self._size = len(text.encode("utf-8"))
        f = RawFile(self.path)
        try:
            f.append(data)
        finally:
            f.close()

    def update(self, meta: dict[str, Any]) -> None:
        """Rewrite the JSON in place during the run (``running``, the last time written);
        padded with spaces over the previous text, so the file stays valid JSON throughout."""
        data = (json.dumps(_jsonable(meta), indent=2) + "\n").encode("utf-8")
        data += b" " * max(0, self._size - len(data))
        try:
            fd = os.open(self.path, os.O_WRONLY)
        except OSError as exc:
            raise file_error(self.path, exc) from None
        try:
            os.pwrite(fd, data, 0)
        except OSError as exc:
            raise file_error(self.path, exc) from None
        finally:
            os.close(fd)
        self._size = len(data)

    def finalise(self, meta: dict[str, Any]) -> None:
        data = (json.dumps(_jsonable(meta), indent=2) + "\n").encode("utf-8")
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o666)
        except OSError as exc:
            raise file_error(self.path, exc) from None
        try:
            done = 0
            while done < len(data):
                done += os.pwrite(fd, data[done:], done)
            os.ftruncate(fd, len(data))
        except OSError as exc:
            raise file_error(self.path, exc) from None
        finally:
            os.close(fd)
