"""Evaluations of parameter points: every case of the campaign run once per point.

A point's runs go to the campaign executors as one batch with the rest of the population
(so a generation keeps every worker busy), each finished row is appended to the results
table at once (the campaign table format, flushed and fsync'ed), and a point already in
the table is never run again: a rerun of a killed tuning replays the optimiser against
the stored rows until it reaches points it has not seen.
"""
from __future__ import annotations

import hashlib
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.campaign.campaign import Campaign
from ftcosim.campaign.executors import Executor, make_executor
from ftcosim.campaign.metrics import (
    STATUS_FAILED,
    RunTask,
    execute_run,
    failed_row,
    metric_columns,
)
from ftcosim.campaign.table import Table, cell
from ftcosim.tuning.spec import Parameter, Tuning, TuningError

__all__ = ["Evaluation", "Evaluator", "BudgetSpent", "WallSpent", "AllFailed", "PENALTY",
           "derived_scenario", "check_fmus", "describe_infeasible"]

#: Added to the objective of an infeasible point (a failed run counts as one more), so
#: that every feasible point ranks above every infeasible one and the optimiser is still
#: led towards feasibility by the size of the violation.
PENALTY = 1e6


class BudgetSpent(Exception):
    """The evaluation budget is used up (raised out of the optimiser's map)."""


class WallSpent(Exception):
    """The wall-time budget of this call is used up."""


class AllFailed(TuningError):
    """Every evaluation so far failed: the set-up, not the parameters, is broken."""


def _toml(value: Any) -> str:
    from ftcosim.campaign.spec import toml_value

    return toml_value(value)


def derived_scenario(c: Campaign, label: str) -> str:
    """The campaign's own derived scenario (experiment, recorded signals, isolation)."""
    from ftcosim.campaign.spec import derived_scenario as campaign_scenario

    return campaign_scenario(c)


def _bound(sv: Any, key: str) -> float | None:
    raw = getattr(sv, key, None)
    if raw is None and getattr(sv, "declaredType", None) is not None:
        raw = getattr(sv.declaredType, key, None)
    try:
        return float(raw) if raw is not None else None
    except (TypeError, ValueError):
        return None


def check_fmus(t: Tuning, wiring: Any) -> list[str]:
    """Problems of the parameters against the FMUs' model descriptions."""
    problems = []
    for prm in t.parameters:
        for target in prm.targets:
            comp, _, var = target.partition(".")
            if comp == "events" or target.startswith("events["):
                continue
            md = wiring.models.get(comp)
            if md is None:
                problems.append(f"{t.label}: parameter '{prm.name}': no component '{comp}' "
                                f"(components: {', '.join(sorted(wiring.models))})")
                continue
            sv = next((v for v in md.modelVariables if v.name == var), None)
            if sv is None or sv.causality != "parameter":
                problems.append(f"{t.label}: parameter '{prm.name}': component '{comp}' "
                                f"({Path(str(getattr(md, 'modelName', comp)))}) has no "
                                f"parameter '{var}'")
                continue
            if prm.kind == "choice":
                continue
            lo, hi = _bound(sv, "min"), _bound(sv, "max")
            if lo is not None and prm.low < lo:
                problems.append(f"{t.label}: parameter '{prm.name}': low = {prm.low:g} is "
                                f"below {target}'s min {lo:g} in its FMU")
            if hi is not None and prm.high > hi:
                problems.append(f"{t.label}: parameter '{prm.name}': high = {prm.high:g} is "
                                f"above {target}'s max {hi:g} in its FMU")
    return problems


def point_key(values: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:10]


@dataclass
class Evaluation:
    """One parameter point over every case."""

    number: int  # position in the optimiser's sequence (1-based)
    phase: str
    values: dict[str, Any]
    key: str
    rows: list[dict[str, Any]]  # one per case, metrics as floats
    objective: float  # NaN when a case failed
    violation: float  # 0 = feasible; failed runs count inf
    failed: int
    new_runs: int = 0

    @property
    def feasible(self) -> bool:
        return self.failed == 0 and self.violation == 0.0

    @property
    def penalised(self) -> float:
        """What the optimiser minimises."""
        if self.feasible:
            return self.objective
        v = self.violation if math.isfinite(self.violation) else 0.0
        return PENALTY * (1 + self.failed) + min(v, PENALTY - 1)


def _floats(row: dict[str, Any], columns: list[str]) -> dict[str, Any]:
    """A row as the table stores it, numbers back as floats: fresh and replayed rows
    give the optimiser the same bits (repr round-trips every double)."""
    out = dict(row)
    for c in columns:
        text = cell(row.get(c, "nan"))
        out[c] = float(text) if text not in ("",) else math.nan
    return out


def _aggregate(values: list[float], weights: list[float], how: str) -> float:
    if any(math.isnan(v) for v in values):
        return math.nan
    if how == "max":
        return max(w * v for v, w in zip(values, weights))
    if how == "min":
        return min(w * v for v, w in zip(values, weights))
    if how == "sum":
        return math.fsum(w * v for v, w in zip(values, weights))
    if how == "mean":
        return math.fsum(w * v for v, w in zip(values, weights)) / max(math.fsum(weights),
                                                                         1e-300)
    return float(np.percentile(values, float(how[1:])))


@dataclass
class _Progress:
    """A line on stderr per batch and every ``interval`` s: evaluations, best, ETA."""

    total: int
    quiet: bool = False
    interval: float = 5.0
    t0: float = field(default_factory=time.perf_counter)
    text: str = ""

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._last = time.perf_counter()
        if not self.quiet:
            threading.Thread(target=self._beat, daemon=True, name="tune-progress").start()

    def _beat(self) -> None:
        while not self._stop.wait(1.0):
            if time.perf_counter() - self._last >= self.interval and self.text:
                self.show(self.text)

    def show(self, text: str) -> None:
        self.text = text
        if self.quiet:
            return
        with self._lock:
            el = time.perf_counter() - self.t0
            sys.stderr.write(f"ftcosim tune {int(el) // 60:02d}:{int(el) % 60:02d}: {text}\n")
            sys.stderr.flush()
            self._last = time.perf_counter()

    def close(self) -> None:
        self._stop.set()


class Evaluator:
    """Runs points over the cases on an executor, with the results table as the cache."""

    def __init__(self, t: Tuning, campaign: Campaign, cases: list[str], scenario: str,
                 limits: tuple[float, ...], table_path: Path, timings_path: Path,
                 workers: int | None = None, scheduler: str | None = None,
                 executor: Executor | None = None, progress: _Progress | None = None,
                 total: int = 0):
        self.t, self.c, self.cases, self.scenario, self.limits = t, campaign, cases, scenario, \
            limits
        self.metrics = metric_columns(campaign.metrics)
        self.params = [p.name for p in t.parameters]
        self.columns = ["id", "index", "eval", "phase", "case", *self.params, "status",
                        "error", "t_end", *self.metrics]
        self.table = Table(table_path, self.columns)
        self.cache: dict[str, dict[str, Any]] = {}
        self.timings_path = timings_path
        self._workers, self._scheduler, self._executor = workers, scheduler, executor
        self.ex: Executor | None = executor
        self.history: list[Evaluation] = []
        self.by_key: dict[str, Evaluation] = {}
        self.next_index = 0
        self.new_runs = 0
        self.cpu_s = 0.0
        self.run_wall_s = 0.0
        self.exec_wall_s = 0.0  # wall time spent inside batches that ran something
        self.budget = total
        self.deadline: float | None = None
        self.progress = progress
        self.n_workers: int | None = None

    # -- folder ----------------------------------------------------------------------------

    def open(self) -> None:
        done = self.table.open()
        for rid, row in done.items():
            if row.get("status") == STATUS_FAILED and row.get("error", "").startswith(
                    "interrupted"):
                continue
            self.cache[rid] = _floats(row, self.metrics)
        self.next_index = 1 + max((int(r["index"]) for r in done.values()), default=-1)
        self._timings = open(self.timings_path, "a", encoding="utf-8")

    def close(self) -> None:
        try:
            if self.ex is not None and self._executor is None:
                self.ex.close()
        finally:
            self.ex = None
            self.table.close()
            if getattr(self, "_timings", None) is not None:
                self._timings.close()
                self._timings = None

    # -- points ----------------------------------------------------------------------------

    def sets(self, values: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for prm in self.t.parameters:
            for target in prm.targets:
                out[target] = values[prm.name]
        return out

    def decode(self, u: Any) -> dict[str, Any]:
        return {p.name: p.decode(x) for p, x in zip(self.t.parameters, u)}

    def _run_id(self, key: str, i: int) -> str:
        return f"{key}-{i:02d}"

    def _score(self, number: int, phase: str, values: dict[str, Any], key: str,
               rows: list[dict[str, Any]], new: int) -> Evaluation:
        t = self.t
        failed = sum(1 for r in rows if r["status"] == STATUS_FAILED)
        by_case = dict(zip(self.cases, rows))
        if t.targets and not all(x.case in by_case for x in t.targets):
            obj = math.nan  # held-out cases: the targets name tuning cases
        elif t.targets:
            terms = [x.weight * abs(by_case[x.case][x.metric] / x.value - 1.0)
                     for x in t.targets]
            obj = _aggregate(terms, [1.0] * len(terms), t.over)
        else:
            vals = [r[t.metric] for r in rows]
            obj = _aggregate(vals, [t.weights.get(n, 1.0) for n in self.cases], t.over)
        violation = 0.0
        for con in t.constraints:
            for name, r in by_case.items():
                if (not con.cases or name in con.cases) and r["status"] != STATUS_FAILED:
                    violation += con.violation(r[con.metric])
        if failed:
            violation = math.inf
        return Evaluation(number, phase, values, key, rows, obj, violation, failed, new)

    def evaluate(self, points: list[dict[str, Any]], phase: str,
                 count: bool = True) -> list[Evaluation]:
        """Evaluate ``points`` (decoded values) in one batch; raises BudgetSpent after the
        last point the budget allows, WallSpent before a batch past the deadline."""
        out: list[Evaluation] = []
        spent = False
        if count and self.budget:
            room = self.budget - sum(1 for e in self.history if e.phase in ("start", "search",
                                                                             "polish"))
            if room < len(points):
                points, spent = points[:max(room, 0)], True
        keys = [point_key(v) for v in points]
        todo: list[RunTask] = []
        meta: dict[str, tuple[int, str, dict[str, Any]]] = {}
        number0 = len(self.history)
        for j, (values, key) in enumerate(zip(points, keys)):
            for i, _case in enumerate(self.cases):
                rid = self._run_id(key, i)
                if rid in self.cache or rid in meta:
                    continue
                sets = {**self.c.runs[i].sets, **self.sets(values)}
                task = RunTask(rid, self.next_index, self.scenario, sets, self.c.metrics,
                               self.limits)
                meta[rid] = (number0 + j + 1, _case, values)
                self.next_index += 1
                todo.append(task)
        if todo:
            if self.deadline is not None and time.perf_counter() > self.deadline:
                raise WallSpent
            self._run(todo, meta, phase)
        for j, (values, key) in enumerate(zip(points, keys)):
            rows = [self.cache[self._run_id(key, i)] for i in range(len(self.cases))]
            new = sum(1 for i in range(len(self.cases)) if self._run_id(key, i) in meta)
            ev = self._score(number0 + j + 1, phase, values, key, rows, new)
            self.history.append(ev)
            self.by_key.setdefault(key, ev)
            out.append(ev)
        if self.history and all(e.failed == len(self.cases) for e in self.history):
            first = self.history[0].rows[0]
            raise AllFailed(f"{self.t.label}: every evaluation so far failed "
                            f"({len(self.history)} points); the first run's error: "
                            f"{first.get('error') or '?'}")
        self._report()
        if spent:
            raise BudgetSpent
        return out

    def _run(self, todo: list[RunTask], meta: dict[str, tuple[int, str, dict[str, Any]]],
             phase: str) -> None:
        if self.ex is None:
            if self._scheduler or self._workers == 0:
                self.ex = make_executor(self._workers, self._scheduler)
            else:
                import os

                from ftcosim.tuning.pool import PersistentPool

                n = self._workers if self._workers is not None else (os.cpu_count() or 1)
                if n < 0:
                    raise TuningError(f"--workers {n}: must be >= 0")
                self.ex = PersistentPool(n)
        t0 = time.perf_counter()
        try:
            for task, row in self.ex.run(execute_run, todo, failed_row):
                number, case, values = meta[task.run_id]
                wall_s, cpu_s = row.pop("_wall_s", math.nan), row.pop("_cpu_s", math.nan)
                row.update(id=task.run_id, index=task.index, eval=number, phase=phase,
                           case=case, **values)
                self.table.append(row)
                self._timings.write(f"{task.run_id},{wall_s!r},{cpu_s!r}\n")
                self._timings.flush()
                self.cache[task.run_id] = _floats(row, self.metrics)
                self.new_runs += 1
                if math.isfinite(cpu_s):
                    self.cpu_s += cpu_s
                    self.run_wall_s += wall_s
                self._report(show=False)
        finally:
            self.exec_wall_s += time.perf_counter() - t0

    # -- progress --------------------------------------------------------------------------

    def best(self, phases: tuple[str, ...] = ("start", "search", "polish")) -> Evaluation | None:
        pool = [e for e in self.history if e.phase in phases]
        return min(pool, key=lambda e: (e.penalised, e.number)) if pool else None

    def _report(self, show: bool = True) -> None:
        """The progress line; ``show`` False only updates what the 5 s heartbeat prints
        (within a batch, run by run)."""
        if self.progress is None:
            return
        searched = sum(1 for e in self.history if e.phase in ("start", "search", "polish"))
        b = self.best()
        best = "-" if b is None else (f"{b.objective:.6g}" if b.feasible else
                                      f"{b.penalised:.3g} (infeasible)")
        eta = "--:--"
        total = self.t.evaluations
        if self.new_runs and self.budget:
            per_point = self.exec_wall_s / max(self.new_runs, 1) * len(self.cases)
            left = max(total - searched, 0) * per_point
            eta = f"{int(left) // 60:02d}:{int(left) % 60:02d}"
        text = (f"{searched}/{total} evaluations ({self.new_runs} runs now, "
                f"{len(self.cache)} in the table), best {best}, eta {eta}")
        if not self.budget:  # the held-out cases: no search, a few runs
            text = f"held-out cases: {self.new_runs} runs now, {len(self.cache)} in their table"
        if show:
            self.progress.show(text)
        else:
            self.progress.text = text

    def mapper(self, phase: str) -> Callable[[Callable[[Any], float], Any], list[float]]:
        """The ``workers`` map of scipy's differential_evolution: a whole population per
        batch on the executor; ``func`` then reads each objective from the cache."""
        def map_(func: Callable[[Any], float], xs: Any) -> list[float]:
            xs = [np.asarray(x, dtype=float) for x in xs]
            self.evaluate([self.decode(x) for x in xs], phase)
            return [func(x) for x in xs]
        return map_

    def cached_objective(self, u: Any) -> float:
        return self.by_key[point_key(self.decode(u))].penalised


def describe_infeasible(t: Tuning, ev: Evaluation, cases: list[str]) -> str:
    """The first reason why ``ev`` is infeasible, as a phrase."""
    for name, row in zip(cases, ev.rows):
        if row["status"] == "failed":
            return f"case '{name}' failed: {row.get('error', '')}"
        for con in t.constraints:
            if (not con.cases or name in con.cases) and con.violation(row[con.metric]) > 0:
                return f"case '{name}': {con.metric} = {row[con.metric]:.6g} breaks " \
                       f"{con.text()}"
    return "infeasible"


def parameter_start(prm: Parameter, wiring: Any) -> Any:
    """The start value: the file's ``start``, else the FMU's start value when in bounds."""
    if prm.start is not None:
        return prm.start
    starts = []
    for target in prm.targets:
        comp, _, var = target.partition(".")
        md = wiring.models.get(comp)
        sv = next((v for v in md.modelVariables if v.name == var), None) if md else None
        starts.append(None if sv is None else sv.start)
    if not starts or starts[0] is None or any(s != starts[0] for s in starts):
        return None
    raw = starts[0]
    if isinstance(raw, str) and raw.lower() in ("true", "false"):
        raw = raw.lower() == "true"  # fmpy gives a Boolean's start as its XML text
    if prm.kind == "choice":
        return raw if raw in prm.values else None
    try:
        x = float(raw)
    except (TypeError, ValueError):
        return None
    if not prm.low <= x <= prm.high:
        return None
    return int(x) if prm.kind == "integer" else x
