"""Results streamed to disk (issue 11 point 3) and the result formats (issue 10).

Chunks are flushed during the run, the JSON says ``running`` until the run ends, an
output folder that cannot be written is found before any FMU is loaded, write errors name
the file and leave complete rows, a failed run's results end on its last good step
whatever ``record.every`` is, and the CSV is byte for byte what ``numpy.savetxt`` wrote.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.scenarios import write_chain

import ftcosim
from ftcosim.master import sinks as sinks_module
from ftcosim.master.errors import SimulationError
from ftcosim.master.rawfile import ResultWriteError
from ftcosim.master.results import read_result
from ftcosim.master.runner import check_scenario, run_wiring
from ftcosim.master.sampling import Recorder
from ftcosim.master.sinks import (
    AUTO_PROCESS_VALUES,
    CsvSink,
    NpySink,
    ProcessCsvSink,
    ThreadedSink,
    choose_writer,
    open_sinks,
    write_csv,
)
from ftcosim.master.slaves import Slave
from ftcosim.master.system import build_system

SINE = """
[signals."int.w[1]"]
type = "sine"
amplitude = 0.5
"""

FAIL = """
[experiment]
stop = 1.0
step = 0.001

[components.src]
fmu = "{m}/Source.fmu"
[components.fail]
fmu = "{m}/Fail.fmu"
parameters = {{ mode = {mode}, fail_time = 0.0825 }}

[connections]
"src.y" = "fail.u"

[record]
every = 10
"""


def chain(tmp_path: Path, mocks: Path, stop: float = 1.0, extra: str = "") -> Path:
    return write_chain(tmp_path, mocks, f"stop = {stop}\nstep = 0.01",
                       SINE + textwrap.dedent(extra))


def test_csv_holds_the_shortest_text_of_each_double(tmp_path):
    rng = np.random.default_rng(3)
    plain = rng.normal(size=(500, 5)) * 10.0 ** rng.integers(-300, 300, size=(500, 5))
    plain[3, 1], plain[7, 2], plain[9, 0] = np.nan, np.inf, -0.0
    plain[10] = [0.0, 1.0, -1.0, 1e-320, 123456789.0]
    plain[11] = [0.003, 0.1 + 0.2, 1e-05, 5e-324, 1.7976931348623157e308]
    names = ["time", 'a "quoted" name', "x[1]", "y.z", "w"]
    header = ",".join('"' + n.replace('"', '""') + '"' for n in names)
    lines = [header] + [",".join(repr(float(x)) for x in row) for row in plain]
    (tmp_path / "ref.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert lines[12] == "0.003,0.30000000000000004,1e-05,5e-324,1.7976931348623157e+308"
    data = np.ascontiguousarray(plain).view([(n, "f8") for n in names]).reshape(-1)
    write_csv(tmp_path / "ours.csv", data)
    assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    sink = CsvSink(tmp_path / "chunks.csv", names)
    for start in range(0, 500, 37):
        sink.write(plain[start:start + 37])
    sink.close()
    assert (tmp_path / "chunks.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    back = read_result(tmp_path / "ours.csv")
    assert back.tobytes() == data.tobytes()


def test_chunked_run_streams_the_same_bytes(tmp_path, mocks):
    path = chain(tmp_path, mocks)
    whole = run_wiring(check_scenario(path), out=tmp_path / "whole")
    seen = []

    def progress(k: int, n: int) -> None:
        # during the run: the CSV holds complete rows of the chunks flushed so far
        text = (tmp_path / "small" / "chain.csv").read_text()
        seen.append(text.count("\n") - 1)
        assert text.endswith("\n")
        meta = json.loads((tmp_path / "small" / "chain.json").read_text())
        assert meta["status"] == "running"

    small = run_wiring(check_scenario(path), out=tmp_path / "small", chunk_rows=7,
                       progress=progress)
    assert (tmp_path / "small" / "chain.csv").read_bytes() == \
        (tmp_path / "whole" / "chain.csv").read_bytes()
    assert small.data.tobytes() == whole.data.tobytes()
    assert max(seen) > 0 and sorted(seen) == seen and all(r % 7 == 0 for r in seen)
    meta = json.loads((tmp_path / "small" / "chain.json").read_text())
    assert meta["status"] == "completed" and meta["steps"] == 100


@pytest.mark.parametrize("fmt", ["npy", "npz", "csv,npz"])
def test_binary_formats_load_back(tmp_path, mocks, fmt):
    path = chain(tmp_path, mocks)
    ref = run_wiring(check_scenario(path), out=tmp_path / "csv")
    res = run_wiring(check_scenario(path), out=tmp_path / "bin", result_format=fmt,
                     chunk_rows=16)
    assert res.data.tobytes() == ref.data.tobytes()
    for name in fmt.split(","):
        back = read_result(res.paths[name])
        assert back.dtype.names == ref.data.dtype.names
        assert back.tobytes() == ref.data.tobytes()
    if "npz" in fmt:
        with np.load(res.paths["npz"]) as npz:
            np.testing.assert_array_equal(npz["gain.y"], ref["gain.y"])
        assert not (tmp_path / "bin" / "chain.npy").exists()
    if fmt == "csv,npz":
        assert (tmp_path / "bin" / "chain.csv").read_bytes() == \
            (tmp_path / "csv" / "chain.csv").read_bytes()


def test_record_format_in_the_scenario_and_on_the_command_line(tmp_path, mocks, capsys):
    from ftcosim.cli import main

    path = chain(tmp_path, mocks, stop=0.1, extra="""
        [record]
        format = "npz"
    """)
    assert check_scenario(path).scenario.record.format == ("npz",)
    assert main(["run", str(path), "--out", str(tmp_path / "a")]) == 0
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["chain.json", "chain.npz"]
    assert str(tmp_path / "a" / "chain.npz") in capsys.readouterr().out
    # --format overrides the scenario's; the printed line names every file written
    assert main(["run", str(path), "--out", str(tmp_path / "b"), "--format", "csv,npy"]) == 0
    said = capsys.readouterr().out
    assert f"{tmp_path / 'b' / 'chain.csv'}, {tmp_path / 'b' / 'chain.npy'}" in said
    assert read_result(tmp_path / "b" / "chain.npy").tobytes() == \
        read_result(tmp_path / "a" / "chain.npz").tobytes()
    meta = json.loads((tmp_path / "b" / "chain.json").read_text())
    assert meta["result_files"] == ["chain.csv", "chain.npy"]


@pytest.mark.parametrize("value, said", [
    ('"xls"', "[record] format = 'xls': result format 'xls' unknown; allowed: csv, npy, npz"),
    ("3", "[record] format = 3: must be a string"),
    ("[]", "[record] format = []: no result format given"),
])
def test_bad_record_format_is_a_schema_problem(tmp_path, mocks, value, said):
    path = chain(tmp_path, mocks, extra=f"""
        [record]
        format = {value}
    """)
    with pytest.raises(ftcosim.ScenarioError, match=re.escape(said)):
        check_scenario(path)


def test_run_swaps_a_component_like_the_fmu_option(tmp_path, mocks):
    """``ftcosim.run(swap=...)`` is ``--fmu comp=path``: the swap is checked and run."""
    path = chain(tmp_path, mocks, stop=0.05)
    plain = ftcosim.run(path)
    copy = tmp_path / "copy" / "Gain.fmu"
    copy.parent.mkdir()
    copy.write_bytes((mocks / "Gain.fmu").read_bytes())
    swapped = ftcosim.run(path, swap={"gain": copy})
    assert swapped.data.tobytes() == plain.data.tobytes()
    assert swapped.meta["scenario"]["components"]["gain"]["fmu"] == str(copy)
    with pytest.raises(ftcosim.ScenarioError, match="src.y") as err:
        ftcosim.run(path, swap={"src": mocks / "Integrator.fmu"})
    assert "Integrator.fmu" in str(err.value)


def test_npy_is_valid_during_the_run(tmp_path, mocks):
    rows = []

    def progress(k: int, n: int) -> None:
        rows.append(len(np.load(tmp_path / "o" / "chain.npy")))

    run_wiring(check_scenario(chain(tmp_path, mocks)), out=tmp_path / "o",
               result_format="npy", chunk_rows=10, progress=progress)
    assert max(rows) >= 10 and all(r % 10 == 0 for r in rows)


def test_keep_data_false_reads_back_from_the_file(tmp_path, mocks):
    path = chain(tmp_path, mocks)
    ref = run_wiring(check_scenario(path))
    for fmt in ("csv", "npz"):
        res = run_wiring(check_scenario(path), out=tmp_path / fmt, keep_data=False,
                         result_format=fmt, chunk_rows=8)
        assert res._data is None
        assert res.data.tobytes() == ref.data.tobytes()


@pytest.mark.parametrize("writer", ["thread", "process"])
def test_background_writers_write_the_same_files(tmp_path, mocks, writer):
    path = chain(tmp_path, mocks)
    run_wiring(check_scenario(path), out=tmp_path / "a", chunk_rows=5, writer="inline")
    run_wiring(check_scenario(path), out=tmp_path / "b", chunk_rows=5, writer=writer,
               result_format="csv,npy")
    assert (tmp_path / "a" / "chain.csv").read_bytes() == \
        (tmp_path / "b" / "chain.csv").read_bytes()


def test_memory_does_not_grow_with_the_stop_time(tmp_path, mocks):
    system = build_system(check_scenario(chain(tmp_path, mocks)))
    rec = Recorder(system, 10**15, 1)
    assert rec.cap * len(rec.names) * 8 <= 2**20  # one chunk of 1 MiB (CHUNK_BYTES)
    system.free()


def test_unwritable_output_folder_fails_before_any_fmu_is_loaded(tmp_path, mocks,
                                                                 monkeypatch):
    loaded = []
    original = Slave._load
    monkeypatch.setattr(Slave, "_load", lambda self, cls: (loaded.append(self.name),
                                                           original(self, cls))[1])
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    wiring = check_scenario(chain(tmp_path, mocks))
    with pytest.raises(ResultWriteError) as exc:
        run_wiring(wiring, out=blocker)
    assert str(blocker) in str(exc.value)
    assert isinstance(exc.value, OSError)
    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "chain.csv").mkdir()  # the CSV cannot be created
    with pytest.raises(ResultWriteError) as exc:
        run_wiring(wiring, out=folder)
    assert "chain.csv" in str(exc.value)
    assert loaded == []


@pytest.mark.parametrize("mode", [1, 3])
def test_failed_run_ends_on_its_last_good_step(tmp_path, mocks, mode):
    path = tmp_path / "fail.toml"
    path.write_text(FAIL.format(m=mocks, mode=mode))
    with pytest.raises(SimulationError) as exc:
        ftcosim.run(path, out=tmp_path / "o")
    res = exc.value.result
    t = res["time"]
    # the step from t = 0.083 fails (mode 1) or its output is NaN (mode 3): 0.083 is the
    # last good step, recorded although record.every = 10 samples 0.08 and 0.09 only
    assert abs(t[-1] - 0.083) < 1e-12 and abs(t[-2] - 0.08) < 1e-12
    text = (tmp_path / "o" / "fail.csv").read_text()
    assert text.endswith("\n") and text.count("\n") == len(t) + 1
    meta = json.loads((tmp_path / "o" / "fail.json").read_text())
    assert meta["status"] == "failed" and "fail" in meta["error"]
    # mode 3: the steps reached 0.084, whose recorded output was the NaN
    assert meta["stop_time_reached"] == pytest.approx(0.083 if mode == 1 else 0.084)


def test_interrupted_run_keeps_its_results(tmp_path, mocks):
    def progress(k: int, n: int) -> None:
        if k > 30:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_wiring(check_scenario(chain(tmp_path, mocks)), out=tmp_path / "o",
                   progress=progress, chunk_rows=4)
    meta = json.loads((tmp_path / "o" / "chain.json").read_text())
    assert meta["status"] == "interrupted"
    data = read_result(tmp_path / "o" / "chain.csv")
    assert data["time"][-1] == pytest.approx(0.01 * meta["steps"])
    assert len(data) == meta["steps"] + 1


WRITE_LIMIT = r"""
import json, resource, sys
from pathlib import Path
import ftcosim
from ftcosim.master.errors import SimulationError
ftcosim.run(sys.argv[1], stop=0.02)  # FMUs extracted (once per process) before the limit
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
try:
    ftcosim.run(sys.argv[1], out=sys.argv[2])
except SimulationError as exc:
    print(json.dumps({{"error": str(exc), "rows": len(exc.result.data)}}))
    sys.exit(1)
print(json.dumps({{"error": None}}))
"""


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE")
def test_file_size_limit_names_the_file_and_leaves_complete_rows(tmp_path, mocks):
    path = chain(tmp_path, mocks, stop=20.0)
    limit = 60_000
    script = tmp_path / "limited.py"
    script.write_text(WRITE_LIMIT.format(limit=limit))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, str(script), str(path), str(tmp_path / "o")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 1 and proc.stdout.strip(), proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    csv = tmp_path / "o" / "chain.csv"
    assert str(csv) in out["error"] and "File too large" in out["error"]
    text = csv.read_text()
    assert text.endswith("\n") and len(text.encode()) <= limit
    rows = text.splitlines()[1:]
    assert rows and all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
    meta = json.loads((tmp_path / "o" / "chain.json").read_text())
    assert meta["status"] == "failed" and str(csv) in meta["error"]


def test_npy_sink_after_a_failed_write_is_loadable(tmp_path):
    sink = NpySink(tmp_path / "x.npy", ["time", "a"])
    sink.write(np.arange(10.0).reshape(5, 2))
    sink._file.good -= 4  # as if the last row had been cut short
    sink.abort()
    back = np.load(tmp_path / "x.npy")
    assert len(back) == 4 and back["a"][-1] == 7.0


# ---- which writer formats the CSV ------------------------------------------------------
@pytest.mark.parametrize("writer,values,idle,want", [
    (True, 0, 0.0, "thread"), (None, 10**9, 2.0, "inline"), (False, 10**9, 2.0, "inline"),
    ("inline", 10**9, 2.0, "inline"), ("thread", 0, 0.0, "thread"),
    ("process", 0, 0.0, "process"),
    ("auto", AUTO_PROCESS_VALUES - 1, 2.0, "inline"), ("auto", AUTO_PROCESS_VALUES, 1.0, "process"),
    ("auto", AUTO_PROCESS_VALUES, 0.99, "inline"), ("auto", 10**9, 0.5, "inline")])
def test_the_writer_is_chosen_by_the_csv_size_and_idle_cpus(monkeypatch, writer, values, idle,
                                                            want):
    monkeypatch.setattr(sinks_module, "_idle_cpus", lambda: idle)
    assert choose_writer(writer, values) == want


def test_an_unknown_writer_is_refused():
    with pytest.raises(ValueError, match="^writer 'fast' unknown; allowed: inline, thread, "
                                         "process, auto$"):
        choose_writer("fast", 0)


def test_idle_cpus_are_the_usable_cpus_minus_the_load(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 5} if pid == 0 else {0})
    monkeypatch.setattr(os, "getloadavg", lambda: (0.75, 9.0, 9.0))
    monkeypatch.setattr(sinks_module, "_running_now", lambda: 2.0)
    assert sinks_module._idle_cpus() == 2.25
    # Runs one after the other: their own past minute is load, but only this one runs now.
    monkeypatch.setattr(os, "getloadavg", lambda: (1.3, 9.0, 9.0))
    monkeypatch.setattr(sinks_module, "_running_now", lambda: 1.0)
    assert sinks_module._idle_cpus() == 2.0
    monkeypatch.setattr(sinks_module, "_running_now", lambda: None)  # no /proc/loadavg
    assert sinks_module._idle_cpus() == 3 - 1.3
    monkeypatch.delattr(os, "getloadavg")  # neither (e.g. Windows): assume busy
    assert sinks_module._idle_cpus() == 0.0
    monkeypatch.setattr(sinks_module, "_running_now", lambda: 3.0)
    assert sinks_module._idle_cpus() == 0.0


def test_the_tasks_running_now_come_from_proc_loadavg():
    now = sinks_module._running_now()
    if not Path("/proc/loadavg").is_file():
        assert now is None
        return
    assert now is not None and now >= 1.0  # this test itself runs


@pytest.mark.parametrize("mode,kinds", [
    (False, [CsvSink, NpySink]), ("inline", [CsvSink, NpySink]),
    ("auto", [CsvSink, NpySink]),  # open_sinks is given the choice already made
    ("thread", [ThreadedSink, ThreadedSink]), (True, [ThreadedSink, ThreadedSink]),
    ("process", [ProcessCsvSink, NpySink])])
def test_open_sinks_makes_the_sinks_of_the_writer(tmp_path, mode, kinds):
    default = open_sinks(tmp_path, "d", ["time", "x"], ["csv", "npy"])
    assert [type(s) for s in default] == [CsvSink, NpySink]  # inline unless asked
    for s in default:
        s.close()
    sinks = open_sinks(tmp_path, "r", ["time", "x"], ["csv", "npy"], threaded=mode)
    try:
        assert [type(s) for s in sinks] == kinds
        assert [s.format for s in sinks] == ["csv", "npy"]
        for s in sinks:
            if isinstance(s, ThreadedSink):
                assert type(s.sink) is {"csv": CsvSink, "npy": NpySink}[s.format]
            s.write(np.array([[0.0, 1.5], [0.1, 2.5]]))
    finally:
        for s in sinks:
            s.close()
    assert read_result(tmp_path / "r.csv").tobytes() == read_result(tmp_path / "r.npy").tobytes()
    assert list(read_result(tmp_path / "r.csv")["x"]) == [1.5, 2.5]
