"""Campaign workers: the lines they print name their run; metrics kept without a torque
limit; the pool loop the tuning shares with the campaign.

The co-simulations are the paper loop for 0.05 s on this session's native FMUs.
"""
from __future__ import annotations

import logging
import os
import re
import signal
import textwrap
import warnings
from pathlib import Path

import pytest
from fixtures.scenarios import paper_loop

from ftcosim.campaign.campaign import read_results, run_campaign
from ftcosim.campaign.executors import InProcessExecutor
from ftcosim.campaign.metrics import _naming_run
from ftcosim.tuning.pool import PersistentPool


def _campaign(folder: Path, body: str) -> Path:
    path = folder / "c.toml"
    path.write_text('description = "test"\nscenario = "loop.toml"\n[experiment]\nstop = 0.05\n'
                    + textwrap.dedent(body))
    return path


@pytest.fixture(scope="module")
def loop(native_fmus, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("workers")
    paper_loop(folder, native_fmus)
    return folder


def test_metrics_kept_without_sat_time_need_no_torque_limit(loop: Path) -> None:
    # Once every run of such a campaign failed: "metrics: IndexError: tuple index out of
    # range" (the runs looked up the limits the parent had not read).
    path = _campaign(loop, """
        [[axes]]
        name = "m2"
        target = "plant.m2"
        values = [0.85, 1.1]
        [metrics]
        keep = ["e1_rms", "energy"]
    """)
    summary = run_campaign(path, out=loop / "no_limit", executor=InProcessExecutor(),
                           progress=False)
    assert summary.failed == 0
    _cols, rows = read_results(loop / "no_limit")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert all(float(r["e1_rms"]) > 0.0 and float(r["energy"]) > 0.0 for r in rows)
    assert "sat_time" not in _cols
    # sat_time kept: the limits are the FMU's u_M start values (13, 10) N.m, or the run's.
    path = _campaign(loop, """
        [[axes]]
        name = "uM"
        target = "actuator.u_M[1]"
        values = [13.0, 0.5]
        [metrics]
        keep = ["sat_time"]
    """)
    run_campaign(path, out=loop / "limit", executor=InProcessExecutor(), progress=False)
    _cols, rows = read_results(loop / "limit")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    # |tau_sd_1| < 0.95 * 13 over the 0.05 s, but at 0.95 * 0.5 from the second sample on
    assert float(rows[0]["sat_time[1]"]) == 0.0
    assert 0.04 <= float(rows[1]["sat_time[1]"]) <= 0.05


def test_worker_log_lines_name_their_run(loop: Path, capfd) -> None:
    # plant.g = 1e300: the plant's state overflows at the first step, which it refuses with
    # an error log line, in a worker process of the pool.
    path = _campaign(loop, """
        [[axes]]
        name = "g"
        target = "plant.g"
        values = [9.81, 1e300, 1e300]
        [[axes]]
        name = "m2"
        target = "plant.m2"
        values = [0.85, 1.1]
    """)
    summary = run_campaign(path, out=loop / "pool", workers=2, progress=False)
    assert summary.failed == 4
    err = capfd.readouterr().err
    _cols, rows = read_results(loop / "pool")
    failed = {r["id"] for r in rows if r["status"] == "failed"}
    lines = [line for line in err.splitlines() if "[logStatusError]" in line]
    assert len(lines) == 4, err
    named = set()
    for line in lines:
        m = re.fullmatch(r"ERROR ftcosim\.fmu\.plant: run (\S+): \[logStatusError\] Plant at "
                         r"t = 0\.0: state \(q, dq\) is not finite \(.*\)", line)
        assert m, line
        named.add(m[1])
    assert named == failed


def test_a_run_names_itself_on_every_log_line_and_warning(capsys) -> None:
    log = logging.getLogger("ftcosim.fmu.ctl")
    other = logging.getLogger("elsewhere")
    records: list[logging.LogRecord] = []
    keep = logging.Handler()
    keep.emit = records.append  # type: ignore[method-assign]
    for lg in (log, other):
        lg.addHandler(keep)
    try:
        with _naming_run("0007-abc"):
            log.error("[e] at t = %s: 100 %% off", 0.5)
            other.error("not ours")
            warnings.warn("a warning", RuntimeWarning, stacklevel=1)
        log.error("after")
    finally:
        for lg in (log, other):
            lg.removeHandler(keep)
    assert [r.getMessage() for r in records] == [
        "run 0007-abc: [e] at t = 0.5: 100 % off", "not ours", "after"]
    err = capsys.readouterr().err
    assert re.search(r"^run 0007-abc: .*test_campaign_workers\.py:\d+: RuntimeWarning: a "
                     r"warning$", err, re.M), err
    assert logging.getLogRecordFactory() is logging.LogRecord


def _pid(x: int) -> dict:
    return {"x": x, "pid": os.getpid()}


def _die_on_three(x: int) -> dict:
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)  # a segfaulting FMU, as the pool sees it
    return _pid(x)


def test_tuning_pool_keeps_its_workers_recycles_them_and_reruns_victims() -> None:
    def failed(task: int, msg: str) -> dict:
        return {"x": task, "error": msg}

    with PersistentPool(2, recycle=3) as pool:
        first = dict(pool.run(_pid, range(4), failed))
        # the pool's worker processes (which of them ran what is up to the scheduler)
        pids = set(pool._pool._processes)
        second = dict(pool.run(_pid, range(4, 6), failed))  # 4 runs so far < 2 * 3
        third = dict(pool.run(_pid, range(6, 8), failed))   # 6 runs: a fresh pool
        dead = dict(pool.run(_die_on_three, range(6), failed))
    assert sorted(first) == [0, 1, 2, 3] and sorted(second) == [4, 5]
    assert {r["pid"] for r in first.values()} <= pids
    assert {r["pid"] for r in second.values()} <= pids
    assert not {r["pid"] for r in third.values()} & pids
    assert sorted(dead) == [0, 1, 2, 3, 4, 5]
    assert dead[3]["error"].startswith("worker process died while running this run")
    assert all("error" not in dead[k] for k in (0, 1, 2, 4, 5))
