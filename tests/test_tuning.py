"""``ftcosim tune``: the tuning file's checks, the objective, resuming, the presets.

Co-simulation tests use the paper loop for 0.3 s (300 steps) with a fault window moved into
[0.1, 0.25) s, in this process (``--workers 0``): a tuning of a few evaluations takes
seconds. The kill test runs ``ftcosim tune`` as a child and SIGKILLs it mid-search.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ftcosim.campaign.executors import InProcessExecutor
from ftcosim.cli import main
from ftcosim.tuning import TuningError, run_tuning
from ftcosim.tuning.evaluate import _aggregate
from ftcosim.tuning.spec import Parameter

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
FMUS = [ROOT / "fmus" / f"{n}.fmu" for n in ("Controller", "Actuator", "Plant", "Reference")]
needs_fmus = pytest.mark.skipif(not all(p.is_file() for p in FMUS),
                                reason="native FMUs not built (python build_fmus.py)")

PARAMS = """
[[parameters]]
name = "K1_1"
target = "controller.K1[1]"
low = 3.0
high = 12.0

[[parameters]]
name = "width"
target = "controller.rbf_width"
low = 1.5
high = 3.0
scale = "log"
"""


def _file(tmp_path: Path, body: str = "", params: str = PARAMS, budget: int = 7,
          name: str = "tune.toml") -> Path:
    text = f"""
description = "test"
scenario = {str(PAPER)!r}
seed = 3

[experiment]
stop = 0.3

[[cases]]
name = "abrupt"
[cases.set]
"actuator.fault[1].start" = 0.1
"actuator.fault[1].stop" = 0.25

[[cases]]
name = "stuck"
[cases.set]
"actuator.fault[1].start" = 0.1
"actuator.fault[1].stop" = 0.2
"actuator.fault[1].kind" = "stuck"
{params}
[objective]
metric = "e1_rms"
over = "max"

[[constraints]]
metric = "margin_min"
min = 0.0

[optimizer]
popsize = 1
polish = "nelder-mead"
polish_evaluations = 2

[budget]
evaluations = {budget}

[report]
sensitivity = 0
{body}
"""
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- pure parts --------------------------------------------------------------------------

def test_parameters_decode_into_their_bounds() -> None:
    log = Parameter("w", ("c.w",), "real", 1.0, 100.0, log=True)
    assert log.bounds() == (0.0, 2.0)
    assert log.decode(1.0) == 10.0
    assert log.decode(5.0) == 100.0  # clipped
    integer = Parameter("n", ("c.n",), "integer", 1.0, 4.0)
    assert [integer.decode(u) for u in (0.5, 1.49, 2.6, 4.49)] == [1, 1, 3, 4]
    choice = Parameter("m", ("c.m",), "choice", values=("a", "b", "c"))
    assert [choice.decode(u) for u in (0.0, 1.2, 2.999, 3.0)] == ["a", "b", "c", "c"]
    assert choice.decode(choice.encode("b")) == "b"


def test_aggregates() -> None:
    assert _aggregate([1.0, 3.0, 2.0], [1, 1, 1], "max") == 3.0
    assert _aggregate([1.0, 3.0], [1.0, 3.0], "mean") == pytest.approx(2.5)
    assert _aggregate([1.0, 2.0, 3.0, 4.0, 5.0], [1] * 5, "p50") == 3.0
    assert math.isnan(_aggregate([1.0, math.nan], [1, 1], "max"))


# -- bad input: one line each, nothing run, no folder -------------------------------------

BAD = [
    ("low = 3.0\nhigh = 12.0", "low = 12.0\nhigh = 3.0",
     "parameter 'K1_1': bounds inverted or empty: low = 12.0 >= high = 3.0"),
    ("low = 3.0\nhigh = 12.0", "low = -1.0\nhigh = 12.0",
     "parameter 'K1_1': low = -1 is below controller.K1[1]'s min 0 in its FMU"),
    ('target = "controller.K1[1]"', 'target = "controller.K9[1]"',
     "parameter 'K1_1': component 'controller' (Controller) has no parameter 'K9[1]'"),
]


@needs_fmus
@pytest.mark.parametrize("old,new,message", BAD)
def test_bad_parameters_are_one_line_before_any_run(tmp_path: Path, capsys, old: str,
                                                    new: str, message: str) -> None:
    path = _file(tmp_path, params=PARAMS.replace(old, new, 1))
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ftcosim: error: tune.toml: {message}"]
    assert not out.exists()


@needs_fmus
def test_unknown_metric_and_zero_budget_are_named(tmp_path: Path, capsys) -> None:
    path = _file(tmp_path, budget=0)
    path.write_text(path.read_text().replace('metric = "e1_rms"', 'metric = "e1_worst"'))
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "ftcosim: error: tune.toml: [budget] evaluations = 0 must be an integer >= 1 " \
           "(parameter points the optimiser may try)" in err
    assert not out.exists()
    path = _file(tmp_path)
    path.write_text(path.read_text().replace('metric = "e1_rms"', 'metric = "e1_worst"'))
    assert main(["tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "ftcosim: error: tune.toml: objective/constraint metric 'e1_worst': unknown metric; "
        "known: e1_fault_max, ")
    assert not out.exists()


@needs_fmus
def test_an_infeasible_start_is_one_line(tmp_path: Path, capsys) -> None:
    path = _file(tmp_path)
    path.write_text(path.read_text().replace("min = 0.0", "min = 0.5"))  # never reachable
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "ftcosim: error: tune.toml: the start point is infeasible: case 'abrupt': "
        "margin_min = 0.")
    assert err[0].endswith("breaks margin_min > 0.5; widen the constraints or give "
                           "feasible start values")


@needs_fmus
def test_every_run_failing_is_one_line(tmp_path: Path, capsys) -> None:
    # Overlapping fault windows: the Actuator FMU refuses its set-up in every run.
    path = _file(tmp_path)
    path.write_text(path.read_text().replace(
        '"actuator.fault[1].stop" = 0.25', '"actuator.fault[1].stop" = 0.25\n'
        '"actuator.fault[2].start" = 0.2\n"actuator.fault[2].stop" = 0.28'))
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "ftcosim: error: tune.toml: the start point is infeasible: case 'abrupt' failed: ")
    assert "overlap" in err[0]


# -- search, resume ------------------------------------------------------------------------

def _trace(folder: Path) -> str:
    return (folder / "evaluations.csv").read_text()


class _Interrupting(InProcessExecutor):
    """Ctrl-C after ``n`` runs: the way a user stops a tuning."""

    def __init__(self, n: int):
        self.n = n

    def run(self, fn, tasks, failed):  # noqa: ANN001, ANN201 - the Executor interface
        for task, row in super().run(fn, tasks, failed):
            if self.n == 0:
                raise KeyboardInterrupt
            self.n -= 1
            yield task, row


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """One uninterrupted tuning (with its report), the reference of the resume tests."""
    tmp = tmp_path_factory.mktemp("whole")
    path = _file(tmp)
    return path, run_tuning(path, out=tmp / "whole", workers=0, progress=False)


@needs_fmus
def test_a_tuning_finds_a_better_point_and_reports_it(whole) -> None:
    path, w = whole
    assert w.status == "finished" and w.best.feasible
    assert w.evaluations == 7
    assert w.best.objective < w.start.objective  # the search found something
    for name in ("best.toml", "report.md", "convergence.png", "state.json", "results.csv",
                 "evaluations.csv"):
        assert (w.folder / name).is_file()
    best = (w.folder / "best.toml").read_text()
    assert "extends = " in best and f'"K1[1]" = {w.best.values["K1_1"]!r}' in best
    report = (w.folder / "report.md").read_text()
    assert f"**Best objective: {w.best.objective:.6g}**" in report


@needs_fmus
def test_interrupted_and_resumed_gives_the_same_result(tmp_path: Path, whole) -> None:
    path, w = whole
    with pytest.raises(KeyboardInterrupt):
        run_tuning(path, out=tmp_path / "cut", executor=_Interrupting(5), progress=False,
                   report=False)
    rows = (tmp_path / "cut" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 5  # header and every run that finished
    again = run_tuning(path, out=tmp_path / "cut", workers=0, progress=False, report=False)
    assert again.new_runs == w.new_runs - 5
    assert again.best.values == w.best.values
    assert again.best.objective == w.best.objective
    assert _trace(tmp_path / "cut") == _trace(w.folder)
    # Finished: not rerun.
    third = run_tuning(path, out=tmp_path / "cut", workers=0, progress=False, report=False)
    assert third.rerun and third.new_runs == 0 and third.best.values == w.best.values


@needs_fmus
def test_killed_tuning_resumes_to_the_same_result(tmp_path: Path, whole) -> None:
    path, w = whole
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ftcosim", "tune", str(path), "--out", str(out),
           "--workers", "0", "--quiet"]
    child = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    table = out / "results.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and child.poll() is None:
        if table.is_file() and len(table.read_bytes().splitlines()) >= 5:
            break
        time.sleep(0.02)
    assert child.poll() is None, "the child ended before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    done = len(table.read_bytes().splitlines()) - 1
    assert 4 <= done < w.new_runs
    again = run_tuning(path, out=out, workers=0, progress=False, report=False)
    assert again.best.values == w.best.values
    assert again.best.objective == w.best.objective
    assert again.new_runs == w.new_runs - done
    assert _trace(out) == _trace(w.folder)


@needs_fmus
def test_a_larger_budget_continues_to_the_result_of_one_call(tmp_path: Path, whole) -> None:
    path, w = whole
    small = tmp_path / "small.toml"
    small.write_text(path.read_text().replace("evaluations = 7", "evaluations = 4"))
    first = run_tuning(small, out=tmp_path / "o", workers=0, progress=False, report=False)
    assert first.status == "finished" and first.evaluations == 4
    grown = run_tuning(path, out=tmp_path / "o", workers=0, progress=False, report=False)
    assert not grown.rerun and grown.evaluations == 7
    assert grown.best.values == w.best.values
    assert _trace(tmp_path / "o") == _trace(w.folder)


@needs_fmus
def test_another_definition_in_the_folder_is_refused(tmp_path: Path) -> None:
    path = _file(tmp_path, budget=1)
    run_tuning(path, out=tmp_path / "o", workers=0, progress=False, report=False)
    path.write_text(path.read_text().replace("seed = 3", "seed = 4"))
    before = sorted(p.name for p in (tmp_path / "o").iterdir())
    with pytest.raises(TuningError, match="holds a tuning of another definition"):
        run_tuning(path, out=tmp_path / "o", workers=0, progress=False)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == before


# -- presets --------------------------------------------------------------------------------

def test_calibrated_presets_extend_the_paper_cases() -> None:
    from ftcosim.paper.reproduce import SCENARIOS_DIR, preset_stems

    for stem, mode in zip(preset_stems("calibrated"),
                          ("uncompensated", "mb", "fdsc", "ffdsc", "pd")):
        text = (SCENARIOS_DIR / f"{stem}.toml").read_text()
        assert f'extends = "paper_{mode}.toml"' in text
        assert "calibrated to Table 2, not derived" in text
    assert preset_stems("defaults")[0] == "paper_uncompensated"
    with pytest.raises(ValueError, match="preset 'x' must be one of defaults, calibrated"):
        preset_stems("x")
