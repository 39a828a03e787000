"""Recording: chosen variables every n-th communication point, streamed to disk in chunks.

Real outputs are copied from the block the algorithm has just read them into
(:attr:`System.stage`, one row copy per point, no extra FMI call); other variables
(inputs, locals, Integer/Boolean outputs) cost one extra get per component and type per
point, through the slaves' raw readers into preallocated buffers.

Rows go into a preallocated chunk (``chunk_rows`` rows); a full chunk is assembled into
one float64 block and handed to the sinks, so memory does not grow with the stop time
(unless the caller keeps the data: ``keep=True``, the default of the Python API). The
point just completed is always held, recorded or not, so that a failed run's results end
on its last good step whatever ``record.every`` is (:meth:`Recorder.commit_pending`).

Files (``<stem>`` = the scenario's file name without suffix):

* ``csv`` (default): a quoted header, time first (FMI cross-check rules), every double in
  the shortest text that reads back to it (Python's ``repr``: ``0.003``, not
  ``0.0030000000000000001``); each chunk is formatted in one batch and written at once, so a
  kill loses at most the last chunk; a failed write is cut back to the last complete row.
* ``npy``: one structured array (the dtype of :attr:`Result.data`), its header rewritten
  after every chunk, so the file loads with ``numpy.load`` at any time during the run.
* ``npz``: streamed as ``npy``, packed at the end into one array per column
  (``numpy.load(path)["plant.q[1]"]``); ``<stem>.npy`` is removed once packed.
* JSON: the resolved scenario, versions, wall time and status, written when the run starts
  (status ``running``, room reserved) and rewritten in place when it ends.

Every write error (disk full, file size limit) is a :class:`ResultWriteError` naming the
file.
"""
from __future__ import annotations

import json
import math
import os
import queue
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master.scenario import RESULT_FORMATS
from ftcosim.master.system import NonFinite, System

__all__ = ["CsvSink", "NpySink", "NpzSink", "ProcessCsvSink", "RESULT_FORMATS", "Recorder",
           "Result", "ResultWriteError", "StatusFile", "ThreadedSink", "WRITERS",
           "choose_writer", "open_sinks", "read_csv", "read_result", "write_csv",
           "write_json"]

#: Bytes of float64 per chunk (rows = this / 8 / columns, at least 64 rows).
CHUNK_BYTES = 1 << 20
#: Spaces reserved after the JSON written at start, so the final JSON fits in place.
JSON_RESERVE = 8192


class ResultWriteError(OSError):
    """A result file could not be written; the message names the file."""

    def __str__(self) -> str:
        # "<file>: <reason>", not OSError's "[Errno n] <file>: <reason>: '<file>'"
        return self.strerror if isinstance(self.strerror, str) else super().__str__()


def _write_error(path: Path, exc: OSError) -> ResultWriteError:
    text = exc.strerror or str(exc)
    err = ResultWriteError(exc.errno, f"{path}: {text}")
    err.filename = str(path)
    return err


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


# ---- sinks ------------------------------------------------------------------------------
class _RawFile:
    """An unbuffered file whose complete writes are known: a failed write is cut back."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as exc:
            raise _write_error(path, exc) from None
        self.good = 0
        """Bytes written completely (a record boundary)."""

    def append(self, data: bytes | memoryview, record: int | bytes = 0) -> None:
        """Write ``data``; on failure keep its complete records (``record``: their size in
        bytes, or the separator ending each) and cut the rest off."""
        assert self.fd is not None
        view = memoryview(data).cast("B")
        done = 0
        try:
            while done < len(view):
                done += os.write(self.fd, view[done:])
        except BaseException as exc:  # a full disk, or Ctrl-C part-way: keep what is whole
            if isinstance(record, bytes) and record:
                kept = bytes(view[:done]).rfind(record) + 1
            elif isinstance(record, int) and record > 0:
                kept = done - done % record
            else:
                kept = 0
            self.good += kept
            self.cut()
            if isinstance(exc, OSError):
                raise _write_error(self.path, exc) from None
            raise
        self.good += done

    def write_at(self, offset: int, data: bytes) -> None:
        assert self.fd is not None
        try:
            os.pwrite(self.fd, data, offset)
        except OSError as exc:
            raise _write_error(self.path, exc) from None

    def cut(self) -> None:
        """Back to the last complete record (truncating needs no free space)."""
        if self.fd is not None:
            try:
                os.ftruncate(self.fd, self.good)
            except OSError:
                pass

    def close(self) -> None:
        if self.fd is not None:
            fd, self.fd = self.fd, None
            try:
                os.close(fd)
            except OSError as exc:
                raise _write_error(self.path, exc) from None


class CsvSink:
    """The result CSV: a quoted header line, then ``,``-separated rows of each value's
    ``repr`` (the shortest text that reads back to the same double: ``0.003``, ``1e-05``,
    ``nan``, ``-inf``), chunk by chunk: the chunk's rows are formatted by one ``%``
    operation (``%r`` of Python floats). Names are encoded as UTF-8.
    """

    format = "csv"

    def __init__(self, path: Path, names: Sequence[str]):
        self.path = Path(path)
        self._file = _RawFile(self.path)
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
        self._file = _RawFile(self.path)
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
        data = _load_npy(self.path, mmap_mode="r") if self.rows else \
            np.empty(0, dtype=self.dtype)
        part = self.npz_path.with_name(self.npz_path.name + ".part")
        try:
            with open(part, "wb") as fh:
                np.savez(fh, **{name: data[name] for name in self.dtype.names or ()})
            os.replace(part, self.npz_path)
        except OSError as exc:
            part.unlink(missing_ok=True)
            raise _write_error(self.npz_path, exc) from None
        finally:
            del data
        self.path.unlink(missing_ok=True)


_SINKS: dict[str, type] = {"csv": CsvSink, "npy": NpySink, "npz": NpzSink}

#: The CSV writer process: reads length-prefixed blocks of doubles on stdin (a reader
#: thread, so the master never waits for the formatting), formats them exactly as
#: CsvSink does and appends them; a failed write keeps the complete rows, prints
#: "errno<TAB>message" and exits 1. SIGINT is the master's to handle.
_CSV_WRITER = r"""
import os, queue, signal, sys, threading
from array import array
signal.signal(signal.SIGINT, signal.SIG_IGN)
path, ncols = sys.argv[1], int(sys.argv[2])
row = ",".join(["%r"] * ncols) + "\n"
fd = os.open(path, os.O_WRONLY | os.O_APPEND)
good = os.lseek(fd, 0, os.SEEK_END)
blocks = queue.Queue(maxsize=8)
inp = sys.stdin.buffer.raw
def read_exact(n):
    parts, left = [], n
    while left:
        chunk = inp.read(left)
        if not chunk:
            return None
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)
def reader():
    while True:
        head = read_exact(8)
        data = read_exact(int.from_bytes(head, "little")) if head else None
        blocks.put(data)
        if data is None:
            return
threading.Thread(target=reader, daemon=True).start()
while True:
    data = blocks.get()
    if data is None:
        break
    values = array("d")
    values.frombytes(data)
    text = ((row * (len(values) // ncols)) % tuple(values)).encode("ascii")
    done = 0
    try:
        while done < len(text):
            done += os.write(fd, text[done:])
    except OSError as exc:
        os.ftruncate(fd, good + text[:done].rfind(b"\n") + 1)
        sys.stdout.write(f"{exc.errno}\t{exc.strerror or exc}\n")
        sys.stdout.flush()
        os._exit(1)
    good += done
os.close(fd)
"""


class ProcessCsvSink:
    """The result CSV formatted and written by a separate Python process, in parallel.

    Formatting the text holds the GIL, so only another process takes it off the
    master's core: the header is written here (the file exists before any FMU is loaded),
    the rows go as raw doubles through a pipe to a small ``python -I -S`` process that
    formats them exactly as :class:`CsvSink` does. A write error there comes back as a
    :class:`ResultWriteError` at the next block or at :meth:`close`; the file keeps its
    complete rows.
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
            [sys.executable, "-I", "-S", "-c", _CSV_WRITER, str(self.path), str(self._ncols)],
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
            exc = ResultWriteError(int(code) if code.isdigit() else 5, f"{self.path}: {message}")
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
#: (about 0.1 s of formatting, against some 30 ms to start the process), when a CPU is idle.
AUTO_PROCESS_VALUES = 200_000


def _idle_cpus() -> float:
    """CPUs this process may use minus the load average of the last minute."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    try:
        return cpus - os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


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


# ---- the recorder -----------------------------------------------------------------------
class Recorder:
    """Records ``system.wiring.record`` every ``every``-th point into chunks.

    ``sinks`` receive every full chunk (see :func:`open_sinks`); ``keep`` also keeps the
    chunks for :meth:`array`. ``n_steps`` only sizes a small run's chunk.
    """

    def __init__(self, system: System, n_steps: int, every: int, *,
                 sinks: Sequence[Any] = (), keep: bool = True, chunk_rows: int | None = None):
        self.system = system
        self.every = every
        self.names = ["time"] + [p.name for p in system.wiring.record]
        self.sinks = list(sinks)
        self.keep = keep
        self.sync: Any = None
        """``sync(node, j)`` sets a node's changed inputs before its values are read."""
        width = len(self.names)
        cap = chunk_rows or max(64, CHUNK_BYTES // (8 * width))
        self.cap = max(1, min(cap, max(0, n_steps) // max(1, every) + 3))
        self.n = 0
        """Rows recorded (committed) so far."""
        self.pending = -1
        """Point index of the uncommitted row held in the chunk (-1: none)."""
        self._i = 0
        self._last_t = math.nan
        self._kept: list[np.ndarray] = []
        self._closed = False
        nodes = {n.name: n for n in system.nodes}
        self._outs: list[tuple[str, int, int]] = []   # (component, output index, column)
        extra: dict[tuple[str, str], list[tuple[int, str, int]]] = {}
        for col, port in enumerate(system.wiring.record, start=1):
            node = nodes[port.component]
            if port.var.name in node.out_names:
                self._outs.append((port.component, node.out_names.index(port.var.name), col))
            else:
                kind = "Integer" if port.var.type == "Enumeration" else port.var.type
                extra.setdefault((port.component, kind), []).append(
                    (port.var.valueReference, port.var.name, col))
        self._extra_spec = [(nodes[comp], kind, items) for (comp, kind), items in extra.items()]
        self._extras: list[tuple[Any, str, list[Any], list[str], Any]] = []
        self._groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._t = np.empty(self.cap)
        self._f = np.empty((self.cap, 0))
        self._stage = np.empty(0)
        self._out_idx = np.empty(0, dtype=np.intp)
        self._out_cols = np.empty(0, dtype=np.intp)

    # ---- setup ---------------------------------------------------------------------------
    def bind(self) -> None:
        """Views of the output block and readers of the other variables (slaves bound)."""
        system = self.system
        if system.stage is None:
            raise RuntimeError("Recorder.bind: the system's slaves are not bound")
        nodes = {n.name: n for n in system.nodes}
        self._stage = np.ctypeslib.as_array(system.stage)
        self._f = np.empty((self.cap, len(self._stage)))
        self._out_idx = np.array([nodes[c].out_offset + i for c, i, _ in self._outs],
                                 dtype=np.intp)
        self._out_cols = np.array([col for _, _, col in self._outs], dtype=np.intp)
        self._extras, self._groups = [], []
        for node, kind, items in self._extra_spec:
            vrs = [vr for vr, _, _ in items]
            readers = node.slave.typed_readers(kind, vrs)
            names = [name for _, name, _ in items]
            real_view = None
            if kind == "Real":
                from ftcosim.master.slaves import double_view

                real_view = [double_view(r[3]) for r in readers]
            self._extras.append((node, kind, readers, names, real_view))
            for _fn, _args, _name, buf, positions in readers:
                view = np.ctypeslib.as_array(buf)
                chunk = np.empty((self.cap, len(positions)), dtype=view.dtype)
                cols = np.array([items[p][2] for p in positions], dtype=np.intp)
                self._groups.append((view, chunk, cols))

    # ---- per point -----------------------------------------------------------------------
    def read_extras(self, j: int) -> None:
        """Read the variables that are not exchanged outputs (sync first) at point j."""
        sync = self.sync
        for node, _kind, readers, names, real_view in self._extras:
            if sync is not None:
                sync(node, j)
            slave = node.slave
            for fn, args, name, _buf, _pos in readers:
                status = fn(*args)
                if status > 1:
                    raise slave.failure(name, status)
            if real_view is not None:
                for mv in real_view:
                    s = sum(mv)
                    if s - s != 0.0:  # NaN or Inf (or an overflowing sum: checked below)
                        bad = [n for n, v in zip(names, _merge(readers, len(names)))
                               if not math.isfinite(v)]
                        if bad:
                            raise NonFinite(node, bad)
                        break

    def sample(self, k: int, t: float, final: bool = False) -> None:
        """Point k (time t) is complete: record it if due, else hold it as pending."""
        if self._extras:
            self.read_extras(k)
        i = self._i
        if final or k % self.every == 0:
            if self.n and t == self._last_t:
                return
            self._t[i] = t
            self._f[i] = self._stage
            for view, chunk, _cols in self._groups:
                chunk[i] = view
            self._last_t = t
            self.pending = -1
            self.n += 1
            self._i = i + 1
            if self._i == self.cap:
                self.flush()
        else:
            self._t[i] = t
            self._f[i] = self._stage
            for view, chunk, _cols in self._groups:
                chunk[i] = view
            self.pending = k

    def compiled_sample(self, guard_sync: bool = False) -> Callable[[int, float, bool], None]:
        """:meth:`sample` as a function written for this recorder (the compiled loop's).

        The same reads, checks and copies as :meth:`sample`, with the extras' loops
        unrolled and ``every`` decided once. ``guard_sync``: ``sync`` is
        ``Stepper.set_inputs``, so it is called only when it would set something.
        """
        ns: dict[str, Any] = {"REC": self, "T": self._t, "F": self._f, "STAGE": self._stage,
                              "CAP": self.cap, "EVERY": self.every, "SYNC": self.sync,
                              "NonFinite": NonFinite, "_merge": _merge, "isfinite": math.isfinite}
        body: list[str] = []
        for e, (node, _kind, readers, names, real_view) in enumerate(self._extras):
            ns[f"N{e}"], ns[f"SL{e}"], ns[f"NAMES{e}"], ns[f"RD{e}"] = \
                node, node.slave, names, readers
            if self.sync is not None and guard_sync:
                if node.in_names:
                    guard = "" if node.always_set else f"if N{e}.in_dirty: "
                    body.append(f"{guard}SYNC(N{e}, k)")
            elif self.sync is not None:
                body.append(f"SYNC(N{e}, k)")
            for r, (fn, args, name, _buf, _pos) in enumerate(readers):
                ns[f"RF{e}_{r}"], ns[f"RA{e}_{r}"], ns[f"RN{e}_{r}"] = fn, args, name
                body += [f"st = RF{e}_{r}(*RA{e}_{r})",
                         f"if st > 1: raise SL{e}.failure(RN{e}_{r}, st)"]
            for r, mv in enumerate(real_view or []):
                ns[f"MV{e}_{r}"] = mv
                body += [f"s = sum(MV{e}_{r})",
                         "if s - s != 0.0:",
                         f"    bad = [n for n, v in zip(NAMES{e}, _merge(RD{e}, len(NAMES{e})))"
                         " if not isfinite(v)]",
                         f"    if bad: raise NonFinite(N{e}, bad)"]
        # Row views made once: ``row[...] = values`` copies without making a view per point.
        ns["FR"] = [self._f[i] for i in range(self.cap)]
        copy = ["T[i] = t", "FR[i][...] = STAGE"]
        for g, (view, chunk, _cols) in enumerate(self._groups):
            ns[f"V{g}"], ns[f"GR{g}"] = view, [chunk[i] for i in range(self.cap)]
            copy.append(f"GR{g}[i][...] = V{g}")
        lines = ["def sample(k, t, final=False):"] + ["    " + line for line in body]
        lines.append("    i = REC._i")
        due = "True" if self.every == 1 else "final or k % EVERY == 0"
        lines += [f"    if {due}:",
                  "        if REC.n and t == REC._last_t:",
                  "            return"]
        lines += ["        " + line for line in copy]
        lines += ["        REC._last_t = t",
                  "        REC.pending = -1",
                  "        REC.n += 1",
                  "        i += 1",
                  "        REC._i = i",
                  "        if i == CAP:",
                  "            REC.flush()"]
        if self.every != 1:
            lines += ["    else:"] + ["        " + line for line in copy] + \
                     ["        REC.pending = k"]
        exec(compile("\n".join(lines) + "\n", "<ftcosim sample>", "exec"), ns)
        return ns["sample"]

    def commit_pending(self) -> bool:
        """Record the held point (a failed run's last good step) if it is not recorded."""
        if self.pending < 0 or self._closed:
            return False
        i = self._i
        t = float(self._t[i])
        self.pending = -1
        if self.n and t == self._last_t:
            return False
        self._last_t = t
        self.n += 1
        self._i = i + 1
        if self._i == self.cap:
            self.flush()
        return True

    def last_point_time(self) -> float:
        """Time of the last completed point (recorded or held), NaN before the first."""
        if self.pending >= 0 and not self._closed:
            return float(self._t[self._i])
        return self._last_t

    # ---- chunks --------------------------------------------------------------------------
    def flush_due(self) -> None:
        """Hand the rows recorded so far to the sinks now (a timed flush, between steps),
        keeping the held point (``record.every`` > 1) where :meth:`commit_pending` finds it."""
        i = self._i
        if self._closed or not i:
            return
        held = None
        if self.pending >= 0:
            held = (self._t[i], self._f[i].copy(), [chunk[i].copy() for _v, chunk, _c in
                                                    self._groups])
        self.flush()
        if held is not None:
            self._t[0], self._f[0] = held[0], held[1]
            for (_v, chunk, _c), row in zip(self._groups, held[2]):
                chunk[0] = row

    def _block(self, rows: int) -> np.ndarray:
        block = np.empty((rows, len(self.names)))
        block[:, 0] = self._t[:rows]
        if len(self._out_cols):
            block[:, self._out_cols] = self._f[:rows, self._out_idx]
        for _view, chunk, cols in self._groups:
            block[:, cols] = chunk[:rows]
        return block

    def flush(self) -> None:
        """Hand the recorded rows of the chunk to the sinks (and keep them if asked)."""
        rows = self._i
        if not rows:
            return
        block = self._block(rows)
        self._i = 0
        if self.keep:
            self._kept.append(block)
        for sink in self.sinks:
            sink.write(block)

    def close(self) -> None:
        """Flush the last rows and close the files."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        errors: list[BaseException] = []
        for sink in self.sinks:
            try:
                sink.close()
            except BaseException as exc:  # noqa: BLE001 - close every file, then raise
                errors.append(exc)
        if errors:
            raise errors[0]

    def abort(self) -> None:
        """Close the files after a write error: each ends on its last complete row."""
        self._closed = True
        for sink in self.sinks:
            try:
                sink.abort()
            except Exception:  # noqa: BLE001 - best effort after a failure
                pass

    def array(self) -> np.ndarray:
        """Every recorded row as a structured array (the rows kept, plus the open chunk)."""
        blocks = list(self._kept)
        if self._i and not self._closed:
            blocks.append(self._block(self._i))
        plain = np.concatenate(blocks) if blocks else np.empty((0, len(self.names)))
        dtype = np.dtype([(n, "f8") for n in self.names])
        return np.ascontiguousarray(plain).view(dtype).reshape(-1)


def _merge(readers: list[Any], n: int) -> list[Any]:
    out: list[Any] = [None] * n
    for _fn, _args, _name, buf, positions in readers:
        for p, v in zip(positions, buf):
            out[p] = v
    return out


# ---- files --------------------------------------------------------------------------------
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


def _load_npy(path: Path, mmap_mode: str | None = None) -> np.ndarray:
    return np.load(path, mmap_mode=mmap_mode, max_header_size=NPY_HEADER_LIMIT)


def read_result(path: str | Path) -> np.ndarray:
    """A result file (``.csv``, ``.npy`` or ``.npz``) as a structured array, time first."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return _load_npy(path)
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
        f = _RawFile(self.path)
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
            raise _write_error(self.path, exc) from None
        try:
            os.pwrite(fd, data, 0)
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        finally:
            os.close(fd)
        self._size = len(data)

    def finalise(self, meta: dict[str, Any]) -> None:
        data = (json.dumps(_jsonable(meta), indent=2) + "\n").encode("utf-8")
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o666)
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        try:
            done = 0
            while done < len(data):
                done += os.pwrite(fd, data[done:], done)
            os.ftruncate(fd, len(data))
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        finally:
            os.close(fd)
