"""Recorder behaviours the mutation run once listed as "equivalent" (issue 26).

Times that collapse in floating point (start = 1e16, step = 1: t_1 == t_0) are recorded
once each, by the compiled loop, the reference interpreter and a failed run's last held
point; rows reach the sinks in chunks of 1 MiB (2**20 / 8 / columns rows, at least 64,
never more than the run needs), which is what a killed run can lose; the status JSON is
written whole, with the usual file mode, even when it was removed during the run; a
script that never closes a threaded writer still exits.
"""
from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import ftcosim
from ftcosim.master import check_scenario
from ftcosim.master.errors import SimulationError
from ftcosim.master.runner import run_wiring
from ftcosim.master.sampling import Recorder
from ftcosim.master.sinks import CsvSink, ThreadedSink

ROOT = Path(__file__).resolve().parents[1]
T0 = 1e16  # the spacing of doubles is 2 here: t0 + 1 == t0


def collapsing(folder: Path, mocks: Path, extra: str = "") -> Path:
    path = folder / "s.toml"
    path.write_text(f"[experiment]\nstart = {T0!r}\nstop = {T0 + 8!r}\nstep = 1.0\n"
                    f'[components.gain]\nfmu = "{mocks}/Gain.fmu"\n'
                    f"start = {{ u = 10.0 }}\n" + extra)
    return path


@pytest.mark.parametrize("compiled", [True, False])
def test_a_time_that_collapses_in_floating_point_is_recorded_once(
        tmp_path: Path, mocks: Path, compiled: bool) -> None:
    grid = [T0 + k * 1.0 for k in range(9)]
    assert grid[1] == grid[0] and len(set(grid)) == 5  # the premise
    res = run_wiring(check_scenario(collapsing(tmp_path, mocks)), compiled=compiled)
    assert list(res["time"]) == sorted(set(grid))  # strictly increasing, each time once


def test_a_failed_runs_held_point_at_a_recorded_time_is_not_recorded_again(
        tmp_path: Path, mocks: Path) -> None:
    """every = 3: points 0 and 3 are recorded, 4 is held. A scale event from point 4
    overflows gain.u (10 * 1e308): the run fails in the step from point 4, whose held row
    has the time of point 3 (t_3 == t_4): the result ends at point 3, once. (gain.y is
    exchanged, so the recorder reads it without setting gain's inputs again.)"""
    path = collapsing(tmp_path, mocks, f"""
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"gain.y" = "int.u"
[record]
every = 3
[[events]]
target = "gain.u"
action = "scale"
value = 1e308
start = {T0 + 4!r}
""")
    with pytest.raises(SimulationError, match="non-finite") as err:
        run_wiring(check_scenario(path), out=tmp_path / "out")
    assert list(err.value.result["time"]) == [T0, T0 + 4]
    grid = [T0 + k * 1.0 for k in range(5)]
    assert grid[4] == grid[3] == T0 + 4  # the premise


# ---- chunks ----------------------------------------------------------------------------
class Blocks:
    """A sink that keeps the number of rows of every block written to it."""

    format = "test"
    path = Path("blocks")

    def __init__(self) -> None:
        self.rows: list[int] = []

    def write(self, block: np.ndarray) -> None:
        self.rows.append(len(block))

    def close(self) -> None:
        pass

    def abort(self) -> None:
        pass


def recorded(columns: int, n_steps: int, every: int = 1, points: int | None = None) -> list[int]:
    """The block sizes a recorder of ``columns`` columns (time included) hands its sink
    over ``points`` sampled points (default: the whole run)."""
    names = [f"y{i}" for i in range(columns - 1)]
    node = SimpleNamespace(name="c", out_names=names, out_offset=0)
    ports = [SimpleNamespace(name=f"c.{n}", component="c",
                             var=SimpleNamespace(name=n, type="Real", valueReference=i))
             for i, n in enumerate(names)]
    system = SimpleNamespace(wiring=SimpleNamespace(record=ports), nodes=[node],
                             stage=(ctypes.c_double * len(names))())
    sink = Blocks()
    rec = Recorder(system, n_steps, every, sinks=[sink], keep=False)  # type: ignore[arg-type]
    rec.bind()
    for k in range(n_steps + 1 if points is None else points):
        rec.sample(k, 0.1 * k, final=k == n_steps)
    rec.close()
    return sink.rows


def test_rows_reach_the_files_in_chunks_of_one_mebibyte() -> None:
    """At most 1 MiB of rows waits in memory (what a killed run can lose): 2**20 / 8 / 100
    = 1310 rows of 100 columns, 64 rows at least (5000 columns), and a short run in one
    block (its points and a spare row or two)."""
    assert recorded(100, 10**6, points=3000) == [1310, 1310, 380]
    assert recorded(5000, 10**6, points=130) == [64, 64, 2]
    assert recorded(100, 1000) == [1001]
    assert recorded(3, 99, every=3) == [34]


# ---- the status JSON -------------------------------------------------------------------
def test_a_status_json_removed_during_the_run_is_written_whole(tmp_path: Path,
                                                               mocks: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f'[experiment]\nstop = 1.0\nstep = 0.01\n[components.gain]\n'
                    f'fmu = "{mocks}/Gain.fmu"\n')
    out = tmp_path / "out"
    removed: list[Path] = []

    def remove_the_json(done: int, total: int) -> None:
        if not removed:
            (status,) = out.glob("*.json")
            status.unlink()
            removed.append(status)

    old = os.umask(0o022)
    try:
        res = ftcosim.run(path, out=out, progress=remove_the_json)
    finally:
        os.umask(old)
    assert res.status == "completed"
    (status,) = removed
    assert json.loads(status.read_text())["status"] == "completed"
    assert status.stat().st_mode & 0o777 == 0o644  # 0o666 less the umask, as open() makes


# ---- the threaded writer ---------------------------------------------------------------
def test_a_script_that_never_closes_its_threaded_writer_still_exits(tmp_path: Path) -> None:
    """The writer thread is a daemon: it never holds a process at exit (here, and in a
    child process that exits without closing its sink)."""
    sink = ThreadedSink(CsvSink(tmp_path / "here.csv", ["time", "y"]))
    try:
        (writer,) = [t for t in threading.enumerate() if t.name == "ftcosim-writer-here.csv"]
        assert writer.daemon
    finally:
        sink.close()
    code = textwrap.dedent(f"""
        import numpy as np
        from ftcosim.master.sinks import CsvSink, ThreadedSink
        sink = ThreadedSink(CsvSink({str(tmp_path / "r.csv")!r}, ["time", "y"]))
        sink.write(np.zeros((3, 2)))
        print("done")
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, cwd=ROOT, env=env)
    assert (done.returncode, done.stdout) == (0, "done\n"), done.stderr
