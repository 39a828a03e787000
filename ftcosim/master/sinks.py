"""Sinks of result rows: CSV, NPY and NPZ files, their threaded and process writers, the choice.

Files (``<stem>`` = the scenario's file name without suffix):

* ``csv`` (default): a quoted header, time first (FMI cross-check rules), every double in
  the shortest text that reads back to it (Python's ``repr``: ``0.003``, not
  ``0.0030000000000000001``); each chunk is formatted in one batch and written at once, so a
  kill loses at most the last chunk; a failed write is cut back to the last complete row.
* ``npy``: one structured array (the dtype of :attr:`Result.data`), its header rewritten
  after every chunk, so the file loads with ``numpy.load`` at any time during the run.
* ``npz``: streamed as ``npy``, packed at the end into one array per column
  (``numpy.load(path)["plant.q[1]"]``); ``<stem>.npy`` is removed once packed.

Every write error (disk full, file size limit) is a :class:`ResultWriteError` naming the
file.
"""
from __future__ import annotations

import os
import queue
import threading
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master.rawfile import RawFile, ResultWriteError, file_error
from ftcosim.master.results import load_npy

__all__ = ["AUTO_PROCESS_VALUES", "CsvSink", "NpySink", "NpzSink", "ProcessCsvSink",
           "ThreadedSink", "WRITERS", "choose_writer", "open_sinks", "write_csv"]


class CsvSink:
    """The result CSV: a quoted header line, then ``,``-separated rows of each value's
    ``repr`` (the shortest text that reads back to the same double: ``0.003``, ``1e-05``,
    ``nan``, ``-inf``), chunk by chunk: the chunk's rows are formatted by one ``%``
    operation (``%r`` of Python floats). Names are encoded as UTF-8.
    """

    format = "csv"

    def __init__(self, path: Path, names: Sequence[str]):
        self.path = Path(path)
        self._file = RawFile(self.path)
        self._row = ",".join(["%r"] * len(names)) + "\n"
        header = ",".join('"' + n.replace('"', '""') + '"' for n in names) + "\n"
        self._file.append(header.encode("utf-8"))

    def write(self, block: np.ndarray) -> None:
        if len(block):
            text = (self._row * len(block)) % tuple(block.ravel().tolist())
            self._file.append(text.encode("ascii"), b"\n")

    def close(self) -> None:
        self._file.close()

    def abort(self) -> None:
        # nothing to cut: a failed append has cut the file back to its last complete row
        try:
            self._file.close()
        except OSError:
            pass


def _npy_header(dtype: np.dtype, rows: int, size: int | None = None) -> bytes:
    """A ``.npy`` header for ``rows`` records of ``dtype``, padded to ``size`` bytes."""
    descr = np.lib.format.dtype_to_descr(dtype)
    text = f"{{'descr': {descr!r}, 'fortran_order': False, 'shape': ({rows},), }}"
    try:
        raw = text.encode("latin1")
        versions = ((1, 0, 2), (2, 0, 4))
    except UnicodeEncodeError:
        raw = text.encode("utf-8")
        versions = ((3, 0, 4),)
    # Room for any row count: pad as if the shape had 20 digits, to a multiple of 64.
    room = len(raw) + 24
    for major, minor, width in versions:
        if size is None:
            total = 6 + 2 + width + room + 1
            total += -total % 64
        else:
            total = size
        body = total - (6 + 2 + width)
        if width == 2 and body >= 1 << 16:
            continue
        pad = body - len(raw) - 1
        if pad < 0:
            raise ValueError("npy header does not fit")
        length = body.to_bytes(width, "little")
        return b"\x93NUMPY" + bytes([major, minor]) + length + raw + b" " * pad + b"\n"
    raise ValueError("npy header too long")


class NpySink:
    """A structured ``.npy`` file, valid after every chunk (its header counts the rows)."""

    format = "npy"

    def __init__(self, path: Path, names: Sequence[str]):
        self.path = Path(path)
        self.dtype = np.dtype([(n, "<f8") for n in names])
        self.rows = 0
        self._file = RawFile(self.path)
        self._header = _npy_header(self.dtype, 0)
        self._file.append(self._header)

    def write(self, block: np.ndarray) -> None:
        if not len(block):
            return
        data = np.ascontiguousarray(block, dtype="<f8")
        try:
            self._file.append(memoryview(data), self.dtype.itemsize)
        finally:
            self.rows = (self._file.good - len(self._header)) // self.dtype.itemsize
        self._file.write_at(0, _npy_header(self.dtype, self.rows, len(self._header)))

    def close(self) -> None:
        self._file.close()

    def abort(self) -> None:
        good = max(0, self._file.good - len(self._header)) // self.dtype.itemsize
        self._file.good = len(self._header) + good * self.dtype.itemsize
        self._file.cut()
        try:
            self._file.write_at(0, _npy_header(self.dtype, good, len(self._header)))
        except OSError:
            pass
        try:
            self._file.close()
        except OSError:
            pass


class NpzSink(NpySink):
    """Streams ``<stem>.npy``, then packs it into ``<stem>.npz`` (one array per column)."""

    format = "npz"

    def __init__(self, path: Path, names: Sequence[str]):
        self.npz_path = Path(path)
        super().__init__(self.npz_path.with_suffix(".npy"), names)

    def close(self) -> None:
        super().close()
        data = load_npy(self.path, mmap_mode="r") if self.rows else \
            np.empty(0, dtype=self.dtype)
        part = self.npz_path.with_name(self.npz_path.name + ".part")
        try:
            with open(part, "wb") as fh:
                np.savez(fh, **{name: data[name] for name in self.dtype.names or ()})
            os.replace(part, self.npz_path)
        except OSError as exc:
            part.unlink(missing_ok=True)
            raise file_error(self.npz_path, exc) from None
        finally:
            del data
        self.path.unlink(missing_ok=True)


_SINKS: dict[str, type] = {"csv": CsvSink, "npy": NpySink, "npz": NpzSink}

#: The writer process's program (:mod:`ftcosim.master.csvwriter`), run as a script.
CSV_WRITER = Path(__file__).with_name("csvwriter.py")


class ProcessCsvSink:
    """The result CSV formatted and written by a separate Python process, in parallel.

    Formatting the text holds the GIL, so only another process takes it off the
    master's core: the header is written here (the file exists before any FMU is loaded),
    the rows go as raw doubles through a pipe to a small ``python -I -S`` process
    (:mod:`ftcosim.master.csvwriter`) that formats them exactly as :class:`CsvSink` does.
    A write error there comes back as a :class:`ResultWriteError` at the next block or at
    :meth:`close`; the file keeps its complete rows.
    """

    format = "csv"

    def __init__(self, path: Path, names: Sequence[str]):
        import subprocess
        import sys

        self.path = Path(path)
        header = CsvSink(self.path, names)
        header.close()
        self._ncols = len(names)
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-S", str(CSV_WRITER), str(self.path), str(self._ncols)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def _end(self, timeout: float | None = None) -> tuple[bytes, bytes]:
        """Close the pipe, let the writer write what it was sent and exit; its output."""
        import subprocess

        proc = self._proc
        try:
            proc.stdin.close()
        except OSError:  # a broken pipe: the writer has ended already
            pass
        proc.stdin = None  # closed: communicate() must not flush it (ValueError)
        try:
            return proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.communicate()

    def _failure(self, out: bytes, err: bytes) -> ResultWriteError:
        text = out.decode("utf-8", "replace").strip()
        if "\t" in text:
            code, message = text.split("\t", 1)
            exc = ResultWriteError(int(code), f"{self.path}: {message}")
        else:
            tail = err.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no output"]
            exc = ResultWriteError(5, f"{self.path}: the writer process failed "
                                      f"(exit {self._proc.returncode}): {tail[0]}")
        exc.filename = str(self.path)
        return exc

    def write(self, block: np.ndarray) -> None:
        if not len(block):
            return
        data = np.ascontiguousarray(block, dtype="<f8").tobytes()
        try:
            self._proc.stdin.write(len(data).to_bytes(8, "little"))
            self._proc.stdin.write(data)
            self._proc.stdin.flush()
        except OSError:
            raise self._failure(*self._end()) from None

    def close(self) -> None:
        out, err = self._end()
        if self._proc.returncode != 0:
            raise self._failure(out, err)

    def abort(self) -> None:
        """After a failure elsewhere: the writer still writes the rows it was sent."""
        self._end(timeout=60)


class ThreadedSink:
    """Runs another sink's formatting and writing in a background thread.

    Blocks are handed over through a short queue (the main thread waits when the writer
    falls 4 chunks behind). Formatting text holds the GIL, so this pays off only where the
    writing itself is slow (a network file system); an error of the writer is raised in
    the main thread at the next block or at :meth:`close`.
    """

    def __init__(self, sink: Any, depth: int = 4):
        self.sink = sink
        self.path = sink.path
        self.format = sink.format
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name=f"ftcosim-writer-{sink.path.name}",
                                        daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            block = self._queue.get()
            if block is None:
                return
            if self._error is None:
                try:
                    self.sink.write(block)
                except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                    self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def write(self, block: np.ndarray) -> None:
        self._raise()
        self._queue.put(block)

    def _stop(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def close(self) -> None:
        self._stop()
        self._raise()
        self.sink.close()

    def abort(self) -> None:
        self._stop()  # an error of the writer is dropped: abort follows another failure
        self.sink.abort()


WRITERS = ("inline", "thread", "process", "auto")
#: ``writer = "auto"`` formats the CSV in a separate process from this many values on
#: (about 0.15 s of ``repr`` formatting, against some 30 ms to start the process), when a
#: CPU is idle.
AUTO_PROCESS_VALUES = 200_000


def _running_now() -> float | None:
    """Tasks running or runnable on the machine this instant, this one included (Linux's
    ``/proc/loadavg``); None where there is no such file."""
    try:
        with open("/proc/loadavg", encoding="ascii") as fh:
            return float(fh.read().split()[3].split("/")[0])
    except (OSError, IndexError, ValueError):
        return None


def _idle_cpus() -> float:
    """CPUs this process may use minus those busy: the smaller of the load average of the
    last minute and the tasks runnable now. The load average alone lags: runs started one
    after the other (a benchmark, a script) count their own past minute as load and
    would flip between the writers; the instant count alone sees every short-lived task.
    Neither known (e.g. Windows): no CPU is taken for idle."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    try:
        load: float | None = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = None
    now = _running_now()
    busy = [x for x in (load, now) if x is not None]
    return cpus - min(busy) if busy else 0.0


def choose_writer(writer: str | bool | None, values: int) -> str:
    """The CSV writer for ``values`` recorded values: inline, thread or process.

    ``"auto"`` takes the process only for a large CSV and when a CPU is idle: on a busy
    machine the formatting costs the same CPU time wherever it runs, plus the process.
    """
    if writer is True:
        return "thread"
    if writer in (None, False, "inline"):
        return "inline"
    if writer not in WRITERS:
        raise ValueError(f"writer {writer!r} unknown; allowed: {', '.join(WRITERS)}")
    if writer == "auto":
        return "process" if values >= AUTO_PROCESS_VALUES and _idle_cpus() >= 1.0 \
            else "inline"
    return str(writer)


def open_sinks(folder: Path, stem: str, names: Sequence[str], formats: Iterable[str],
               threaded: bool | str = False) -> list[Any]:
    """Create the result files of ``formats`` in ``folder`` (headers written).

    ``threaded``: ``True`` or ``"thread"`` writes every file in a thread (:class:`ThreadedSink`),
    ``"process"`` formats the CSV in a separate process (:class:`ProcessCsvSink`).
    """
    mode = choose_writer(threaded, 0) if threaded != "auto" else "inline"
    sinks: list[Any] = []
    try:
        for fmt in formats:
            path = folder / f"{stem}.{fmt}"
            if fmt == "csv" and mode == "process":
                try:
                    sinks.append(ProcessCsvSink(path, names))
                    continue
                except ResultWriteError:
                    raise
                except OSError:  # no interpreter to start: format in this process
                    pass
            sink = _SINKS[fmt](path, names)
            sinks.append(ThreadedSink(sink) if mode == "thread" else sink)
    except BaseException:
        for sink in sinks:
            sink.abort()
        raise
    return sinks



def write_csv(path: Path, data: np.ndarray) -> None:
    """Write a structured array as a result CSV (the format :class:`CsvSink` streams)."""
    names = data.dtype.names or ()
    plain = data.view("f8").reshape(len(data), len(names)) if len(data) else \
        np.empty((0, len(names)))
    sink = CsvSink(Path(path), names)
    try:
        sink.write(np.ascontiguousarray(plain))
    except BaseException:
        sink.abort()
        raise
    sink.close()

