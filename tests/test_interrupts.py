"""Ctrl-C and SIGTERM (issue 11 point 2): the run stops at a step boundary, keeps its results.

Signals are raised at known points (from the run's progress callback, in the main thread,
so the real handlers run) rather than after a delay: the tests do not depend on speed.
The subprocess tests wait for the run to write rows, then signal it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import numpy as np
import pytest
from fixtures.scenarios import paper_loop, write_chain

from ftcosim.master.interrupts import Interrupted, StopFlag, deferred_signals
from ftcosim.master.results import read_result
from ftcosim.master.runner import check_scenario, run_wiring

ROOT = Path(__file__).resolve().parents[1]

def chain(tmp_path: Path, mocks: Path, stop: float = 1.0) -> Path:
    return write_chain(tmp_path, mocks, f"stop = {stop}\nstep = 0.01")


def signal_at(k_signal: int, signum: int):
    """A progress callback that sends ``signum`` to this process once step k_signal is done."""
    def progress(k: int, _n: int) -> None:
        if k >= k_signal and not progress.sent:
            progress.sent = True
            os.kill(os.getpid(), signum)
    progress.sent = False
    return progress


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "reference"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_a_signal_stops_the_run_at_the_next_step_boundary(tmp_path, mocks, compiled, signum):
    wiring = check_scenario(chain(tmp_path, mocks))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with pytest.raises(Interrupted) as stopped:
        run_wiring(wiring, out=tmp_path / "o", progress=signal_at(31, signum),
                   compiled=compiled, chunk_rows=4)
    # progress ticks every step here (n // 200 = 0 -> 1): the signal arrives after step 31
    # and the loop stops after that step, before the next doStep
    exc = stopped.value
    assert exc.signum == signum and exc.time == pytest.approx(0.31)
    assert f"interrupted at t = 0.31 s ({signal.Signals(signum).name})" in str(exc)
    meta = json.loads((tmp_path / "o" / "chain.json").read_text())
    assert (meta["status"], meta["steps"], meta["error"]) == \
        ("interrupted", 31, "interrupted at t = 0.31 s")
    data = read_result(tmp_path / "o" / "chain.csv")
    assert len(data) == 32 and data["time"][-1] == pytest.approx(0.31)
    assert exc.result.status == "interrupted" and len(exc.result.data) == 32
    # the values are those of an uninterrupted run up to there
    full = run_wiring(check_scenario(chain(tmp_path, mocks)), compiled=compiled)
    assert exc.result.data.tobytes() == full.data[:32].tobytes()
    assert {s: signal.getsignal(s) for s in before} == before  # handlers restored


def test_the_fmus_are_freed_when_interrupted(tmp_path, mocks, monkeypatch):
    from ftcosim.master import system as system_module

    freed = []
    original = system_module.System.free

    def free(self):
        freed.append([n.name for n in self.nodes])
        return original(self)

    monkeypatch.setattr(system_module.System, "free", free)
    with pytest.raises(Interrupted):
        run_wiring(check_scenario(chain(tmp_path, mocks)), progress=signal_at(5, signal.SIGINT))
    assert freed and freed[0] == ["src", "int", "gain"]


def test_a_signal_after_the_last_step_still_stops_the_caller(tmp_path, mocks, monkeypatch):
    """A campaign must stop on Ctrl-C even if it lands in a run's final writes."""
    from ftcosim.master.stepper import Stepper

    advance = Stepper.advance

    def advance_then_signal(self):
        advance(self)
        os.kill(os.getpid(), signal.SIGINT)  # while the FMUs terminate and files close

    monkeypatch.setattr(Stepper, "advance", advance_then_signal)
    with pytest.raises(Interrupted) as stopped:
        run_wiring(check_scenario(chain(tmp_path, mocks, stop=0.2)), out=tmp_path / "o")
    assert stopped.value.result.status == "completed"
    assert len(stopped.value.result.data) == 21 and stopped.value.time == pytest.approx(0.2)
    assert json.loads((tmp_path / "o" / "chain.json").read_text())["status"] == "completed"


def test_deferred_signals_only_set_the_flag_and_restore_the_handlers():
    flag = StopFlag()
    before = signal.getsignal(signal.SIGINT)
    with deferred_signals(flag):
        os.kill(os.getpid(), signal.SIGINT)  # no KeyboardInterrupt here
        os.kill(os.getpid(), signal.SIGTERM)  # the first signal is the one reported
        assert flag.signum == signal.SIGINT and bool(flag)
    assert signal.getsignal(signal.SIGINT) is before


def test_an_ignored_signal_stays_ignored(monkeypatch):
    """``nohup`` and background jobs of a script ignore SIGINT: a run must not undo that."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        flag = StopFlag()
        with deferred_signals(flag):
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
        assert not flag
    finally:
        signal.signal(signal.SIGINT, previous)


def test_cli_prints_one_line_and_exits_130(tmp_path, mocks, monkeypatch, capsys):
    from ftcosim import cli
    from ftcosim.master import runner

    path = chain(tmp_path, mocks)
    real = runner.run_wiring
    monkeypatch.setattr(runner, "run_wiring", lambda w, **kw: real(
        w, **{**kw, "progress": signal_at(12, signal.SIGTERM)}))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 130
    out, err = capsys.readouterr()
    assert out == ""
    assert err == (f"ftcosim: interrupted at t = 0.12 s; results up to there in "
                   f"{tmp_path / 'o' / 'chain.csv'}\n")


def test_cli_interrupted_before_the_run_prints_one_line(tmp_path, mocks, monkeypatch, capsys):
    from ftcosim import cli
    from ftcosim.master import runner

    def stop(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "check_scenario", stop)
    assert cli.main(["run", str(chain(tmp_path, mocks))]) == 130
    assert capsys.readouterr().err == \
        "ftcosim: interrupted before the first step; nothing was run\n"
    with pytest.raises(KeyboardInterrupt):
        cli.main(["run", str(chain(tmp_path, mocks)), "--debug"])


def test_entry_point_handles_a_signal_while_importing(monkeypatch, capsys):
    from ftcosim import _entry

    class Importing(types.ModuleType):
        def __getattr__(self, name):
            raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "ftcosim.cli", Importing("ftcosim.cli"))
    before = signal.getsignal(signal.SIGTERM)
    try:
        assert _entry.main() == 130
    finally:
        signal.signal(signal.SIGTERM, before)
    assert capsys.readouterr().err == \
        "ftcosim: interrupted before the first step (while starting); nothing was run\n"


def test_importing_the_package_loads_nothing_heavy():
    """What makes the entry point's window before its handlers short."""
    code = ("import sys, ftcosim; print(sorted(m for m in ('numpy', 'fmpy', 'ftcosim.master') "
            "if m in sys.modules)); print(ftcosim.run.__module__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=ROOT)
    assert done.stdout.split("\n")[:2] == ["[]", "ftcosim.master.runner"]


# ---- the real command, signalled from outside ----------------------------------------------
@pytest.fixture(scope="module", params=["native", "python"])
def long_loop(request, tmp_path_factory) -> Path:
    """The paper loop, long enough to be signalled mid-run: 2000 s on the native FMUs
    (~30 s of wall), 60 s on the pythonfmu twins (~12 s), whose Python runs in the FMU."""
    fmus = request.getfixturevalue(f"{request.param}_fmus")
    stop = 2000.0 if request.param == "native" else 60.0
    return paper_loop(tmp_path_factory.mktemp("sigloop"), fmus,
                      lines=["[experiment]", f"stop = {stop}"])


def _rows(csv: Path) -> int:
    try:
        return csv.read_bytes().count(b"\n") - 1
    except FileNotFoundError:
        return -1


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_ftcosim_run_signalled_mid_run(long_loop, tmp_path, signum):
    out = tmp_path / "o"
    csv = out / "loop.csv"
    proc = subprocess.Popen([str(Path(sys.executable).parent / "ftcosim"), "run",
                             str(long_loop), "--out", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # wait for the first chunk of rows (not a deadline on speed: the bound only keeps a
        # broken run from hanging the suite; 60 s of pythonfmu loop take ~12 s here)
        limit = time.monotonic() + 300
        while _rows(csv) < 1 and proc.poll() is None and time.monotonic() < limit:
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and stdout == ""
    meta = json.loads((out / "loop.json").read_text())
    assert meta["status"] == "interrupted"
    t = meta["stop_time_reached"]
    assert stderr == f"ftcosim: interrupted at t = {t:.9g} s; results up to there in {csv}\n"
    data = read_result(csv)
    every = meta["scenario"]["record"]["every"]  # the last step is recorded whatever it is
    assert data["time"][-1] == t and 0 < t < meta["scenario"]["experiment"]["stop"]
    assert len(data) == 1 + -(-meta["steps"] // every)
    assert np.all(np.isfinite(data["plant.q[1]"]))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_ftcosim_signalled_while_importing(tmp_path, signum):
    """A signal while the command line is being imported: one line, exit 130.

    The child sends the signal to itself when fmpy's import starts (deep inside the import
    of ``ftcosim.cli``), so the test does not race the child. The interpreter's own start-up
    before ``site`` is imported (~10 ms) is outside any program's reach.
    """
    code = textwrap.dedent(f"""
        import importlib.abc, os, sys
        class SignalOnImport(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == "fmpy":
                    os.kill(os.getpid(), {int(signum)})
                return None
        sys.meta_path.insert(0, SignalOnImport())
        sys.argv = ["ftcosim", "check", sys.argv[1]]
        from ftcosim._entry import main
        sys.exit(main())
    """)
    done = subprocess.run([sys.executable, "-c", code, str(ROOT / "scenarios/paper.toml")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert (done.returncode, done.stdout) == (130, "")
    assert done.stderr == \
        "ftcosim: interrupted before the first step (while starting); nothing was run\n"


def test_the_controlled_stepper_stops_at_its_next_accepted_step(tmp_path, mocks):
    """Extrapolating (and adaptive) runs have their own loop: the same stop, same files."""
    path = chain(tmp_path, mocks, stop=5.0)
    text = path.read_text().replace("step = 0.01", 'step = 0.01\nalgorithm = "jacobi"\n'
                                    "extrapolation = 1")
    path.write_text(text)
    wiring = check_scenario(path)
    # this stepper reports progress every 100 accepted steps: the signal comes at t = 1
    with pytest.raises(Interrupted) as stopped:
        run_wiring(wiring, out=tmp_path / "o", progress=signal_at(1, signal.SIGINT))
    assert stopped.value.time == pytest.approx(1.0)
    meta = json.loads((tmp_path / "o" / "chain.json").read_text())
    assert meta["status"] == "interrupted" and meta["stop_time_reached"] == pytest.approx(1.0)
    data = read_result(tmp_path / "o" / "chain.csv")
    assert len(data) == 101 and data["time"][-1] == pytest.approx(1.0)
