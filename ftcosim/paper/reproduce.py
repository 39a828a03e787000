"""``ftcosim reproduce``: the paper's Table 2 and figures from the component FMUs.

Builds missing or stale FMUs, runs the five cases of Table 2 as co-simulations in
parallel processes, and writes the table, the figures and the constraint and
feasibility reports into one folder. Here: the cases' set-up, the worker processes (their
run, log lines and progress queue) and the command; what a run gives the analysis is in
:mod:`~ftcosim.paper.casedata`, the progress display in :mod:`~ftcosim.paper.progress`,
the Markdown reports in :mod:`~ftcosim.paper.reports`.
"""
from __future__ import annotations

import argparse
import logging
import multiprocessing
import queue as queue_module
import re
import sys
import time
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.fmubuild.build import COMPONENTS_DIR
from ftcosim.fmubuild.flavours import FLAVOURS, build_flavour
from ftcosim.master import end_worker
from ftcosim.paper.analysis import (
    CASES,
    GROUPS,
    CaseMetrics,
    case_metrics,
    table2_csv,
    thin,
)
from ftcosim.paper.casedata import U_M, CaseRun, _signals, run_u_m
from ftcosim.paper.feasibility import feasibility_markdown
from ftcosim.paper.progress import CaseProgress, _Reporter
from ftcosim.paper.reports import (
    _violations,
    constraints_markdown,
    horizon_warning,
    table2_report,
)

__all__ = ["SCENARIOS_DIR", "FMU_DIR", "PLANT_MODELS", "PRESETS", "CasesFailed", "preset_stems",
           "reproduce"]

ROOT = COMPONENTS_DIR.parent
SCENARIOS_DIR = ROOT / "scenarios"
FMU_DIR = ROOT / "fmus"

#: Parameter settings per plant model. "printed" is eq. 50 as the paper prints it, which
#: the paper's authors most likely simulated; "corrected" is the Euler-Lagrange model.
#: The controller's nominal model (MB mode) follows the plant it is meant to control.
PLANT_MODELS: dict[str, dict[str, Any]] = {
    "printed": {"plant.paper_eq50": True, "controller.paper_eq50": True},
    "corrected": {"plant.paper_eq50": False, "controller.paper_eq50": False},
}

#: Scenario sets of ``--preset``: the principled defaults (the default), or the constants
#: the paper leaves open calibrated to its Table 2 (tuning/table2_calibration.toml;
#: calibrated, not derived: docs/paper-notes.md, section 7).
PRESETS: dict[str, str] = {"defaults": "paper_{mode}", "calibrated": "paper_calibrated_{mode}"}


def paper_figures(cases: Mapping[str, Mapping[str, np.ndarray]], out: Path,
                  groups: tuple[str, ...], **options: Any) -> list[Path]:
    """:func:`ftcosim.paper.figures.paper_figures`, imported when first drawn.

    matplotlib takes ~0.6 s to import; every command that loads this module as a CLI
    plugin (``ftcosim run`` among them) would pay for it otherwise.
    """
    from ftcosim.paper.figures import paper_figures as draw

    return draw(cases, out, groups, **options)


#: Set in each worker process by the pool's initializer: where step progress goes.
_PROGRESS_QUEUE: Any = None


#: ``t = 15.312000000000001`` (t0 + k h as an FMU prints it) shown as ``t = 15.312``.
_LONG_TIME = re.compile(r"(\bt = )(-?\d+\.\d{12,}(?:e[-+]?\d+)?)")


#: The case a worker process runs now (set by :func:`_run_case`): its log lines name it.
_CASE: str = ""
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


class _WorkerLogFormat(logging.Formatter):
    """FMU log lines of a worker as ``ftcosim`` prints them, times with 12 digits, each
    after the name of its case (two workers' lines interleave on one stderr)."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        text = _LONG_TIME.sub(lambda m: f"{m[1]}{float(m[2]):.12g}", text)
        return f"{_CASE}: {text}" if _CASE else text


class _Repeats(logging.Filter):
    """Lets the first warning of each pattern (the message without its numbers) of a
    case pass and counts the repeats, said once when the case ends."""

    def __init__(self) -> None:
        super().__init__()
        self.counts: dict[tuple[str, str], int] = {}

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003 - logging's name
        if record.levelno < logging.WARNING or not _CASE:
            return True
        key = (record.name, _NUMBER.sub("#", record.getMessage()))
        self.counts[key] = self.counts.get(key, 0) + 1
        return self.counts[key] == 1

    def flush_case(self) -> None:
        held = sum(n - 1 for n in self.counts.values() if n > 1)
        self.counts.clear()
        if held:
            logging.getLogger("ftcosim").warning(
                "%d repeats of the warnings above held back", held)


_REPEATS = _Repeats()


def _init_worker(progress_queue: Any) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = progress_queue
    end_worker()  # no pythonfmu crash at the worker's exit (ftcosim.master.process_exit)
    # A spawned worker has no logging set-up: its FMU warnings would reach stderr bare,
    # through logging's last resort. Name their source, as the command line does.
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_WorkerLogFormat("%(levelname)s %(name)s: %(message)s"))
    handler.addFilter(_REPEATS)
    log = logging.getLogger("ftcosim")
    if not log.handlers:
        log.addHandler(handler)


def _run_case(stem: str, mode: str, runs_dir: str, stop: float | None,
              sets: Mapping[str, Any], fmus: str = "native") -> CaseRun:
    global _CASE
    _CASE = stem
    try:
        return _run_named_case(stem, mode, runs_dir, stop, sets, fmus)
    finally:
        _REPEATS.flush_case()
        _CASE = ""


def _run_named_case(stem: str, mode: str, runs_dir: str, stop: float | None,
                    sets: Mapping[str, Any], fmus: str) -> CaseRun:
    # Runs in a worker process: import the master there.
    from ftcosim.master import SimulationError, run

    progress = _Reporter(stem, _PROGRESS_QUEUE) if _PROGRESS_QUEUE is not None else None
    if progress is not None:
        progress(0, 1)  # started
    t0 = time.perf_counter()
    try:
        result = run(SCENARIOS_DIR / f"{stem}.toml", out=runs_dir, stop=stop, sets=dict(sets),
                     fmus=fmus, progress=progress)
        if progress is not None:  # the master reports every 0.5 %, not always the last step
            n = int(result.meta.get("n_steps", 1))
            progress(n, n)
        return CaseRun(mode, stem, result.status, time.perf_counter() - t0,
                       str(result.csv_path), data=_signals(result.data),
                       u_m=run_u_m(result.meta))
    except SimulationError as exc:
        partial = getattr(exc, "result", None)
        csv = partial.csv_path if partial is not None else None
        data = _signals(partial.data) if partial is not None and len(partial.data) else None
        u_m = run_u_m(partial.meta) if partial is not None else U_M
        return CaseRun(mode, stem, "failed", time.perf_counter() - t0, str(csv or ""),
                       str(exc), data, u_m)


def _run_all(pool: ProcessPoolExecutor, futures: dict[Any, str], bar: CaseProgress | None,
             q: Any, log: Any) -> dict[str, CaseRun]:
    """Wait for the five runs, feeding their progress to ``bar`` as it arrives."""
    done: dict[str, CaseRun] = {}
    pending = set(futures)
    while pending:
        finished, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
        while q is not None:
            try:
                stem, k, n = q.get_nowait()
            except (queue_module.Empty, OSError, ValueError):
                break
            if bar is not None:
                bar.update(stem, k, n)
        for f in finished:
            r = done[futures[f]] = f.result()
            if bar is not None:
                bar.finish(r.stem, r.status, r.wall_s)
            else:
                log(f"{r.stem}: {r.status} in {r.wall_s:.1f} s")
        if bar is not None:
            bar.tick()
    return done


def preset_stems(preset: str, log: Any = None) -> list[str]:
    """The scenario stems of the five cases under ``preset`` (:data:`PRESETS`); says which
    through ``log`` unless they are the defaults."""
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r} must be one of {', '.join(PRESETS)}")
    stems = [PRESETS[preset].format(mode=mode) for _s, mode, _l in CASES]
    if log is not None and _preset_note(preset):
        log(f"{_preset_note(preset)[:-2]}: {', '.join(f'{s}.toml' for s in stems)}")
    return stems


def _preset_note(preset: str) -> str:
    """The line table2.md gets for a preset other than the defaults ("" for them)."""
    return "" if preset == "defaults" else (f"Preset {preset}: the constants the paper leaves "
                                            "open calibrated to Table 2, not derived.\n")


def reproduce(out: str | Path, jobs: int = 2, stop: float | None = None,
              plant_model: str = "printed", build: bool = True,
              log: Any = print, fmus: str = "native",
              progress: bool | CaseProgress = False,
              preset: str = "defaults") -> dict[str, CaseMetrics]:
    """Run the five cases and write every report into ``out``; return the metrics.

    ``preset = "calibrated"`` runs ``scenarios/paper_calibrated_<mode>.toml`` (see
    :data:`PRESETS`) instead of ``paper_<mode>.toml``.

    ``fmus = "python"`` runs the pythonfmu twins (``fmus/python/``) instead of the native
    FMUs (same equations; about 7x slower). ``progress``: True shows per-case progress on
    stderr (:class:`CaseProgress`), or pass one.
    """
    if plant_model not in PLANT_MODELS:
        raise ValueError(f"plant model {plant_model!r} must be one of {', '.join(PLANT_MODELS)}")
    out = Path(out)
    horizon = f"t in [0, {stop:g}] s" if stop is not None else "t in [0, 20] s"
    log(f"reproduce: the {len(CASES)} cases of Table 2, {plant_model} plant, {fmus} FMUs, "
        f"{horizon}, on {max(1, jobs)} processes, into {out}")
    short = horizon_warning(stop)
    if short:
        log(f"warning: {short}")
    if plant_model == "corrected":
        log("warning: with the corrected plant the paper's scenario is not feasible: near "
            "t = 5 pi joint 1 needs more torque than u_M1 allows, and modes that wind up "
            "lose the arm (|e1| of radians to tens of radians); see docs/paper-notes.md")
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if build:
        log(f"checking the {fmus} FMUs in {FMU_DIR} (stale ones are rebuilt)")
        flavour = next(f for f in FLAVOURS if f.kind == fmus and f.fmi == 2)
        for path in build_flavour(flavour, FMU_DIR, only_stale=True):
            log(f"built {path}")
    sets = PLANT_MODELS[plant_model]
    stems = preset_stems(preset, log)
    bar = progress if isinstance(progress, CaseProgress) else (
        CaseProgress(stems) if progress else None)
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue() if bar is not None else None
    t0 = time.perf_counter()
    # Spawned, not forked: the parent may hold FMU libraries and their threads.
    try:
        with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx,
                                 initializer=_init_worker, initargs=(q,)) as pool:
            futures = {pool.submit(_run_case, stem, mode, str(runs_dir), stop, sets, fmus): stem
                       for stem, (_s, mode, _label) in zip(stems, CASES)}
            # Five runs on two processes leave one idle at the end: the report fills it.
            feasible = pool.submit(feasibility_markdown, U_M, 20.0, plant_model)
            done = _run_all(pool, futures, bar, q, log)
            if bar is not None:
                bar.close()
                bar = None
            runs = [done[stem] for stem in stems]
            wall = time.perf_counter() - t0
            log(f"the {len(runs)} runs took {wall:.1f} s; drawing the figures and writing the "
                "reports")
            cases = {r.mode: r.data for r in runs if r.data is not None}
            # Drawing dominates what is left: the three figure groups go to the pool too.
            shown = {mode: thin(data) for mode, data in cases.items()}
            figures = [pool.submit(paper_figures, shown, out, (group,),
                                   plant_model=plant_model, fmus=fmus,
                                   horizon=horizon if stop is not None else "")
                       for group in GROUPS]
            metrics = {}
            for r in runs:
                if r.error:
                    log(f"{r.stem}: FAILED: {r.error}")
                if r.data is not None:
                    d = r.data
                    metrics[r.mode] = case_metrics(
                        r.mode, d["t"], (d["e11"], d["e12"]), (d["b11"], d["b12"]),
                        (d["tau_sd1"], d["tau_sd2"]), r.u_m)
            for line in _violations(metrics, runs):
                log(f"warning: {line}")
            header = (f"# Table 2: max |e1| during the actuator faults\n\nPlant model: "
                      f"{plant_model}; {horizon}; co-simulation of the component FMUs "
                      f"({fmus}), h = 1 ms.\n"
                      + _preset_note(preset)
                      + "Run status: " + ", ".join(f"{r.stem} {r.status} ({r.wall_s:.1f} s)"
                                                 for r in runs)
                      + f"; wall time of the five runs: {wall:.1f} s.\n\n")
            (out / "table2.md").write_text(header + table2_report(metrics, stop))
            (out / "table2.csv").write_text(table2_csv(metrics))
            (out / "constraints.md").write_text(constraints_markdown(metrics, plant_model))
            (out / "feasibility.md").write_text(feasible.result())
            for f in figures:
                f.result()
    finally:
        if bar is not None:
            bar.close()
        if q is not None:
            q.close()
            q.join_thread()
    failed = [r for r in runs if r.status != "completed"]
    if failed:
        raise CasesFailed([f"{r.stem}: {r.error}" for r in failed], metrics)
    return metrics


class CasesFailed(RuntimeError):
    """Some of the five runs failed; the reports hold what the others computed."""

    def __init__(self, problems: list[str], metrics: dict[str, CaseMetrics]):
        super().__init__("; ".join(problems))
        self.problems = problems
        self.metrics = metrics


_EXAMPLES = """examples:
  ftcosim reproduce --out out/paper
  ftcosim reproduce --out out/corrected --plant-model corrected   # loses the arm: see README
  ftcosim reproduce --out out/python --fmus python      # the pythonfmu twins
  ftcosim reproduce --out out/quick --stop 6 --jobs 2   # first fault window only, no ratios

writes OUT/table2.md, table2.csv, constraints.md, feasibility.md, the figures
(fig03..fig15 PNG) and OUT/runs/<case>.csv|json; progress goes to stderr.
"""


def register(sub: Any) -> None:
    """Add ``reproduce`` to the ``ftcosim`` subcommands (found via cli.PLUGIN_MODULES)."""
    p = sub.add_parser("reproduce", help="run the five Table 2 cases, write table, figures, "
                       "constraint and feasibility reports",
                       description="Run the five cases of the paper's Table 2 as "
                       "co-simulations of the component FMUs\n(rebuilt when stale) and write "
                       "Table 2, the paper's figures and the constraint and\nfeasibility "
                       "reports.", epilog=_EXAMPLES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/paper", help="output folder (default: out/paper)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: 2)")
    p.add_argument("--stop", type=float, default=None,
                   help="shorter horizon [s] (default: the scenarios' 20 s); below 18 s a "
                        "fault window is cut and no ratio to the paper is given")
    p.add_argument("--plant-model", choices=sorted(PLANT_MODELS), default="printed",
                   help="eq. 50 as printed (the paper's, default) or the corrected model")
    p.add_argument("--no-build", action="store_true", help="do not rebuild stale FMUs")
    p.add_argument("--fmus", choices=("native", "python"), default="native",
                   help="native C FMUs (default) or their pythonfmu twins")
    p.add_argument("--preset", choices=sorted(PRESETS), default="defaults",
                   help="the principled defaults (default) or the constants the paper leaves "
                        "open calibrated to Table 2 (scenarios/paper_calibrated_*.toml)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    out = Path(args.out)
    try:
        metrics = reproduce(out, jobs=args.jobs, stop=args.stop, plant_model=args.plant_model,
                            build=not args.no_build, log=log, fmus=args.fmus,
                            progress=not args.quiet, preset=args.preset)
        status = 0
    except CasesFailed as exc:
        metrics, status = exc.metrics, 1
        for problem in exc.problems:
            print(f"ftcosim: error: {problem}", file=sys.stderr)
    print(table2_report(metrics, args.stop))
    print(f"results in {out.resolve()}")
    return status
