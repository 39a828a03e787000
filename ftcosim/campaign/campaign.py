"""Running a campaign: the runs not yet in the results table, on an executor.

:func:`run_campaign` executes the runs of a campaign (:mod:`ftcosim.campaign.spec`) not yet
in the results table on an executor (:mod:`ftcosim.campaign.executors`) and appends each
finished row at once (flush + fsync), so an interrupted campaign resumes where it stopped;
the folder is locked and checked first (:mod:`ftcosim.campaign.folder`).
:func:`reproduce_command` is the command line that repeats one run. The names of the
campaign modules are re-exported here (this module was all of them once).
"""
from __future__ import annotations

import math
import shlex
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftcosim.campaign.folder import (
    Checked,
    FolderLock,
    check_folder,
    commit,
    open_folder,
    remove_if_empty,
)
from ftcosim.campaign.metrics import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_VIOLATED,
    RunTask,
    execute_run,
    failed_row,
)
from ftcosim.campaign.progress import Progress
from ftcosim.campaign.spec import (
    DISTRIBUTIONS,
    LOCK,
    MANIFEST,
    PLAN,
    SCENARIO,
    TIMINGS,
    Campaign,
    Run,
    Variable,
    load_campaign,
    toml_value,
)
from ftcosim.campaign.table import RESULTS, CampaignError, Table, read_results

__all__ = ["CampaignError", "Campaign", "Variable", "Run", "CampaignSummary", "FolderLock",
           "load_campaign", "run_campaign", "read_results", "reproduce_command",
           "DISTRIBUTIONS", "RESULTS", "PLAN", "MANIFEST", "LOCK"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


@dataclass
class CampaignSummary:
    out: Path
    total: int
    skipped: int  # already in the table when this call started
    counts: dict[str, int]
    wall_s: float
    executor: str
    workers: int
    ran: int = 0  # runs finished by this call
    left: int = 0  # runs still to do after this call (not attempted: --limit)

    @property
    def failed(self) -> int:
        return self.counts.get(STATUS_FAILED, 0)

    def line(self, label: str) -> str:
        parts = [f"{self.counts.get(s, 0)} {s}" for s in (STATUS_OK, STATUS_VIOLATED,
                                                            STATUS_FAILED)]
        later = f", {self.left} not attempted (rerun to continue)" if self.left else ""
        return (f"{label}: {self.total} runs ({self.skipped} already done), {self.ran} ran "
                f"now{later}; {', '.join(parts)}; {self.wall_s:.1f} s on {self.executor} "
                f"({self.workers} workers); results in {self.out / RESULTS}")


def _default_out(c: Campaign) -> Path:
    return c.out or Path("out") / "campaigns" / c.path.stem


def _check_limit(limit: Any) -> None:
    if limit is not None and (not isinstance(limit, int) or isinstance(limit, bool)
                              or limit < 1):
        raise CampaignError(f"limit = {limit!r}: must be an integer >= 1 (the number of new "
                            "runs to do now), or None for all")


def run_campaign(campaign: str | Path | Campaign, *, out: str | Path | None = None,
                 workers: int | None = None, scheduler: str | None = None,
                 retry_failed: bool = False, limit: int | None = None,
                 progress: bool = True, executor: Any = None) -> CampaignSummary:
    """Run every run of ``campaign`` not yet in ``out/results.csv``; returns a summary.

    ``workers``: local pool size (default: CPUs; 0 = in this process); ``scheduler``: a
    Dask scheduler address instead. ``retry_failed`` reruns runs recorded as failed;
    ``limit`` (>= 1) stops after that many new runs (for trying a file out). ``executor``:
    an :class:`ftcosim.campaign.executors.Executor` to use instead (tests, benchmarks).

    The folder is locked for the whole call (a second campaign on it raises CampaignError
    at once), and every check of the folder happens before anything is written into it:
    a CampaignError leaves the folder as it was.
    """
    from ftcosim.campaign.executors import make_executor

    _check_limit(limit)
    c = campaign if isinstance(campaign, Campaign) else load_campaign(campaign)
    folder = Path(out) if out is not None else _default_out(c)
    lock, created = open_folder(folder)
    committed = False
    ex: Any = None
    try:
        table = Table(folder / RESULTS, c.columns())
        with tempfile.TemporaryDirectory(prefix="ftcosim-campaign-") as work:
            checked = check_folder(c, folder, Path(work))
        done = table.rows()
        unknown = set(done) - {r.id for r in c.runs}
        if unknown:
            raise CampaignError(f"{table.path}: {len(unknown)} rows with ids this campaign "
                                "does not produce (its axes changed?); use another --out folder")
        ex = executor or make_executor(workers, scheduler)
        scenario = commit(c, folder, checked)
        committed = True
        summary = _execute(c, folder, table, ex, scenario, checked, retry_failed, limit,
                           progress)
    finally:
        try:
            if ex is not None:
                ex.close()
        finally:
            lock.release()
            if created and not committed:
                remove_if_empty(folder)
    return summary


def _execute(c: Campaign, folder: Path, table: Table, ex: Any, scenario: str,
             checked: Checked, retry_failed: bool, limit: int | None,
             progress: bool) -> CampaignSummary:
    """The runs of one call on ``ex``, each row appended to the table as it arrives."""
    from ftcosim.campaign.executors import DaskExecutor

    done = table.open()
    try:
        if retry_failed:
            done = {k: r for k, r in done.items() if r["status"] != STATUS_FAILED}
        remaining = [r for r in c.runs if r.id not in done]
        todo = remaining[:limit] if limit is not None else remaining
        counts = {s: 0 for s in (STATUS_OK, STATUS_VIOLATED, STATUS_FAILED)}
        for r in done.values():
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        tasks = [RunTask(r.id, r.index, scenario, r.sets, c.metrics, checked.defaults)
                 for r in todo]
        by_id = {r.id: r for r in c.runs}
        partial = len(todo) < len(remaining)
        # With runs left for later, count this call's runs: "0/225" would promise them all.
        bar = None if not progress else (
            Progress(len(todo), 0, campaign=len(c.runs)) if partial
            else Progress(len(c.runs), len(done)))
        offset = len(done) if partial else 0
        wall = time.perf_counter()
        ran = 0
        timings = open(folder / TIMINGS, "a", encoding="utf-8")
        try:
            if isinstance(ex, DaskExecutor):
                ex.check_workers([scenario, str(c.scenario), *checked.fmus])
            for task, row in ex.run(execute_run, tasks, failed_row):
                run = by_id[task.run_id]
                wall_s, cpu_s = row.pop("_wall_s", math.nan), row.pop("_cpu_s", math.nan)
                row.update(id=run.id, index=run.index, **run.values)
                table.append(row)
                timings.write(f"{run.id},{wall_s!r},{cpu_s!r}\n")
                timings.flush()
                counts[row["status"]] = counts.get(row["status"], 0) + 1
                ran += 1
                if bar:
                    bar.update(len(done) + ran - offset, counts[STATUS_FAILED])
        finally:
            timings.close()
            if bar:
                bar.close()
        wall = time.perf_counter() - wall
    finally:
        table.close()
    _columns, rows = read_results(folder)
    if len(rows) == len(c.runs):
        table.compact([r.id for r in c.runs])
    return CampaignSummary(folder, len(c.runs), len(done), counts, wall, ex.name, ex.workers,
                           ran=ran, left=len(remaining) - ran)


# -- reproducing one run -------------------------------------------------------------------

def _cli_value(value: Any) -> str:
    from ftcosim.master import parse_value

    if isinstance(value, str) and parse_value(value) == value:
        return value  # --set reads a bare word as a string: ffdsc, not "ffdsc"
    return toml_value(value)  # quoted when a bare word would read as something else


def reproduce_command(manifest: dict[str, Any], sets: dict[str, Any],
                      folder: str | Path | None = None, cwd: Path | None = None) -> str:
    """The ``ftcosim run ... --set ...`` command line that repeats one run exactly.

    With the campaign's ``folder``, the command runs its ``scenario.toml`` (the base scenario
    plus the campaign's experiment and record settings), so the metrics of the rerun's CSV
    equal the table's to the last bit; without it, the base scenario with ``--stop`` etc.
    (the same simulation, recorded as the base scenario records).
    """
    derived = Path(folder) / SCENARIO if folder is not None else None
    use_derived = derived is not None and derived.is_file()
    scenario = derived.resolve() if use_derived else Path(manifest["scenario"])
    try:
        scenario = scenario.relative_to((cwd or Path.cwd()).resolve())
    except ValueError:
        pass
    args = ["ftcosim", "run", str(scenario)]
    for key in () if use_derived else ("stop", "step", "algorithm"):
        if key in manifest.get("experiment", {}):
            args += [f"--{key}", _cli_value(manifest["experiment"][key])]
    for target, value in sets.items():
        args += ["--set", f"{target}={_cli_value(value)}"]
    return " ".join(shlex.quote(a) for a in args)
