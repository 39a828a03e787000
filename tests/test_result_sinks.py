"""The result files one sink at a time: the ``.npy`` header that is rewritten in place as
rows arrive, a write that fails part-way (complete records kept, the rest cut off, the
file named), the sinks' abort and close (no file descriptor left open), the writer thread
handing its error to the main thread, and :class:`Result` on its own."""
from __future__ import annotations

import ast
import errno
import io
import os
from pathlib import Path

import numpy as np
import pytest

from ftcosim.master import rawfile, results
from ftcosim.master import sinks as sinks_module
from ftcosim.master.rawfile import RawFile, ResultWriteError
from ftcosim.master.results import Result, read_result
from ftcosim.master.sinks import (
    CsvSink,
    NpySink,
    NpzSink,
    ProcessCsvSink,
    ThreadedSink,
    _npy_header,
)


def read_header(raw: bytes) -> tuple[tuple[int, int], dict]:
    """The format version and the header dict of an ``.npy`` header (as numpy reads it)."""
    assert raw[:6] == b"\x93NUMPY"
    major, minor = raw[6], raw[7]
    width = 2 if major == 1 else 4
    assert 8 + width + int.from_bytes(raw[8:8 + width], "little") == len(raw), \
        "the header's length field disagrees with its size"
    text = raw[8 + width:].decode("utf-8" if major >= 3 else "latin1")
    assert text.endswith("\n")
    header = ast.literal_eval(text)
    header["dtype"] = np.lib.format.descr_to_dtype(header.pop("descr"))
    return (major, minor), header


@pytest.mark.parametrize("names,version", [
    (["time", "q[1]"], (1, 0)),
    (["time", "τ_sd[1]"], (3, 0)),  # not latin-1: a UTF-8 header (format 3.0)
    (["time"] + [f"component_{i:05d}.variable" for i in range(2500)], (2, 0)),  # > 64 KiB
])
def test_npy_header_holds_any_row_count_in_the_size_written_first(names, version):
    dtype = np.dtype([(n, "<f8") for n in names])
    first = _npy_header(dtype, 0)
    assert len(first) % 64 == 0
    for rows in (0, 1, 99, 10**6, 10**19 - 1, 10**19):  # up to 20 digits
        raw = _npy_header(dtype, rows, len(first))
        assert len(raw) == len(first)
        got_version, header = read_header(raw)
        assert got_version == version
        assert header == {"shape": (rows,), "fortran_order": False, "dtype": dtype}
        if rows < 100:  # and numpy reads such a file
            back = np.load(io.BytesIO(raw + bytes(rows * dtype.itemsize)),
                           max_header_size=results.NPY_HEADER_LIMIT)
            assert back.dtype == dtype and back.shape == (rows,)
    with pytest.raises(ValueError, match="^npy header does not fit$"):
        _npy_header(dtype, 10**40, len(first))


@pytest.mark.parametrize("base", [["time"], ["τ"], [f"c{i:05d}" for i in range(6000)]])
def test_npy_header_room_whatever_the_slack_of_its_64_byte_rounding(base):
    """Every remainder modulo 64 of the 0-row header's text, for each header format
    (1.0, UTF-8 3.0, and 2.0 above 64 KiB): 20 digits always fit."""
    for k in range(1, 65):
        dtype = np.dtype([(n, "<f8") for n in base] + [("x" * k, "<f8")])
        first = _npy_header(dtype, 0)
        assert len(_npy_header(dtype, 10**20 - 1, len(first))) == len(first)


def test_npy_file_is_valid_after_every_block_and_holds_only_complete_rows(tmp_path):
    sink = NpySink(tmp_path / "r.npy", ["time", "a"])
    header = len(_npy_header(sink.dtype, 0))
    assert (tmp_path / "r.npy").stat().st_size == header
    assert len(np.load(tmp_path / "r.npy")) == 0
    for n in (3, 0, 2):
        sink.write(np.arange(2.0 * n).reshape(n, 2))
    back = np.load(tmp_path / "r.npy")
    assert list(back["a"]) == [1.0, 3.0, 5.0, 1.0, 3.0]
    sink._file.good -= 4  # as if the last row had been cut short
    sink.abort()
    back = np.load(tmp_path / "r.npy")
    assert list(back["a"]) == [1.0, 3.0, 5.0, 1.0]
    assert (tmp_path / "r.npy").stat().st_size == header + 4 * 16  # the broken row is cut


@pytest.mark.parametrize("fmt", ["npy", "npz"])
def test_a_result_of_thousands_of_columns_is_written_and_read_back(tmp_path, fmt):
    """Above some 400 columns the .npy header is longer than numpy loads by default."""
    names = ["time"] + [f"component_{i:04d}.variable[1]" for i in range(3000)]
    sink = {"npy": NpySink, "npz": NpzSink}[fmt](tmp_path / f"r.{fmt}", names)
    sink.write(np.arange(2.0 * len(names)).reshape(2, len(names)))
    sink.close()
    back = read_result(tmp_path / f"r.{fmt}")
    assert list(back.dtype.names) == names and back[names[-1]][1] == 2 * len(names) - 1


def test_npz_packs_one_array_per_column_and_removes_the_npy(tmp_path):
    sink = NpzSink(tmp_path / "r.npz", ["time", "a"])
    assert sink.path == tmp_path / "r.npy"
    sink.write(np.array([[0.0, 1.5], [0.1, 2.5]]))
    sink.close()
    with np.load(tmp_path / "r.npz") as z:
        assert sorted(z.files) == ["a", "time"]
        assert list(z["a"]) == [1.5, 2.5] and list(z["time"]) == [0.0, 0.1]
    assert not (tmp_path / "r.npy").exists()
    empty = NpzSink(tmp_path / "e.npz", ["time"])
    empty.close()
    with np.load(tmp_path / "e.npz") as z:
        assert z["time"].shape == (0,)


def fds(folder: Path) -> int:
    """How many of this process's descriptors are open on files in ``folder`` (only those:
    other tests' threads and processes open and close descriptors of their own)."""
    count = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:  # closed meanwhile (the listing's own descriptor, too)
            continue
        count += target.startswith(str(folder) + os.sep)
    return count


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("kind", [CsvSink, NpySink, NpzSink, ProcessCsvSink,
                                  lambda p, n: ThreadedSink(CsvSink(p, n))])
@pytest.mark.parametrize("end", ["close", "abort"])
def test_closing_or_aborting_a_sink_releases_its_file(tmp_path, kind, end):
    sinks = [kind(tmp_path / f"r{i}.{fmt}", ["time", "x"])
             for i, fmt in enumerate(["csv", "npy", "npz"] * 2)]
    if kind is not ProcessCsvSink:  # (its file is opened by the writer process)
        assert fds(tmp_path) == len(sinks)
    for s in sinks:
        s.write(np.array([[0.0, 1.0]]))
        getattr(s, end)()
    assert fds(tmp_path) == 0
    for s in sinks:
        if isinstance(s, ProcessCsvSink):  # and the pipes to the writer are closed
            assert s._proc.stdin is None and s._proc.stdout.closed and s._proc.stderr.closed


_write = os.write


class Failing:
    """``os.write`` that writes ``limit`` bytes in all, then fails with ENOSPC."""

    def __init__(self, limit: int):
        self.left = limit

    def __call__(self, fd: int, data: bytes | memoryview) -> int:
        if self.left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = min(len(data), self.left, 7)  # short writes: the loop must go on
        self.left -= n
        return _write(fd, bytes(data[:n]))


@pytest.mark.parametrize("record,data,limit,kept", [
    (16, bytes(range(80)), 40, 32),        # 2 complete records of 16 bytes
    (b"\n", b"a\nbb\nccc\n", 6, 5),        # up to the last separator written
    (0, b"abcdef", 4, 0),                  # no records: nothing of this write is kept
    (None, b"abcdef", 4, 0),               # (the default: no records)
    (16, bytes(range(32)), 32, 32),        # everything written: nothing cut
])
def test_a_failed_write_keeps_complete_records_and_names_the_file(tmp_path, monkeypatch,
                                                                  record, data, limit, kept):
    path = tmp_path / "out.bin"
    f = RawFile(path)
    f.append(b"HEAD")
    monkeypatch.setattr(os, "write", Failing(limit))
    args = (data,) if record is None else (data, record)
    if limit >= len(data):
        f.append(*args)
        assert f.good == 4 + len(data)
    else:
        with pytest.raises(ResultWriteError) as info:
            f.append(*args)
        assert str(info.value) == f"{path}: No space left on device"
        assert info.value.errno == errno.ENOSPC and info.value.filename == str(path)
        assert f.good == 4 + kept
    monkeypatch.undo()
    f.close()
    assert f.fd is None
    f.close()  # closing twice is harmless
    assert path.read_bytes() == b"HEAD" + data[:kept if limit < len(data) else len(data)]


def test_an_error_without_a_message_is_named_by_its_text(tmp_path):
    err = rawfile.file_error(tmp_path / "x.csv", OSError("disk gone"))
    assert str(err) == f"{tmp_path / 'x.csv'}: disk gone" and err.filename == str(
        tmp_path / "x.csv")


def test_raw_file_refuses_a_path_it_cannot_create(tmp_path):
    with pytest.raises(ResultWriteError, match="Is a directory"):
        RawFile(tmp_path)
    f = RawFile(tmp_path / "new.bin")
    assert oct(os.stat(f.path).st_mode & 0o777) == oct(0o666 & ~_umask())
    f.close()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_csv_after_a_failed_write_ends_on_its_last_complete_row(tmp_path, monkeypatch):
    sink = CsvSink(tmp_path / "r.csv", ["time", "x"])
    monkeypatch.setattr(os, "write", Failing(10))  # '0.0,1.0\n0.' of 2 rows
    with pytest.raises(ResultWriteError):
        sink.write(np.array([[0.0, 1.0], [0.5, 2.0]]))
    monkeypatch.undo()
    sink.abort()
    assert (tmp_path / "r.csv").read_text() == '"time","x"\n0.0,1.0\n'


class Interrupting(Failing):
    """``os.write`` interrupted part-way by Ctrl-C (not an OSError)."""

    def __call__(self, fd: int, data: bytes | memoryview) -> int:
        if self.left <= 0:
            raise KeyboardInterrupt
        return super().__call__(fd, data)


@pytest.mark.parametrize("kind,rows,good_bytes", [
    (CsvSink, np.array([[0.0, 1.0], [0.5, 2.0]]), len('"time","x"\n0.0,1.0\n')),
    (NpySink, np.array([[0.0, 1.0], [0.5, 2.0]]), None)])
def test_abort_after_an_interrupted_write_ends_on_the_last_complete_row(tmp_path, monkeypatch,
                                                                         kind, rows,
                                                                         good_bytes):
    path = tmp_path / f"r.{kind.format}"
    sink = kind(path, ["time", "x"])
    sink.write(rows[:1])
    monkeypatch.setattr(os, "write", Interrupting(3))
    with pytest.raises(KeyboardInterrupt):
        sink.write(rows[1:])
    monkeypatch.undo()
    assert path.stat().st_size == sink._file.good  # the partial row is cut at once
    sink.abort()
    if kind is CsvSink:
        assert path.stat().st_size == good_bytes
        assert path.read_text() == '"time","x"\n0.0,1.0\n'
    else:
        assert list(np.load(path)["x"]) == [1.0]
        assert path.stat().st_size == len(_npy_header(sink.dtype, 0)) + 16


class Broken:
    format = "csv"

    def __init__(self, path: Path):
        import threading

        self.path = path
        self.blocks = 0
        self.closed = self.aborted = False
        self.failed = threading.Event()

    def write(self, block: np.ndarray) -> None:
        self.blocks += 1
        if self.blocks == 2:
            self.failed.set()
            raise ResultWriteError(errno.ENOSPC, f"{self.path}: No space left on device")

    def close(self) -> None:
        self.closed = True

    def abort(self) -> None:
        self.aborted = True


def test_the_writer_thread_hands_its_error_to_the_main_thread(tmp_path):
    inner = Broken(tmp_path / "r.csv")
    sink = ThreadedSink(inner)
    assert (sink.path, sink.format) == (inner.path, "csv")
    sink.write(np.zeros((1, 2)))
    sink.write(np.zeros((1, 2)))
    # the thread runs on its own: wait until it has failed and stored its error (bounded
    # at 60 s against a hang)
    import time

    assert inner.failed.wait(60)
    deadline = time.monotonic() + 60
    while sink._error is None and time.monotonic() < deadline:
        time.sleep(0.001)
    with pytest.raises(ResultWriteError, match="No space left on device"):
        sink.write(np.zeros((1, 2)))  # the next write raises it
    assert inner.blocks == 2
    sink.abort()
    assert inner.aborted and not inner.closed
    assert not sink._thread.is_alive(), "abort left the writer thread running"
    ok = ThreadedSink(Broken(tmp_path / "s.csv"))
    ok.write(np.zeros((1, 2)))
    ok.close()
    assert ok.sink.closed and ok.sink.blocks == 1


def test_the_writer_thread_error_is_raised_at_close(tmp_path):
    sink = ThreadedSink(Broken(tmp_path / "r.csv"))
    sink.write(np.zeros((1, 2)))
    sink.write(np.zeros((1, 2)))
    with pytest.raises(ResultWriteError):
        sink.close()
    assert not sink.sink.closed  # not closed as if all was well


def test_result_on_its_own(tmp_path):
    data = np.zeros(3, dtype=[("time", "f8"), ("x", "f8")])
    res = Result(data, "completed", csv_path=tmp_path / "r.csv", json_path=tmp_path / "r.json")
    assert (res.csv_path, res.json_path) == (tmp_path / "r.csv", tmp_path / "r.json")
    assert res.names == ["time", "x"] and res.meta == {} and res.paths == {}
    assert repr(res) == f"Result(status='completed', rows=3, csv_path={tmp_path / 'r.csv'!r})"
    with pytest.raises(ValueError, match="^this result holds no data$"):
        _ = Result(None, "failed").data
    calls = []
    lazy = Result(None, "completed", loader=lambda: calls.append(1) or data)
    assert repr(lazy) == "Result(status='completed', rows=?, csv_path=None)"
    assert lazy["x"].shape == (3,) and lazy.data is data and calls == [1]  # loaded once
    other = np.ones(2, dtype=[("time", "f8")])
    lazy.data = other
    assert lazy.data is other and lazy.names == ["time"] and calls == [1]


def test_the_writer_process_gets_each_block_as_it_is_written(tmp_path):
    """The CSV grows during the run: a block is handed to the writer process at once (not
    left in the pipe's buffer until close). The writer runs on its own, so the test waits
    for the row (bounded at 60 s against a hang, far above the milliseconds it takes)."""
    import time

    sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])
    try:
        sink.write(np.array([[0.0, 1.5]]))
        deadline = time.monotonic() + 60
        while (tmp_path / "r.csv").read_text() != '"time","x"\n0.0,1.5\n':
            assert time.monotonic() < deadline, "the row never reached the file"
            time.sleep(0.01)
    finally:
        sink.close()


def test_a_writer_process_that_died_is_named_with_the_file(tmp_path):
    sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])
    sink._proc.kill()
    sink._proc.wait()
    with pytest.raises(ResultWriteError) as info:
        for _ in range(1000):  # the pipe takes a few blocks before it breaks
            sink.write(np.zeros((1000, 2)))
        sink.close()
    assert str(info.value).startswith(f"{tmp_path / 'r.csv'}: the writer process failed "
                                      "(exit -9)")
    assert info.value.filename == str(tmp_path / "r.csv") and info.value.errno == errno.EIO


def test_the_writer_process_runs_as_a_module_with_python_m(tmp_path):
    """``python -m ftcosim.master.csvwriter`` appends the blocks it reads on stdin to the
    CSV the sink started, the same bytes as the sink formatting them itself."""
    import subprocess
    import sys

    rows = np.column_stack([np.arange(7) * 0.001, np.arange(7) * -1e-5])
    CsvSink(tmp_path / "m.csv", ["time", "x"]).close()  # the header, as ProcessCsvSink does
    data = rows.tobytes()
    done = subprocess.run([sys.executable, "-m", "ftcosim.master.csvwriter",
                           str(tmp_path / "m.csv"), "2"],
                          input=len(data).to_bytes(8, "little") + data, capture_output=True,
                          timeout=120)
    assert (done.returncode, done.stdout) == (0, b""), done.stderr
    inline = CsvSink(tmp_path / "i.csv", ["time", "x"])
    inline.write(rows)
    inline.close()
    assert (tmp_path / "m.csv").read_bytes() == (tmp_path / "i.csv").read_bytes()


def test_abort_lets_the_writer_process_write_what_it_was_sent(tmp_path):
    sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])
    rows = np.column_stack([np.arange(5000) * 0.001, np.arange(5000.0)])
    sink.write(rows)
    sink.abort()
    assert sink._proc.returncode == 0
    assert read_result(tmp_path / "r.csv").tobytes() == \
        np.ascontiguousarray(rows).view([("time", "f8"), ("x", "f8")]).reshape(-1).tobytes()


# ---- the recorder on a stand-in system (outputs only: no FMU is called) -----------------
class Collect:
    """A sink that keeps what it is given."""

    format = "csv"

    def __init__(self, fail_close: bool = False):
        self.path = Path("collect.csv")
        self.blocks: list[np.ndarray] = []
        self.closes = self.aborts = 0
        self.fail_close = fail_close

    def write(self, block: np.ndarray) -> None:
        self.blocks.append(block.copy())

    def close(self) -> None:
        self.closes += 1
        if self.fail_close:
            raise ResultWriteError(errno.EIO, "collect.csv: Input/output error")

    def abort(self) -> None:
        self.aborts += 1


def stand_in(every: int = 1, chunk_rows: int = 3, sinks: tuple = (), keep: bool | None = None):
    import ctypes
    from types import SimpleNamespace

    from ftcosim.master.sampling import Recorder
    from ftcosim.master.wiring import Port

    node = SimpleNamespace(name="n", out_names=["a", "b"], out_offset=0)
    record = [Port("n", SimpleNamespace(name=v, type="Real", valueReference=i))
              for i, v in enumerate(("b", "a"))]
    system = SimpleNamespace(nodes=[node], wiring=SimpleNamespace(record=record),
                             stage=(ctypes.c_double * 2)())
    options = {} if keep is None else {"keep": keep}  # None: the default (keep)
    rec = Recorder(system, 10, every, sinks=list(sinks), chunk_rows=chunk_rows, **options)
    rec.bind()
    return rec, system.stage


def feed(rec, stage, points) -> None:
    for k in points:
        stage[0], stage[1] = k, 10.0 * k
        rec.sample(k, 0.1 * k, final=k == 10)


def rows(rec) -> list[tuple[float, ...]]:
    return [tuple(r) for r in rec.array().tolist()]


def test_recorder_chunks_rows_to_the_sinks_and_keeps_them():
    sink = Collect()
    rec, stage = stand_in(sinks=(sink,))
    assert rec.names == ["time", "n.b", "n.a"]
    feed(rec, stage, range(11))
    assert rows(rec) == [(0.1 * k, 10.0 * k, k) for k in range(11)]  # open chunk included
    assert [len(b) for b in sink.blocks] == [3, 3, 3]
    rec.close()
    rec.close()  # closing twice neither flushes nor closes the files again
    assert [len(b) for b in sink.blocks] == [3, 3, 3, 2] and sink.closes == 1
    assert np.concatenate(sink.blocks).tolist() == [list(r) for r in rows(rec)]
    assert rec.n == 11


def test_recorder_every_third_point_and_the_held_point_of_a_failure():
    rec, stage = stand_in(every=3)
    feed(rec, stage, range(5))  # 0 and 3 are due; 4 is held
    assert [r[0] for r in rows(rec)] == pytest.approx([0.0, 0.3])
    rec.commit_pending()
    assert [r[2] for r in rows(rec)] == [0.0, 3.0, 4.0] and rec.n == 3
    rec.commit_pending()  # held once, recorded once
    assert [r[2] for r in rows(rec)] == [0.0, 3.0, 4.0] and rec.n == 3
    feed(rec, stage, [5, 6])
    rec.commit_pending()  # 6 was due: nothing held
    assert [r[2] for r in rows(rec)] == [0.0, 3.0, 4.0, 6.0] and rec.n == 4


def test_recorder_close_closes_every_file_then_raises_the_first_error():
    bad, good = Collect(fail_close=True), Collect()
    rec, stage = stand_in(sinks=(bad, good))
    feed(rec, stage, range(2))
    with pytest.raises(ResultWriteError, match="Input/output error"):
        rec.close()
    assert bad.closes == good.closes == 1


def test_recorder_abort_keeps_only_what_reached_the_files():
    sink = Collect()
    rec, stage = stand_in(sinks=(sink,))
    feed(rec, stage, range(5))  # one chunk of 3 written, 2 rows open
    rec.abort()
    assert sink.aborts == 1 and sink.closes == 0
    assert [r[2] for r in rows(rec)] == [0.0, 1.0, 2.0]
    rec.close()  # after abort: nothing more is written or closed
    assert [len(b) for b in sink.blocks] == [3] and sink.closes == 0


def test_recorder_without_keep_holds_only_the_open_chunk():
    rec, stage = stand_in(keep=False)
    feed(rec, stage, range(5))
    assert [r[2] for r in rows(rec)] == [3.0, 4.0]


def test_read_back_results_without_rows_or_columns(tmp_path):
    import warnings

    (tmp_path / "h.csv").write_text('"time","a","b"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no rows is a result, not something to warn about
        empty = read_result(tmp_path / "h.csv")
    assert empty.shape == (0,) and empty.dtype.names == ("time", "a", "b")
    np.savez(tmp_path / "t.npz", time=np.array([0.0, 0.5]))
    assert read_result(tmp_path / "t.npz").tolist() == [(0.0,), (0.5,)]
    np.savez(tmp_path / "none.npz")
    assert read_result(tmp_path / "none.npz").shape == (0,)


def test_status_file_is_cut_to_the_final_json(tmp_path):
    import json

    from ftcosim.master.results import StatusFile

    before = fds(tmp_path)
    sf = StatusFile(tmp_path / "r.json", {"status": "running", "note": "x" * 500})
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o666 & ~_umask()
    sf.finalise({"status": "completed", "value": float("nan")})
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text) == {"status": "completed", "value": "nan"}
    assert text == json.dumps({"status": "completed", "value": "nan"}, indent=2) + "\n"
    write_csv_fds = fds(tmp_path)
    from ftcosim.master.sinks import write_csv

    write_csv(tmp_path / "w.csv", np.zeros(2, dtype=[("time", "f8")]))
    assert fds(tmp_path) == write_csv_fds == before == 0  # no descriptor left open


def test_a_writer_process_that_crashed_is_named_with_its_last_error_line(tmp_path):
    sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])
    sink._proc.stdin.write((3).to_bytes(8, "little") + b"abc")  # not whole doubles
    sink._proc.stdin.flush()
    with pytest.raises(ResultWriteError) as info:
        sink.close()
    assert str(info.value) == (f"{tmp_path / 'r.csv'}: the writer process failed (exit 1): "
                               "ValueError: bytes length not a multiple of item size")
    assert info.value.errno == errno.EIO


def test_write_csv_that_fails_ends_on_its_last_complete_row(tmp_path, monkeypatch):
    from ftcosim.master.sinks import write_csv

    data = np.array([(0.0, 1.0), (0.5, 2.0)], dtype=[("time", "f8"), ("x", "f8")])
    before = fds(tmp_path)
    monkeypatch.setattr(os, "write", Interrupting(len('"time","x"\n0.0,1.0\n0.')))
    with pytest.raises(KeyboardInterrupt):
        write_csv(tmp_path / "w.csv", data)
    monkeypatch.undo()
    assert (tmp_path / "w.csv").read_text() == '"time","x"\n0.0,1.0\n'
    assert fds(tmp_path) == before == 0  # the file was closed


def test_a_write_error_in_the_writer_process_is_named_and_keeps_complete_rows(tmp_path):
    """The writer process inherits a file-size limit (and SIGXFSZ ignored, so the write
    fails with EFBIG instead of killing it): it reports the error, the file keeps its rows."""
    import resource
    import signal

    limit = 200
    old_limit = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, old_limit[1]))
        sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])  # the child starts here
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old_limit)
        signal.signal(signal.SIGXFSZ, old_handler)
    sink.write(np.column_stack([np.arange(100) * 0.5, np.arange(100.0)]))
    with pytest.raises(ResultWriteError) as info:
        sink.close()
    assert str(info.value) == f"{tmp_path / 'r.csv'}: File too large"
    assert info.value.errno == errno.EFBIG
    text = (tmp_path / "r.csv").read_text()
    assert text.endswith("\n") and len(text) <= limit
    assert read_result(tmp_path / "r.csv")["x"].tolist() == list(range(text.count("\n") - 1))


def test_an_npz_that_cannot_be_packed_is_named_and_the_npy_is_kept(tmp_path, monkeypatch):
    def savez(fh, **columns):
        fh.write(b"PK partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    sink = NpzSink(tmp_path / "r.npz", ["time", "x"])
    sink.write(np.array([[0.0, 1.0]]))
    monkeypatch.setattr(np, "savez", savez)
    with pytest.raises(ResultWriteError) as info:
        sink.close()
    assert str(info.value) == f"{tmp_path / 'r.npz'}: No space left on device"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npy"]  # no part file left
    assert np.load(tmp_path / "r.npy")["x"].tolist() == [1.0]


def test_a_writer_process_that_hangs_is_killed_on_abort(tmp_path):
    import subprocess

    sink = ProcessCsvSink(tmp_path / "r.csv", ["time", "x"])
    real = sink._proc.communicate

    def communicate(timeout=None):
        if timeout is not None:  # as if the writer had not ended within the bound
            raise subprocess.TimeoutExpired(sink._proc.args, timeout)
        return real()

    killed = []
    real_kill = sink._proc.kill
    sink._proc.communicate = communicate
    sink._proc.kill = lambda: (killed.append(True), real_kill())
    sink.abort()
    assert killed == [True] and sink._proc.returncode is not None  # ended, not left running


def test_idle_cpus_without_an_affinity_call(monkeypatch):
    monkeypatch.delattr(os, "sched_getaffinity")  # macOS, Windows
    monkeypatch.setattr(os, "getloadavg", lambda: (0.5, 0.0, 0.0))
    monkeypatch.setattr(sinks_module, "_running_now", lambda: None)
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert sinks_module._idle_cpus() == 3.5
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown: one CPU
    assert sinks_module._idle_cpus() == 0.5


def test_open_sinks_that_fails_part_way_closes_what_it_opened(tmp_path):
    from ftcosim.master.sinks import open_sinks

    (tmp_path / "r.npy").mkdir()  # the second file cannot be created
    before = fds(tmp_path)
    with pytest.raises(ResultWriteError, match="r.npy"):
        open_sinks(tmp_path, "r", ["time", "x"], ["csv", "npy"])
    assert fds(tmp_path) == before == 0


def test_an_npz_whose_part_file_cannot_be_created_is_named(tmp_path, monkeypatch):
    def no_space(path, mode="r", *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    sink = NpzSink(tmp_path / "r.npz", ["time", "x"])
    sink.write(np.array([[0.0, 1.0]]))
    monkeypatch.setattr(sinks_module, "open", no_space, raising=False)
    with pytest.raises(ResultWriteError, match="r.npz: No space left on device"):
        sink.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npy"]
