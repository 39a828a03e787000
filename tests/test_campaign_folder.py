"""Campaign folders: one campaign at a time, a refused call changes nothing, --limit, Ctrl-C.

Four runs (2 modes x 2 D) of 0.1 s of the paper loop on this session's native FMUs, so
that every test here runs whole campaigns in well under a second each.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures.scenarios import paper_loop

import ftcosim.campaign.folder as folder_module
import ftcosim.master
from ftcosim.campaign.campaign import (
    LOCK,
    RESULTS,
    TIMINGS,
    CampaignError,
    FolderLock,
    read_results,
    run_campaign,
)
from ftcosim.campaign.cli import main
from ftcosim.campaign.executors import InProcessExecutor
from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR

ROOT = Path(__file__).resolve().parents[1]
LOOP = ("Reference", "Controller", "Actuator", "Plant")
MISSING = [n for n in LOOP
           if not (COMPONENTS_DIR / COMPONENTS[n].folder / COMPONENTS[n].script).is_file()]
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"FMU sources missing: {MISSING}")

CAMPAIGN = """
description = "test: 4 short runs"
scenario = "loop.toml"
[experiment]
stop = 0.1
[set]
"actuator.fault[1].start" = 0.02
"actuator.fault[1].stop" = 0.08
[[axes]]
name = "mode"
target = "controller.mode"
values = ["ffdsc", "pd"]
[[axes]]
name = "D"
targets = ["actuator.fault[1].D[1]", "actuator.fault[1].D[2]"]
values = [0.2, 0.6]
[metrics]
settle_time = 0.05
"""


@pytest.fixture(scope="module")
def loop(native_fmus, tmp_path_factory) -> Path:
    """Folder with loop.toml (scenarios/paper.toml on the native FMUs) and four.toml."""
    folder = tmp_path_factory.mktemp("campaign_folder")
    paper_loop(folder, native_fmus)
    (folder / "four.toml").write_text(CAMPAIGN)
    return folder


@pytest.fixture(scope="module")
def reference(loop: Path) -> Path:
    """The four runs, uninterrupted, in this process."""
    summary = run_campaign(loop / "four.toml", out=loop / "reference", workers=0,
                           progress=False)
    assert (summary.total, summary.ran, summary.left, summary.failed) == (4, 4, 0, 0)
    return loop / "reference"


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file and folder under ``folder``: contents and modification time (ns)."""
    out: dict[str, tuple[bytes, int]] = {}
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        out[str(p.relative_to(folder))] = (p.read_bytes() if p.is_file() else b"<dir>",
                                           st.st_mtime_ns)
    return out


def _stderr_lines(capsys) -> tuple[list[str], list[str]]:
    cap = capsys.readouterr()
    return cap.out.splitlines(), cap.err.splitlines()


def test_a_second_campaign_is_refused_at_once_while_the_first_runs(loop: Path, reference: Path,
                                                                   monkeypatch) -> None:
    out = loop / "busy"
    calls: list[str] = []
    real_run = ftcosim.master.run

    def counting_run(scenario, **kw):
        calls.append(scenario)
        return real_run(scenario, **kw)

    monkeypatch.setattr(ftcosim.master, "run", counting_run)
    seen: dict[str, object] = {}

    class Intruder(InProcessExecutor):
        """After the first row, a second campaign tries the same folder."""

        def run(self, fn, tasks, failed):
            for k, item in enumerate(super().run(fn, tasks, failed)):
                if k == 0:
                    before, runs_before = snapshot(out), len(calls)
                    with pytest.raises(CampaignError) as info:
                        run_campaign(loop / "four.toml", out=out, workers=0, progress=False)
                    seen.update(error=info.value.problems, runs=len(calls) - runs_before,
                                unchanged=snapshot(out) == before, lock=(out / LOCK).read_text())
                yield item

    summary = run_campaign(loop / "four.toml", out=out, executor=Intruder(), progress=False)
    assert seen["error"] == [f"{out}: another campaign (pid {os.getpid()}) is writing this "
                             "folder; wait for it to end or use another --out folder"]
    assert seen["runs"] == 0  # refused before any run
    assert seen["unchanged"] is True  # and before writing anything
    assert seen["lock"] == f"{os.getpid()}\n"
    # The first campaign went on undisturbed; its lock went with it.
    assert summary.ran == 4 and len(calls) == 4
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()
    assert not (out / LOCK).exists()


def test_the_lock_names_the_other_process_and_dies_with_it(loop: Path, reference: Path,
                                                           tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    holder = ("import sys; from pathlib import Path; "
              "from ftcosim.campaign.folder import FolderLock; "
              "FolderLock(Path(sys.argv[1])).acquire(); print('locked', flush=True); "
              "sys.stdin.read()")
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.Popen([sys.executable, "-c", holder, str(out)], env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    args = [str(loop / "four.toml"), "--out", str(out), "--workers", "0", "--quiet"]
    try:
        assert proc.stdout.readline() == "locked\n", "the lock holder did not start"
        before = snapshot(out)
        assert list(before) == [LOCK]
        assert main(args) == 2
        stdout, stderr = _stderr_lines(capsys)
        assert stdout == []
        assert stderr == [f"ftcosim: error: {out}: another campaign (pid {proc.pid}) is "
                          "writing this folder; wait for it to end or use another --out folder"]
        assert snapshot(out) == before
    finally:
        proc.kill()  # SIGKILL: no chance to clean up, the lock file stays behind
        proc.wait()
        proc.stdin.close()
        proc.stdout.close()
    assert (out / LOCK).read_text() == f"{proc.pid}\n"  # stale, and blocking nobody:
    assert main(args) == 0
    stdout, _err = _stderr_lines(capsys)
    assert stdout[0].startswith("four.toml: 4 runs (0 already done), 4 ran now; ")
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()
    assert not (out / LOCK).exists()


def _replace(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize("change, message", [
    # A fixed setting changed: the fingerprint differs.
    (('"actuator.fault[1].start" = 0.02', '"actuator.fault[1].start" = 0.03'),
     "{out} holds results of another campaign definition (base scenario, FMUs, fixed "
     "settings or metrics changed); use another --out folder or delete it"),
    # An axis changed: same fingerprint, but the table holds ids the file no longer makes.
    (("values = [0.2, 0.6]", "values = [0.2, 0.7]"),
     "{out}/results.csv: 2 rows with ids this campaign does not produce (its axes "
     "changed?); use another --out folder"),
], ids=["definition", "axes"])
def test_a_refused_resume_changes_nothing_in_the_folder(loop: Path, reference: Path,
                                                        tmp_path: Path, change: tuple[str, str],
                                                        message: str) -> None:
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    # As a kill inside a write leaves it: the refused call must not even repair this.
    with open(out / RESULTS, "a") as fh:
        fh.write("0004-abc,4,ff")
    changed = tmp_path / "changed.toml"
    changed.write_text(_replace(CAMPAIGN, *change).replace('"loop.toml"',
                                                           f'"{loop / "loop.toml"}"'))
    before = snapshot(out)
    with pytest.raises(CampaignError) as info:
        run_campaign(changed, out=out, workers=0, progress=False)
    assert info.value.problems == [message.format(out=out)]
    assert snapshot(out) == before


@pytest.mark.parametrize("limit", [0, -1, 2.0, True])
def test_limit_below_one_is_refused_before_the_folder_is_made(loop: Path, tmp_path: Path,
                                                              limit: object) -> None:
    out = tmp_path / "new" / "out"
    with pytest.raises(CampaignError) as info:
        run_campaign(loop / "four.toml", out=out, workers=0, progress=False, limit=limit)
    assert info.value.problems == [f"limit = {limit!r}: must be an integer >= 1 (the number "
                                   "of new runs to do now), or None for all"]
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("value, why", [("-1", "-1 must be >= 1"), ("0", "0 must be >= 1"),
                                        ("x", "'x' is not an integer")])
def test_cli_limit_below_one_is_a_usage_error(loop: Path, tmp_path: Path, capsys, value: str,
                                              why: str) -> None:
    with pytest.raises(SystemExit) as info:
        main([str(loop / "four.toml"), "--out", str(tmp_path / "out"), "--limit", value])
    assert info.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].startswith(
        f"ftcosim campaign: error: argument --limit: {why}")
    assert not (tmp_path / "out").exists()


def test_a_bad_scenario_on_a_new_folder_leaves_no_folder(loop: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(_replace(CAMPAIGN, '"loop.toml"', f'"{loop / "loop.toml"}"').replace(
        '[metrics]', '[[axes]]\nname = "x"\ntarget = "plant.no_such_parameter"\n'
        'values = [1.0]\n[metrics]'))
    with pytest.raises(ValueError, match="no_such_parameter"):
        run_campaign(bad, out=tmp_path / "out", workers=0, progress=False)
    assert not (tmp_path / "out").exists()


def test_limit_says_how_many_runs_are_left_for_later(loop: Path, reference: Path,
                                                     tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    args = [str(loop / "four.toml"), "--out", str(out), "--workers", "0"]
    expected = [
        # (--limit, first and last progress line, summary line start)
        (["--limit", "1"], "0/1 runs this call (4 in the campaign), 0 failed,",
         "1/1 runs this call (4 in the campaign), 0 failed,",
         "four.toml: 4 runs (0 already done), 1 ran now, 3 not attempted (rerun to "
         "continue); "),
        (["--limit", "2"], "0/2 runs this call (4 in the campaign), 0 failed,",
         "2/2 runs this call (4 in the campaign), 0 failed,",
         "four.toml: 4 runs (1 already done), 2 ran now, 1 not attempted (rerun to "
         "continue); "),
        # A limit that covers what is left: the usual counts of the whole campaign.
        (["--limit", "5"], "3/4 runs, 0 failed,", "4/4 runs, 0 failed,",
         "four.toml: 4 runs (3 already done), 1 ran now; "),
    ]
    for limit, first, last, summary in expected:
        assert main([*args, *limit]) == 0
        stdout, stderr = _stderr_lines(capsys)
        progress = [line for line in stderr if line.startswith("ftcosim campaign: ")]
        assert progress[0].startswith(f"ftcosim campaign: {first} ")
        assert progress[-1].startswith(f"ftcosim campaign: {last} ")
        assert len(stdout) == 1 and stdout[0].startswith(summary), stdout
    _cols, rows = read_results(reference)
    statuses = [r["status"] for r in rows]
    assert f"; {statuses.count('ok')} ok, {statuses.count('violated')} violated, 0 failed; " \
        in stdout[0]
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()


def _interrupt_third_run(monkeypatch, how: str) -> list[str]:
    """Patch the master's run so that the third call is interrupted; returns the calls."""
    from ftcosim.master import SimulationError

    calls: list[str] = []
    real_run = ftcosim.master.run

    def run(scenario, **kw):
        calls.append(scenario)
        if len(calls) == 3:
            if how == "raised":
                raise KeyboardInterrupt
            # As a pythonfmu FMU answers Ctrl-C: the KeyboardInterrupt raised in its Python
            # code becomes fmi2Fatal, and the run seems to fail.
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                raise SimulationError("component 'controller' failed at t = 0.05 s: "
                                      "fmi2DoStep returned Fatal | KeyboardInterrupt()",
                                      component="controller", time=0.05,
                                      status="Fatal") from None
            raise AssertionError("SIGINT did not interrupt")
        return real_run(scenario, **kw)

    monkeypatch.setattr(ftcosim.master, "run", run)
    return calls


def _after_interruption(out: Path, reference: Path) -> None:
    _cols, rows = read_results(out)
    _cols, want = read_results(reference)
    assert rows == want[:2]  # exactly the two finished runs, neither failed nor ok
    assert (out / TIMINGS).read_text().count("\n") == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert not (out / LOCK).exists()


def test_an_interrupted_run_is_not_recorded_and_the_cli_exits_130(loop: Path, reference: Path,
                                                                  tmp_path: Path, monkeypatch,
                                                                  capsys) -> None:
    out = tmp_path / "out"
    args = [str(loop / "four.toml"), "--out", str(out), "--workers", "0", "--quiet"]
    calls = _interrupt_third_run(monkeypatch, "raised")
    assert main(args) == 130
    stdout, stderr = _stderr_lines(capsys)
    assert stdout == []
    assert stderr == [f"ftcosim: interrupted; the finished runs are in {out / RESULTS}; rerun "
                      "the same command to resume"]
    assert len(calls) == 3
    _after_interruption(out, reference)
    monkeypatch.undo()
    assert main(args) == 0
    stdout, _err = _stderr_lines(capsys)
    assert stdout[0].startswith("four.toml: 4 runs (2 already done), 2 ran now; ")
    # The table does not depend on the machine: equal to the uninterrupted one to the byte.
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()


def test_a_ctrl_c_that_an_fmu_turned_into_a_failure_is_still_no_result(
        loop: Path, reference: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "out"
    _interrupt_third_run(monkeypatch, "swallowed")
    with pytest.raises(KeyboardInterrupt):
        run_campaign(loop / "four.toml", out=out, workers=0, progress=False)
    _after_interruption(out, reference)
    monkeypatch.undo()
    summary = run_campaign(loop / "four.toml", out=out, workers=0, progress=False)
    assert (summary.skipped, summary.ran, summary.failed) == (2, 2, 0)
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()


def test_without_flock_campaigns_run_unlocked(loop: Path, reference: Path, tmp_path: Path,
                                              monkeypatch) -> None:
    # Windows has no fcntl: the module imports and campaigns run, without the folder lock.
    code = ("import sys; sys.modules['fcntl'] = None; import ftcosim.campaign.folder as c; "
            "print(c.fcntl)")
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=600)  # a hang guard only
    assert (proc.returncode, proc.stdout) == (0, "None\n"), proc.stderr
    monkeypatch.setattr(folder_module, "fcntl", None)
    lock = FolderLock(tmp_path)
    lock.acquire()
    assert not (tmp_path / LOCK).exists()
    lock.release()
    summary = run_campaign(loop / "four.toml", out=tmp_path / "out", workers=0, progress=False)
    assert summary.ran == 4
    assert (tmp_path / "out" / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()

