"""Campaigns on the paper's closed loop: executors agree, kill + rerun resumes, failures recorded.

One 8-run campaign (2 modes x 2 D x 2 plant masses, 0.5 s with a fault window inside) on the
four FMUs built for this session. Skipped only while a component's wrapper is missing.
"""
from __future__ import annotations

import csv
import os
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from fixtures.figures import capture_figures
from fixtures.scenarios import paper_loop

from ftcosim.campaign.campaign import (
    RESULTS,
    load_campaign,
    read_results,
    run_campaign,
)
from ftcosim.campaign.cli import main
from ftcosim.campaign.metrics import compute_metrics
from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR

ROOT = Path(__file__).resolve().parents[1]
LOOP = ("Reference", "Controller", "Actuator", "Plant")
MISSING = [n for n in LOOP
           if not (COMPONENTS_DIR / COMPONENTS[n].folder / COMPONENTS[n].script).is_file()]
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"FMU sources missing: {MISSING}")

CAMPAIGN = """
description = "test: 8 short runs"
scenario = "loop.toml"
[experiment]
stop = 0.5
[set]
"actuator.fault[1].start" = 0.1
"actuator.fault[1].stop" = 0.4
[[axes]]
name = "mode"
target = "controller.mode"
values = ["ffdsc", "pd"]
[[axes]]
name = "D"
targets = ["actuator.fault[1].D[1]", "actuator.fault[1].D[2]"]
values = [0.2, 0.6]
[[axes]]
name = "m2"
target = "plant.m2"
values = [0.85, 1.1]
[metrics]
settle_time = 0.2
[report]
x = "D"
y = "m2"
"""


@pytest.fixture(scope="module")
def loop(fmus, tmp_path_factory) -> Path:
    """Folder with loop.toml (scenarios/paper.toml on this session's FMUs) and eight.toml."""
    folder = tmp_path_factory.mktemp("campaign")
    paper_loop(folder, fmus)
    (folder / "eight.toml").write_text(CAMPAIGN)
    return folder


@pytest.fixture(scope="module")
def reference(loop: Path) -> Path:
    """The 8-run campaign on the default executor (a local process pool, 2 workers)."""
    summary = run_campaign(loop / "eight.toml", out=loop / "pool", workers=2, progress=False)
    assert summary.total == 8 and summary.failed == 0
    return loop / "pool"


def _env() -> dict[str, str]:
    # The child must import this checkout's ftcosim whatever the installed copy says.
    return {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def test_table_has_every_run_once_in_plan_order(loop: Path, reference: Path) -> None:
    plan = load_campaign(loop / "eight.toml")
    _cols, rows = read_results(reference)
    assert [r["id"] for r in rows] == [r.id for r in plan.runs]
    assert {r["mode"] for r in rows} == {"ffdsc", "pd"}
    # Table 2's ordering holds even on this short run: the fault-tolerant controller beats PD.
    worst = {m: max(float(r["e1_fault_max"]) for r in rows if r["mode"] == m)
             for m in ("ffdsc", "pd")}
    assert worst["ffdsc"] < worst["pd"]


def test_process_pool_dask_and_in_process_give_identical_tables(loop: Path,
                                                                reference: Path) -> None:
    distributed = pytest.importorskip("distributed")
    run_campaign(loop / "eight.toml", out=loop / "inproc", workers=0, progress=False)
    import dask

    # The scratch space of scheduler and workers goes to this test's folder, not /tmp.
    scratch = str(loop / "dask-scratch")
    with dask.config.set({"temporary-directory": scratch}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=None,
                                     local_directory=scratch) as cluster:
        summary = run_campaign(loop / "eight.toml", out=loop / "dask",
                               scheduler=cluster.scheduler_address, progress=False)
    assert summary.executor == "dask" and summary.workers == 2
    table = (reference / RESULTS).read_bytes()
    assert (loop / "dask" / RESULTS).read_bytes() == table
    assert (loop / "inproc" / RESULTS).read_bytes() == table


def _data_rows(path: Path) -> int:
    if not path.is_file():
        return 0
    return max(0, path.read_text().count("\n") - 1)


def test_killed_campaign_resumes_without_duplicates_or_losses(loop: Path, reference: Path,
                                                              mocks: Path) -> None:
    # The Gate mock (no inputs, no outputs: the table is the same as without it) holds the
    # fourth run at initialisation, so the kill lands after exactly three rows however fast
    # or slow the machine is; the rerun finds the gate open.
    (loop / "gated_loop.toml").write_text(
        f'extends = "loop.toml"\n[components.gate]\nfmu = "{mocks / "Gate.fmu"}"\n'
        "parameters = { after = 3 }\n")
    (loop / "gated.toml").write_text(CAMPAIGN.replace('scenario = "loop.toml"',
                                                      'scenario = "gated_loop.toml"'))
    gate, tmp = loop / "gate", loop / "killed_tmp"
    gate.mkdir()
    tmp.mkdir()
    out = loop / "killed"
    cmd = [sys.executable, "-m", "ftcosim.campaign", str(loop / "gated.toml"), "--out",
           str(out), "--workers", "1", "--quiet"]
    # TMPDIR: what the killed worker extracted stays in this test's folder, not in /tmp.
    env = {**_env(), "FTM_GATE_DIR": str(gate), "TMPDIR": str(tmp)}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # A hang guard, not a speed requirement: the gate holds run 4 until we kill.
        deadline = time.monotonic() + 600
        while not (gate / "run-3").exists() and proc.poll() is None:
            assert time.monotonic() < deadline, "run 4 never reached the gate"
            time.sleep(0.05)
        assert proc.poll() is None, "the campaign ended before reaching the gate"
        assert _data_rows(out / RESULTS) == 3  # rows 1-3 written before run 4 started
    finally:
        # Kill the campaign and its pool worker at once (its own process group).
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert _data_rows(out / RESULTS) == 3
    (gate / "open").touch()
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    assert "(3 already done)" in rerun.stdout
    assert len(list(gate.glob("run-*"))) == 4 + 5  # the rerun ran the five missing runs
    _cols, rows = read_results(out)
    ids = [r["id"] for r in rows]
    assert len(ids) == len(set(ids)) == 8
    assert (out / RESULTS).read_bytes() == (reference / RESULTS).read_bytes()
    shutil.rmtree(tmp)


def test_failing_run_is_recorded_and_the_others_finish(loop: Path, capsys) -> None:
    # plant.g = 1e300 passes every check (a finite Real) and makes the plant's state overflow
    # in the first step, which it refuses (fmi2Discard): a genuinely failing co-simulation.
    text = CAMPAIGN.replace('values = [0.85, 1.1]', 'values = [0.85]').replace(
        '[metrics]', '[[axes]]\nname = "g"\ntarget = "plant.g"\nvalues = [9.81, 1e300]\n'
        '[metrics]')
    (loop / "failing.toml").write_text(text)
    code = main([str(loop / "failing.toml"), "--out", str(loop / "failing"), "--workers", "2",
                 "--quiet"])
    assert code == 1
    assert "4 failed" in capsys.readouterr().out
    _cols, rows = read_results(loop / "failing")
    assert len(rows) == 8
    for r in rows:
        if r["g"] == "1e+300":
            assert r["status"] == "failed"
            assert "component 'plant' failed at t = 0 s: fmi2DoStep returned Discard" in r["error"]
            assert "state (q, dq) is not finite" in r["error"]
            assert r["e1_rms"] == "nan" and r["t_end"] == "0.0"
        else:
            assert r["status"] in ("ok", "violated") and r["error"] == ""
            assert float(r["e1_rms"]) > 0 and r["t_end"] == "0.5"
    # A plain rerun has nothing to do; --retry-failed reruns exactly the four failed runs.
    args = [str(loop / "failing.toml"), "--out", str(loop / "failing"), "--workers", "0",
            "--quiet"]
    assert main(args) == 1 and "(8 already done)" in capsys.readouterr().out
    assert main([*args, "--retry-failed"]) == 1
    assert "(4 already done)" in capsys.readouterr().out
    assert (loop / "failing" / "timings.csv").read_text().count("\n") == 12
    _cols, again = read_results(loop / "failing")
    assert again == rows


def test_report_files_and_worst_case_command_reproduces_the_row(loop: Path, reference: Path,
                                                                 monkeypatch) -> None:
    from ftcosim.campaign.report import write_report
    from ftcosim.cli import build_parser
    from ftcosim.cli.commands import _parse_sets
    from ftcosim.master.runner import run

    shots = capture_figures(monkeypatch)
    written = {p.name for p in write_report(reference)}
    assert written == {"distributions.png", "heatmap.png", "violations.png", "report.md"}
    # The heat map shows the table: one panel per mode, e1_fault_max at each (D, m2) cell.
    _cols, table = read_results(reference)
    panels = {ax["title"]: ax["images"] for ax in shots["heatmap.png"] if ax["images"]}
    assert set(panels) == {"ffdsc", "pd"}
    for mode, (grid,) in panels.items():
        want = [[float(r["e1_fault_max"]) for d in ("0.2", "0.6") for r in table
                 if (r["mode"], r["D"], r["m2"]) == (mode, d, m2)] for m2 in ("0.85", "1.1")]
        np.testing.assert_array_equal(grid, want)
    report = (reference / "report.md").read_text()
    assert "| ffdsc | 4 |" in report and "| pd | 4 |" in report
    first = next(line for line in report.splitlines() if line.startswith("| 1 |"))
    rid = first.split("|")[2].strip()
    command = first.rsplit("`", 2)[1]
    args = build_parser(plugins=[]).parse_args(shlex.split(command)[1:])
    result = run(args.scenario, stop=args.stop, step=args.step, algorithm=args.algorithm,
                 sets=_parse_sets(args.set))
    spec = load_campaign(loop / "eight.toml").metrics
    metrics = compute_metrics(result.data, spec, limits=(13.0, 10.0))
    _cols, rows = read_results(reference)
    row = next(r for r in rows if r["id"] == rid)
    assert repr(metrics["e1_fault_max"]) == row["e1_fault_max"]
    assert repr(metrics["energy"]) == row["energy"]


def test_campaign_help_and_bad_file_exit_codes(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["campaign", "--help"])
    assert info.value.code == 0
    assert "ftcosim campaign campaigns/monte_carlo.toml --scheduler" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(textwrap.dedent("""
        scenario = "nowhere.toml"
        colour = "red"
        [[axes]]
        target = "plant.m1"
    """))
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert err[0].startswith("ftcosim: error: bad.toml: unknown key 'colour' in the top "
                             "level; allowed: ")
    assert err[1] == ("ftcosim: error: bad.toml: scenario file not found: "
                      f"{(tmp_path / 'nowhere.toml').resolve()}")
    assert err[2] == ("ftcosim: error: bad.toml: [[axes]] #1: give exactly one of 'values' "
                      "or 'range'")


def test_rows_are_csv_readable_with_numbers_round_tripping(reference: Path) -> None:
    with open(reference / RESULTS, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        value = float(r["energy[1]"])
        assert repr(value) == r["energy[1]"]
