"""Issue 22: FMUs that crash or hang, out of process and in process.

Layers: the isolated slave against the in-process one (same bits, FMI 2 and 3, fixed and
adaptive steps); misbehaving C FMUs (tests/fixtures/badplant, built here) run through the
command line: exit code, the one line, the rows on disk up to the fault, the JSON; the
campaign rows; a stress run without leaked processes, descriptors or shared memory.
In-process crashes and Ctrl-C run in a child interpreter (they end the process).
"""
from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fixtures.badplant.build_badplant import build

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
FMUS = ROOT / "fmus"
PY = sys.executable


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("badplant")
    return {m: build(folder, m) for m in ("crash", "exit", "abort", "hang", "nan", "slow")}


@pytest.fixture(autouse=True, scope="module")
def _no_children_left():
    yield
    from ftcosim.master.hostpool import shutdown_hosts

    shutdown_hosts()


def _scenario(tmp_path: Path, name: str, experiment: str = "", plant: str = "") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'extends = "{PAPER}"\n[experiment]\nstop = 1.0\n{experiment}\n'
                    f"[components.plant]\n{plant}\n", encoding="utf-8")
    return path


def _rows(csv: Path) -> np.ndarray:
    from ftcosim.master import read_csv

    return read_csv(csv)["time"]


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str]]:
    from ftcosim.cli import main

    code = main(["run", *map(str, args)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("ftcosim")]
    return code, err


# ---- the same bits ------------------------------------------------------------------------
def _isolated(wiring, which="all"):
    from ftcosim.master.runner import isolate_components

    return isolate_components(wiring, which)


@pytest.mark.parametrize("compiled", [True, False])
def test_isolated_paper_loop_is_bit_identical(compiled: bool) -> None:
    from ftcosim.master.runner import check_scenario, run_wiring

    inproc = run_wiring(check_scenario(PAPER, stop=0.5), compiled=compiled)
    isolated = run_wiring(_isolated(check_scenario(PAPER, stop=0.5)), compiled=compiled)
    assert len(inproc.data) == 51
    assert isolated.data.tobytes() == inproc.data.tobytes()


def test_isolated_fmi3_and_adaptive_steps_are_bit_identical(tmp_path: Path) -> None:
    """FMI 3 FMUs (doStep flags, Int64 enumerations) and step control, whose rollback
    saves and restores every FMU's state through the child."""
    from ftcosim.master.runner import check_scenario, run_wiring

    lines = [f'extends = "{PAPER}"', "[experiment]", "stop = 0.05",
             'step_control = "adaptive"']
    for comp, fmu in (("reference", "Reference"), ("controller", "Controller"),
                      ("actuator", "Actuator"), ("plant", "Plant")):
        lines += [f"[components.{comp}]", f'fmu = "{FMUS / "fmi3" / fmu}.fmu"']
    path = tmp_path / "fmi3_adaptive.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    inproc = run_wiring(check_scenario(path))
    isolated = run_wiring(_isolated(check_scenario(path)))
    assert inproc.meta["step_control"] == isolated.meta["step_control"]
    assert isolated.data.tobytes() == inproc.data.tobytes()


def test_isolate_names_an_unknown_component() -> None:
    from ftcosim.master import ScenarioError
    from ftcosim.master.runner import check_scenario

    with pytest.raises(ScenarioError, match="--isolate plnt: no component 'plnt'"):
        _isolated(check_scenario(PAPER, stop=0.1), "plnt")


def test_schema_refuses_bad_process_and_timeouts(tmp_path: Path) -> None:
    from ftcosim.master import ScenarioError, load_scenario

    path = _scenario(tmp_path, "bad", "call_timeout = -1\nrun_timeout = true",
                     'process = "elsewhere"\ncall_timeout = "5"')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    text = "\n".join(info.value.problems)
    assert "[experiment] call_timeout = -1 must be a number of seconds > 0" in text
    assert "[experiment] run_timeout = True must be a number of seconds > 0" in text
    assert "[components.plant] process = 'elsewhere' unknown; allowed: same, separate" in text
    assert "[components.plant] call_timeout = '5' must be a number of seconds > 0" in text


# ---- isolated faults: one line, exit 1, rows to the fault ---------------------------------
@pytest.mark.parametrize(("mode", "cause"), [("crash", "SIGSEGV"), ("exit", "exit 3"),
                                             ("abort", "SIGABRT")])
def test_isolated_crash_is_one_line_and_keeps_rows(tmp_path: Path, bad: dict[str, Path],
                                                   capsys: pytest.CaptureFixture[str],
                                                   mode: str, cause: str) -> None:
    out = tmp_path / "out"
    code, err = _cli(capsys, PAPER, "--stop", "1", "--out", out, "--fmu",
                     f"plant={bad[mode]}", "--isolate", "plant")
    name = bad[mode].name
    assert code == 1
    assert err == [f"ftcosim: error: component 'plant' ({name}) crashed in fmi2DoStep at "
                   f"t = 0.5 s ({cause}); results up to t = 0.5 s in {out / 'paper.csv'}"]
    t = _rows(out / "paper.csv")
    assert t[-1] == 0.5 and len(t) == 51  # every 10th point of 1 ms steps, none lost
    meta = json.loads((out / "paper.json").read_text(encoding="utf-8"))
    assert meta["status"] == "failed" and f"({cause})" in meta["error"]


def test_isolated_nan_is_named(tmp_path: Path, bad: dict[str, Path],
                               capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cli(capsys, PAPER, "--stop", "1", "--out", tmp_path, "--fmu",
                     f"plant={bad['nan']}", "--isolate", "plant")
    assert code == 1
    assert err[0] == "ftcosim: error: component 'plant' failed at t = 0.5 s: non-finite value " \
                     "in q[1]"


def test_isolated_hang_ends_at_call_timeout(tmp_path: Path, bad: dict[str, Path],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, "hang", "call_timeout = 1.0",
                     f'fmu = "{bad["hang"]}"\nprocess = "separate"')
    began = time.monotonic()
    code, err = _cli(capsys, path, "--out", tmp_path / "out")
    assert time.monotonic() - began < 30
    assert code == 1
    assert err == ["ftcosim: error: component 'plant' (HangPlant.fmu) did not return from "
                   "fmi2DoStep at t = 0.5 s within call_timeout = 1 s; its process was killed;"
                   f" results up to t = 0.5 s in {tmp_path / 'out' / 'hang.csv'}"]
    assert _rows(tmp_path / "out" / "hang.csv")[-1] == 0.5


def test_a_3s_call_within_its_timeout_completes(tmp_path: Path, bad: dict[str, Path],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """The plant sleeps 3 s at t = 0.5 s; the timeout is 6 s, so the run completes, and
    while it sleeps the rows before it are on disk and the JSON says running."""
    path = _scenario(tmp_path, "slow", "", f'fmu = "{bad["slow"]}"\ncall_timeout = 6.0\n'
                     'process = "separate"')
    out = tmp_path / "out"
    proc = subprocess.Popen(_command([path, "--out", out]), cwd=ROOT, stderr=subprocess.PIPE,
                            text=True)
    seen = None
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            meta = json.loads((out / "slow.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            meta = {}
        if meta.get("status") == "running" and (meta.get("time_written") or 0) >= 0.5:
            seen = (meta, _rows(out / "slow.csv"))
            break
        time.sleep(0.05)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert seen is not None, "the rows before the long call never reached the disk"
    assert seen[1][-1] == 0.5 and seen[0]["time_written"] == 0.5
    assert _rows(out / "slow.csv")[-1] == 1.0


# ---- in process: a child interpreter, as the crash ends it --------------------------------
def _command(args: list[Any]) -> list[str]:
    """``ftcosim run args`` in a child interpreter, SIGINT handled as in a terminal (a
    shell without job control starts children with SIGINT ignored)."""
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            f"from ftcosim.cli import main; sys.exit(main({['run', *map(str, args)]!r}))")
    return [PY, "-c", code]


def _child(args: list[Any]) -> tuple[int, str]:
    proc = subprocess.run(_command(args), cwd=ROOT, stderr=subprocess.PIPE, text=True,
                          timeout=60)
    return proc.returncode, proc.stderr


@pytest.mark.parametrize(("mode", "sig"), [("crash", signal.SIGSEGV),
                                           ("abort", signal.SIGABRT)])
def test_in_process_crash_writes_rows_and_json(tmp_path: Path, bad: dict[str, Path],
                                               mode: str, sig: int) -> None:
    code, err = _child([PAPER, "--stop", "1", "--out", tmp_path, "--fmu",
                           f"plant={bad[mode]}"])
    assert code == -sig  # the signal still ends the process, after the handler
    name = signal.Signals(sig).name
    assert f"ftcosim: error: component 'plant' ({bad[mode].name}) crashed in fmi2DoStep at " \
           f"t = 0.5 s ({name}); results up to t = 0.5 s in {tmp_path / 'paper.csv'}" in err
    assert _rows(tmp_path / "paper.csv")[-1] == 0.5
    meta = json.loads((tmp_path / "paper.json").read_text(encoding="utf-8"))
    assert meta["status"] == "failed" and name in meta["error"]


def test_in_process_call_timeout_ends_the_process(tmp_path: Path, bad: dict[str, Path]) -> None:
    path = _scenario(tmp_path, "slow", "call_timeout = 1.0", f'fmu = "{bad["slow"]}"')
    code, err = _child([path, "--out", tmp_path / "out"])
    assert code == 1
    assert ("ftcosim: error: component 'plant' (SlowPlant.fmu) did not return from fmi2DoStep"
            " at t = 0.5 s within call_timeout = 1 s; a call in the master's process cannot be"
            " stopped, so the master ends; results up to t = 0.5 s in "
            f"{tmp_path / 'out' / 'slow.csv'}") in err
    assert json.loads((tmp_path / "out" / "slow.json").read_text())["status"] == "failed"


@pytest.mark.parametrize(("isolate", "signals"), [(True, 1), (False, 1), (False, 2)])
def test_ctrl_c_ends_a_hung_call(tmp_path: Path, bad: dict[str, Path], isolate: bool,
                                 signals: int) -> None:
    """One Ctrl-C ends a run hung in doStep about 2 s later, a second one at once."""
    out = tmp_path / "out"
    args = [PAPER, "--stop", "1", "--out", out, "--fmu", f"plant={bad['hang']}"]
    args += ["--isolate", "plant"] if isolate else []
    deadline = time.monotonic() + 60
    mark = tmp_path / "hanging"  # the FMU creates it as it starts to hang
    proc = subprocess.Popen(_command(args), cwd=ROOT, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MISBEHAVE_HANG_MARK": str(mark)})
    while time.monotonic() < deadline and not mark.is_file():
        time.sleep(0.05)
    assert mark.is_file(), "the run never reached the hang"
    time.sleep(0.3)  # the watchdog names an in-process call once seen on two ticks
    sent = time.monotonic()
    for i in range(signals):
        if i:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=30)[1]
    took, code = time.monotonic() - sent, proc.returncode
    assert code == 130, err
    assert took < (1.5 if signals == 2 else 5.0)  # 2 s grace, plus a loaded machine's slack
    assert err.strip().splitlines()[-1] == (
        "ftcosim: interrupted while component 'plant' was in fmi2DoStep at t = 0.5 s; "
        f"results up to t = 0.5 s in {out / 'paper.csv'}")
    assert _rows(out / "paper.csv")[-1] == 0.5
    assert json.loads((out / "paper.json").read_text())["status"] == "interrupted"


# ---- campaigns ----------------------------------------------------------------------------
def _campaign(tmp_path: Path, fmu: Path, extra: str, values: list[float]) -> Path:
    base = tmp_path / "base.toml"
    base.write_text(f'extends = "{PAPER}"\n[components.plant]\nfmu = "{fmu}"\n', "utf-8")
    path = tmp_path / "camp.toml"
    path.write_text(f'scenario = "base.toml"\n[experiment]\nstop = 0.6\n[campaign]\n{extra}\n'
                    f'[[axes]]\nname = "h_max"\ntarget = "plant.h_max"\nvalues = {values}\n',
                    "utf-8")
    return path


def test_campaign_in_process_survives_crash_and_hang(tmp_path: Path) -> None:
    """--workers 0: a crashed run and a hung one are failed rows naming component, call and
    time; the runs around them complete."""
    from ftcosim.campaign.campaign import run_campaign
    from ftcosim.campaign.table import read_results

    (tmp_path / "c").mkdir()
    (tmp_path / "h").mkdir()
    crash = build(tmp_path / "c", "crash", switched=True)
    hang = build(tmp_path / "h", "hang", switched=True)
    rows = {}
    for label, fmu, extra in (("c", crash, "isolate = true"),
                              ("h", hang, "isolate = true\nrun_timeout = 8")):
        camp = _campaign(tmp_path / label, fmu, extra, [1e-3, 5e-4, 1e-3])
        summary = run_campaign(camp, out=tmp_path / label / "out", workers=0, progress=False)
        rows[label] = read_results(summary.out)[1]
    crashed = [r for r in rows["c"] if r["status"] == "failed"]
    assert [r["status"] for r in rows["c"]].count("ok") == 2 and len(crashed) == 1
    assert crashed[0]["error"] == "component 'plant' (CrashPlant.fmu) crashed in fmi2DoStep " \
                                  "at t = 0.5 s (SIGSEGV); results up to t = 0.5 s"
    hung = [r for r in rows["h"] if r["status"] == "failed"]
    assert [r["status"] for r in rows["h"]].count("ok") == 2 and len(hung) == 1
    assert hung[0]["error"].startswith("component 'plant' (HangPlant.fmu) did not return from "
                                       "fmi2DoStep at t = 0.5 s within run_timeout = 8 s")


# ---- no leaks ------------------------------------------------------------------------------
def _fds() -> list[str]:
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            out.append(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:
            pass
    return out


def _children() -> list[int]:
    me = str(os.getpid())
    kids = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[1] == me:
                kids.append(int(pid))
    return kids


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")
def test_stress_isolated_runs_leak_nothing(tmp_path: Path, bad: dict[str, Path]) -> None:
    """20 isolated runs (4 children each, reused run after run) and 2 crashed ones: the
    children stay 4, then none; descriptors and shared memory back to where they were."""
    from ftcosim.master import SimulationError
    from ftcosim.master.hostpool import live_hosts, shutdown_hosts
    from ftcosim.master.runner import check_scenario, run_wiring

    shutdown_hosts()
    gc.collect()
    fds, kids = sorted(_fds()), _children()
    for i in range(22):
        crash = i % 11 == 10
        wiring = check_scenario(PAPER, stop=0.6 if crash else 0.05,
                                swap={"plant": bad["crash"]} if crash else None)
        if crash:
            with pytest.raises(SimulationError, match="crashed in fmi2DoStep"):
                run_wiring(_isolated(wiring))
        else:
            run_wiring(_isolated(wiring))
        assert len(live_hosts()) <= 5
    assert len(live_hosts()) == 4  # one per FMU; the crashed plant's child is gone
    shutdown_hosts()
    gc.collect()
    assert not live_hosts()
    assert _children() == kids
    assert not [f for f in _fds() if "memfd:ftcosim" in f]
    assert sorted(_fds()) == fds
