"""``ftcosim tune``: a library optimiser over co-simulations of a set of cases.

The search is deterministic for a given file: scipy's ``differential_evolution`` with a
fixed seed and ``updating='deferred'`` (a whole population per batch, the batches mapped
onto the campaign executors through its ``workers`` argument), then an optional
``minimize`` polish (Nelder-Mead or Powell) from the best point. Every run's row goes into
``results.csv`` as it finishes; a rerun replays the same optimiser against those rows
(no simulation for a point already there) and carries on where the killed call stopped.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution, minimize

from ftcosim.campaign.campaign import FolderLock
from ftcosim.campaign.folder import model_defaults
from ftcosim.campaign.folder import write_atomic as _write_atomic
from ftcosim.master import check_scenario, load_scenario
from ftcosim.tuning.evaluate import (
    AllFailed,
    BudgetSpent,
    Evaluation,
    Evaluator,
    WallSpent,
    _Progress,
    check_fmus,
    derived_scenario,
    describe_infeasible,
    parameter_start,
)
from ftcosim.tuning.spec import Tuning, TuningError, load_tuning

__all__ = ["run_tuning", "TuneSummary", "RESULTS", "HOLDOUT", "STATE", "BEST", "REPORT"]

RESULTS, HOLDOUT, STATE, BEST, REPORT = ("results.csv", "holdout.csv", "state.json",
                                         "best.toml", "report.md")
SCENARIO, HOLDOUT_SCENARIO, TIMINGS = "scenario.toml", "holdout_scenario.toml", "timings.csv"
EVALUATIONS = "evaluations.csv"


@dataclass
class TuneSummary:
    folder: Path
    status: str  # finished | budget | wall
    best: Evaluation | None
    start: Evaluation | None
    evaluations: int  # points of the search (start, search, polish)
    new_runs: int  # runs simulated by this call
    table_runs: int
    wall_s: float
    cpu_s: float
    workers: int
    rerun: bool = False  # finished earlier: nothing was run
    calls: list = field(default_factory=list)  # every call that ran something, so far

    def line(self, label: str) -> str:
        if self.best is None:
            return f"{label}: no evaluation; results in {self.folder}"
        b = self.best
        best = f"{b.objective:.6g}" if b.feasible else f"{b.penalised:.4g} (infeasible)"
        use = f"{100 * self.cpu_s / (self.wall_s * self.workers):.0f} %" \
            if self.wall_s > 0 and self.new_runs else "-"
        done = "finished earlier, nothing rerun; " if self.rerun else ""
        return (f"{label}: {done}{self.status}; best objective {best} after {self.evaluations} "
                f"evaluations ({self.new_runs} runs now, {self.table_runs} in the table); "
                f"{self.wall_s:.1f} s wall, CPU use {use} of {self.workers} workers; "
                f"best point in {self.folder / BEST}, report {self.folder / REPORT}")


def _prepare_cases(t: Tuning, c: Any, work: Path, name: str) -> tuple[str, Any, tuple]:
    """The derived scenario's text, checked against the FMUs with the first case's
    settings (a copy in ``work``), and the limit defaults."""
    text = derived_scenario(c, t.label)
    trial = work / name
    trial.write_text(text, encoding="utf-8")
    wiring = check_scenario(trial, sets=c.runs[0].sets if c.runs else None)
    for run in c.runs[1:50]:  # every case's own settings (inline cases are unchecked so far)
        check_scenario(trial, sets=run.sets)
    return text, wiring, model_defaults(wiring, c.metrics)


def _scenario_values(path: Path) -> dict[str, Any]:
    comps = load_scenario(path).resolved.get("components", {})
    return {f"{n}.{k}": v for n, comp in comps.items()
            for k, v in (comp.get("parameters") or {}).items()}


def _starts(t: Tuning, wiring: Any, scenario: Path) -> dict[str, Any] | None:
    """The start point: ``start`` of the file, else the base scenario's value, else the
    FMU's start value; None when some parameter has none (the search starts at random)."""
    base = _scenario_values(scenario)
    out = {}
    for prm in t.parameters:
        value = prm.start
        if value is None:
            given = [base.get(tg) for tg in prm.targets]
            if given[0] is not None and all(g == given[0] for g in given):
                value = given[0]
                if prm.kind != "choice" and not prm.low <= value <= prm.high:
                    value = None
        if value is None:
            value = parameter_start(prm, wiring)
        if value is None:
            return None
        out[prm.name] = value
    return out


def _state(folder: Path, t: Tuning, ev: Evaluator, status: str, phase: str,
           extra: dict[str, Any] | None = None) -> None:
    b = ev.best()
    doc = {"fingerprint": t.fingerprint(), "tuning": str(t.path), "status": status,
           "phase": phase, "budget": {"evaluations": t.evaluations, "wall": t.wall},
           "evaluations": sum(1 for e in ev.history if e.phase in ("start", "search",
                                                                     "polish")),
           "runs_in_table": len(ev.cache),
           "best": None if b is None else {"number": b.number, "values": b.values,
                                           "objective": b.objective, "feasible": b.feasible,
                                           "penalised": b.penalised},
           **(extra or {})}
    _write_atomic(folder / STATE, json.dumps(doc, indent=2, default=str) + "\n")


def _check_folder(folder: Path, t: Tuning) -> dict[str, Any] | None:
    state = folder / STATE
    if not state.is_file():
        if (folder / RESULTS).is_file():
            raise TuningError(f"{folder}: holds a results table but no {STATE}; use another "
                              "--out folder")
        return None
    try:
        doc = json.loads(state.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise TuningError(f"{state}: unreadable ({exc}); use another --out folder") from None
    if doc.get("fingerprint") != t.fingerprint():
        raise TuningError(f"{folder} holds a tuning of another definition (parameters, "
                          "objective, constraints, optimiser, seed or cases changed); use "
                          "another --out folder")
    return doc


def _search(t: Tuning, ev: Evaluator, start: dict[str, Any] | None) -> str:
    """Differential evolution, then the polish; 'finished', 'budget' or 'wall'."""
    opt = t.optimizer
    polish_n = opt["polish_evaluations"] if opt["polish"] != "none" else 0
    bounds = [p.bounds() for p in t.parameters]
    x0 = None if start is None else [p.encode(start[p.name]) for p in t.parameters]
    ev.budget = max(t.evaluations - polish_n, 1)
    status = "finished"
    try:
        differential_evolution(
            ev.cached_objective, bounds, x0=x0, seed=t.seed, popsize=opt["popsize"],
            mutation=tuple(opt["mutation"]) if isinstance(opt["mutation"], list)
            else opt["mutation"], recombination=opt["recombination"], tol=opt["tol"],
            maxiter=100000, init=opt["init"], polish=False, updating="deferred",
            workers=ev.mapper("search"))
    except BudgetSpent:
        status = "budget" if polish_n == 0 else "finished"
    if polish_n and ev.best() is not None:
        ev.budget = t.evaluations
        b = ev.best()
        u0 = np.array([p.encode(b.values[p.name]) for p in t.parameters])

        def f(u: Any) -> float:
            return ev.evaluate([ev.decode(u)], "polish")[0].penalised

        method = {"nelder-mead": "Nelder-Mead", "powell": "Powell"}[opt["polish"]]
        try:
            minimize(f, u0, method=method, bounds=bounds,
                     options={"maxfev": polish_n, "xatol": 1e-4, "fatol": 1e-6}
                     if method == "Nelder-Mead" else {"maxfev": polish_n, "xtol": 1e-4,
                                                      "ftol": 1e-6})
        except BudgetSpent:
            status = "budget"
    return status


def _sensitivity(t: Tuning, ev: Evaluator) -> None:
    """One-at-a-time points around the optimum: k * 5 % of each range, both sides."""
    b = ev.best()
    if b is None or not t.sensitivity:
        return
    points = []
    for p in t.parameters:
        lo, hi = p.bounds()
        u = p.encode(b.values[p.name])
        for k in range(1, t.sensitivity + 1):
            for sign in (-1, 1):
                step = 1.0 if p.kind in ("choice", "integer") else 0.05 * (hi - lo)
                v = p.decode(u + sign * k * step)
                point = {**b.values, p.name: v}
                if point != b.values and point not in points:
                    points.append(point)
    if points:
        ev.evaluate(points, "sensitivity", count=False)


def best_scenario(t: Tuning, folder: Path, values: dict[str, Any], objective: float) -> str:
    """A scenario file that ``extends`` the base with the cases' fixed settings and the
    best parameters."""
    from ftcosim.tuning.evaluate import _toml

    base = Path(t.campaign.scenario)
    try:
        rel = os.path.relpath(base, folder)
    except ValueError:
        rel = str(base)
    sets: dict[str, dict[str, Any]] = {}
    for target, value in {**t.campaign.fixed,
                          **{tg: values[p.name] for p in t.parameters
                             for tg in p.targets}}.items():
        comp, _, var = target.partition(".")
        sets.setdefault(comp, {})[var] = value
    lines = [f"# Best point of {t.label} (ftcosim tune): objective {objective:.6g}.",
             "# Tuned, not derived: see the report beside this file.",
             f"extends = {json.dumps(rel)}", ""]
    for comp, params in sets.items():
        lines.append(f"[components.{comp}.parameters]")
        lines += [f"{json.dumps(k)} = {_toml(v)}" for k, v in params.items()]
        lines.append("")
    return "\n".join(lines)


def _write_evaluations(folder: Path, t: Tuning, ev: Evaluator) -> None:
    names = [p.name for p in t.parameters]
    lines = [",".join(["eval", "phase", "key", *names, "objective", "violation", "failed",
                       "feasible", "penalised"])]
    for e in ev.history:
        lines.append(",".join([str(e.number), e.phase, e.key,
                               *(str(e.values[n]) for n in names), repr(e.objective),
                               repr(e.violation), str(e.failed), str(e.feasible).lower(),
                               repr(e.penalised)]))
    _write_atomic(folder / EVALUATIONS, "\n".join(lines) + "\n")


def run_tuning(path: str | Path, *, out: str | Path | None = None,
               workers: int | None = None, scheduler: str | None = None,
               progress: bool = True, executor: Any = None,
               report: bool = True) -> TuneSummary:
    """Run (or resume) the tuning of ``path``; every check happens before the first run."""
    with tempfile.TemporaryDirectory(prefix="ftcosim-tune-") as work_dir:
        work = Path(work_dir)
        t = load_tuning(path, work)
        text, wiring, limits = _prepare_cases(t, t.campaign, work, SCENARIO)
        problems = check_fmus(t, wiring)
        t.fmus = tuple(sorted((n, str(md.guid)) for n, md in wiring.models.items()))
        hold = None
        if t.holdout is not None:
            hold = _prepare_cases(t, t.holdout, work, HOLDOUT_SCENARIO)
            if t.holdout.metrics != t.campaign.metrics:
                problems.append(f"{t.label}: holdout {t.holdout.path.name}: its [metrics] "
                                "differ from the cases' campaign")
        if problems:
            raise TuningError(problems)
        start = _starts(t, wiring, work / SCENARIO)
        # Checked once with the start values (or the lower bounds): a value an FMU refuses
        # is known before any run.
        probe = start or {p.name: p.decode(p.bounds()[0]) for p in t.parameters}
        check_scenario(work / SCENARIO, sets={**(t.campaign.runs[0].sets or {}),
                                              **{tg: probe[p.name] for p in t.parameters
                                                 for tg in p.targets}})
    folder = Path(out) if out is not None else (t.out or Path("out") / "tuning" / t.path.stem)
    if folder.exists() and not folder.is_dir():
        raise TuningError(f"{folder}: --out must be a folder; this is a file")
    state = _check_folder(folder, t) if folder.is_dir() else None
    folder.mkdir(parents=True, exist_ok=True)
    lock = FolderLock(folder)
    try:
        lock.acquire()
    except Exception as exc:  # noqa: BLE001 - the campaign's lock message, said as ours
        raise TuningError(str(exc).replace("another campaign", "another tuning")) from None
    try:
        return _run_locked(t, folder, text, limits, hold, start, state, workers, scheduler,
                           progress, executor, report)
    finally:
        lock.release()


def _run_locked(t: Tuning, folder: Path, text: str, limits: tuple, hold: Any,
                start: dict[str, Any] | None, state: dict[str, Any] | None,
                workers: int | None, scheduler: str | None, progress: bool, executor: Any,
                report: bool) -> TuneSummary:
    rerun = bool(state and state.get("status") == "finished"
                 and state.get("budget", {}).get("evaluations") == t.evaluations)
    _write_atomic(folder / SCENARIO, text)
    if hold is not None:
        _write_atomic(folder / HOLDOUT_SCENARIO, hold[0])
    _write_atomic(folder / "tuning.json", json.dumps(
        {"tuning": str(t.path), "description": t.description, "fingerprint": t.fingerprint(),
         "cases": t.cases, "parameters": [vars(p) for p in t.parameters],
         "optimizer": t.optimizer, "seed": t.seed,
         "budget": {"evaluations": t.evaluations, "wall": t.wall}}, indent=2,
        default=str) + "\n")
    bar = _Progress(t.evaluations, quiet=not progress)
    ev = Evaluator(t, t.campaign, t.cases, str(folder / SCENARIO), limits, folder / RESULTS,
                   folder / TIMINGS, workers, scheduler, executor, bar, t.evaluations)
    hv = None
    # Before the first run: a folder with rows always says which tuning they belong to.
    _write_atomic(folder / STATE, json.dumps({**(state or {}), "fingerprint": t.fingerprint(),
                                              "tuning": str(t.path), "status": "running"},
                                             indent=2, default=str) + "\n")
    t0 = time.perf_counter()
    if t.wall is not None and not rerun:
        ev.deadline = t0 + t.wall
    status, phase = "interrupted", "start"
    try:
        ev.open()
        if start is not None:
            s = ev.evaluate([start], "start")[0]
            if not s.feasible:
                raise TuningError(f"{t.label}: the start point is infeasible: "
                                  f"{describe_infeasible(t, s, t.cases)}; widen the "
                                  "constraints or give feasible start values")
        phase = "search"
        status = _search(t, ev, start)
        _state(folder, t, ev, "running", "sensitivity")
        phase = "sensitivity"
        _sensitivity(t, ev)
        if hold is not None:
            phase = "holdout"
            hv = Evaluator(t, t.holdout, t.holdout_cases, str(folder / HOLDOUT_SCENARIO),
                           hold[2], folder / HOLDOUT, folder / TIMINGS, workers, scheduler,
                           executor, bar, 0)
            hv.ex = ev.ex if executor is None else executor
            hv._executor = executor if executor is not None else ev.ex
            hv.open()
            b = ev.best()
            points = [p for p in ([start] if start else []) + [b.values] if p is not None]
            hv.evaluate(list({json.dumps(p, sort_keys=True): p for p in points}.values()),
                        "holdout", count=False)
        final = "finished"
    except WallSpent:
        status, final = "wall", "wall"
    except (KeyboardInterrupt, AllFailed, TuningError):
        _state(folder, t, ev, "interrupted", phase, {"calls": list((state or {}).get(
            "calls", [])) + [{"runs": ev.new_runs, "wall_s": time.perf_counter() - t0,
                              "cpu_s": ev.cpu_s, "workers": ev.n_workers or 0}]})
        _write_evaluations(folder, t, ev)
        raise
    finally:
        wall = time.perf_counter() - t0
        bar.close()
        ev.n_workers = getattr(ev.ex, "workers", None) or getattr(
            hv.ex if hv is not None else None, "workers", None)
        if hv is not None:
            ev.new_runs += hv.new_runs
            ev.cpu_s += hv.cpu_s
            hv.close()
        ev.close()
    b = ev.best()
    st = next((e for e in ev.history if e.phase == "start"), None)
    n_workers = ev.n_workers or (workers if workers else os.cpu_count() or 1)
    summary = TuneSummary(folder, status, b, st, sum(1 for e in ev.history if e.phase in (
        "start", "search", "polish")), ev.new_runs, len(ev.cache), wall, ev.cpu_s,
        int(n_workers), rerun)
    _write_evaluations(folder, t, ev)
    if b is not None:
        _write_atomic(folder / BEST, best_scenario(t, folder, b.values, b.objective))
    calls = list((state or {}).get("calls", []))
    if ev.new_runs:  # the calls that simulated something, for the report's figures
        calls.append({"runs": ev.new_runs, "wall_s": wall, "cpu_s": ev.cpu_s,
                      "workers": summary.workers})
    summary.calls = calls
    _state(folder, t, ev, "finished" if final == "finished" else final, "done",
           {"result": status, "calls": calls})
    if report:
        from ftcosim.tuning.report import write_report

        write_report(folder, t, ev, hv, summary)
    return summary
