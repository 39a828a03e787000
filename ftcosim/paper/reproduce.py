"""``ftcosim reproduce``: the paper's Table 2 and figures from the component FMUs.

Builds missing or stale FMUs, runs the five cases of Table 2 as co-simulations in
parallel processes, and writes the table, the figures and the constraint and
feasibility reports into one folder.
"""
from __future__ import annotations

import argparse
import multiprocessing
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.fmubuild.build import COMPONENTS_DIR
from ftcosim.fmubuild.flavours import FLAVOURS, build_flavour
from ftcosim.master import read_csv
from ftcosim.paper.analysis import CASES, CaseMetrics, case_metrics, table2_csv, table2_markdown
from ftcosim.paper.feasibility import feasibility_markdown
from ftcosim.paper.figures import GROUPS, paper_figures, thin

__all__ = ["SCENARIOS_DIR", "FMU_DIR", "PLANT_MODELS", "reproduce", "case_data",
           "constraints_markdown"]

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

#: Result columns the analysis reads, by instance name in the paper scenarios.
COLUMNS = {
    "q1": "plant.q[1]", "q2": "plant.q[2]",
    "yd1": "reference.yd[1]", "yd2": "reference.yd[2]",
    "e11": "controller.e1[1]", "e12": "controller.e1[2]",
    "b11": "controller.b1[1]", "b12": "controller.b1[2]",
    "tau_sd1": "actuator.tau_sd[1]", "tau_sd2": "actuator.tau_sd[2]",
    "v1": "controller.v[1]", "v2": "controller.v[2]",
    "norm_W": "controller.norm_W", "norm_Wtau": "controller.norm_Wtau",
}
U_M = (13.0, 10.0)


@dataclass(frozen=True)
class CaseRun:
    """What one worker process reports back."""

    mode: str
    stem: str
    status: str
    wall_s: float
    csv: str
    error: str | None = None
    data: dict[str, np.ndarray] | None = None  # the analysis signals (no CSV read-back)


def _signals(data: np.ndarray) -> dict[str, np.ndarray]:
    names = set(data.dtype.names)
    out = {"t": data["time"].copy()}
    for key, col in COLUMNS.items():
        if col not in names:
            raise KeyError(f"column '{col}' missing (needed for {key})")
        out[key] = data[col].copy()
    return out


def _run_case(stem: str, mode: str, runs_dir: str, stop: float | None,
              sets: Mapping[str, Any], fmus: str = "native") -> CaseRun:
    # Runs in a worker process: import the master there.
    from ftcosim.master import SimulationError, run

    t0 = time.perf_counter()
    try:
        result = run(SCENARIOS_DIR / f"{stem}.toml", out=runs_dir, stop=stop, sets=dict(sets),
                     fmus=fmus)
        return CaseRun(mode, stem, result.status, time.perf_counter() - t0,
                       str(result.csv_path), data=_signals(result.data))
    except SimulationError as exc:
        partial = getattr(exc, "result", None)
        csv = partial.csv_path if partial is not None else None
        data = _signals(partial.data) if partial is not None and len(partial.data) else None
        return CaseRun(mode, stem, "failed", time.perf_counter() - t0, str(csv or ""),
                       str(exc), data)


def case_data(csv_path: str | Path) -> dict[str, np.ndarray]:
    """The analysis signals of one run, read back from its CSV."""
    try:
        return _signals(read_csv(csv_path))
    except KeyError as exc:
        raise KeyError(f"{csv_path}: {exc.args[0]}") from None


def constraints_markdown(metrics: Mapping[str, CaseMetrics], plant_model: str) -> str:
    """max |e1_i| / b1_i (output constraint) and max |tau_SD_i| / u_M_i (input) per case."""
    lines = [
        "# Constraint checks",
        "",
        f"Plant model: {plant_model}. The output constraint of the barrier Lyapunov function",
        "holds when max |e1_i| / b1_i stays below 1 over the whole run; the smooth saturation",
        "of eq. 11 keeps max |tau_SD_i| / u_M_i below 1 by construction (a value near 1 means",
        "the actuator is saturated).",
        "",
        "| case | max abs(e11)/b11 | max abs(e12)/b12 | output constraint | "
        "max abs(tau_SD1)/u_M1 | max abs(tau_SD2)/u_M2 |",
        "|---|---|---|---|---|---|",
    ]
    for _stem, mode, label in CASES:
        if mode not in metrics:
            continue
        m = metrics[mode]
        ok = "holds" if max(m.barrier_ratio) < 1.0 else "VIOLATED"
        lines.append(f"| {label} | {m.barrier_ratio[0]:.3f} | {m.barrier_ratio[1]:.3f} | {ok} | "
                     f"{m.saturation_ratio[0]:.3f} | {m.saturation_ratio[1]:.3f} |")
    return "\n".join(lines) + "\n"


def reproduce(out: str | Path, jobs: int = 2, stop: float | None = None,
              plant_model: str = "printed", build: bool = True,
              log: Any = print, fmus: str = "native") -> dict[str, CaseMetrics]:
    """Run the five cases and write every report into ``out``; return the metrics.

    ``fmus = "python"`` runs the pythonfmu twins (``fmus/python/``) instead of the native
    FMUs (same equations; about 7x slower).
    """
    if plant_model not in PLANT_MODELS:
        raise ValueError(f"plant model {plant_model!r} must be one of {', '.join(PLANT_MODELS)}")
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if build:
        flavour = next(f for f in FLAVOURS if f.kind == fmus and f.fmi == 2)
        for path in build_flavour(flavour, FMU_DIR, only_stale=True):
            log(f"built {path}")
    sets = PLANT_MODELS[plant_model]
    t0 = time.perf_counter()
    # Spawned, not forked: the parent may hold FMU libraries and their threads.
    with ProcessPoolExecutor(max_workers=max(1, jobs),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_run_case, stem, mode, str(runs_dir), stop, sets, fmus): stem
                   for stem, mode, _label in CASES}
        # Five runs on two processes leave one idle at the end: the report fills it.
        feasible = pool.submit(feasibility_markdown, U_M)
        done = {}
        for f in as_completed(futures):
            r = done[futures[f]] = f.result()
            log(f"{r.stem}: {r.status} in {r.wall_s:.1f} s")
        runs = [done[stem] for stem, _m, _l in CASES]
        wall = time.perf_counter() - t0
        cases = {r.mode: r.data for r in runs if r.data is not None}
        # Drawing dominates what is left: the three figure groups go to the pool too.
        shown = {mode: thin(data) for mode, data in cases.items()}
        figures = [pool.submit(paper_figures, shown, out, (group,)) for group in GROUPS]
        metrics = {}
        for r in runs:
            if r.error:
                log(f"{r.stem}: FAILED: {r.error}")
            if r.data is not None:
                d = r.data
                metrics[r.mode] = case_metrics(
                    r.mode, d["t"], (d["e11"], d["e12"]), (d["b11"], d["b12"]),
                    (d["tau_sd1"], d["tau_sd2"]), U_M)
        horizon = f"t in [0, {stop:g}] s" if stop is not None else "t in [0, 20] s"
        header = (f"# Table 2: max |e1| during the actuator faults\n\nPlant model: "
                  f"{plant_model}; {horizon}; co-simulation of the component FMUs "
                  f"({fmus}), h = 1 ms.\n"
                  "Run status: " + ", ".join(f"{r.stem} {r.status} ({r.wall_s:.1f} s)"
                                             for r in runs)
                  + f"; wall time of the five runs: {wall:.1f} s.\n\n")
        (out / "table2.md").write_text(header + table2_markdown(metrics))
        (out / "table2.csv").write_text(table2_csv(metrics))
        (out / "constraints.md").write_text(constraints_markdown(metrics, plant_model))
        (out / "feasibility.md").write_text(feasible.result())
        for f in figures:
            f.result()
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
  ftcosim reproduce --out out/corrected --plant-model corrected
  ftcosim reproduce --out out/python --fmus python      # the pythonfmu twins
  ftcosim reproduce --out out/quick --stop 6 --jobs 2
"""


def register(sub: Any) -> None:
    """Add ``reproduce`` to the ``ftcosim`` subcommands (found via cli.PLUGIN_MODULES)."""
    p = sub.add_parser("reproduce", help="run the five Table 2 cases, write table, figures, "
                       "constraint and feasibility reports", epilog=_EXAMPLES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/paper", help="output folder (default: out/paper)")
    p.add_argument("--jobs", type=int, default=2, help="parallel processes (default: 2)")
    p.add_argument("--stop", type=float, default=None,
                   help="shorter horizon [s] (default: the scenarios' 20 s)")
    p.add_argument("--plant-model", choices=sorted(PLANT_MODELS), default="printed",
                   help="eq. 50 as printed (the paper's, default) or the corrected model")
    p.add_argument("--no-build", action="store_true", help="do not rebuild stale FMUs")
    p.add_argument("--fmus", choices=("native", "python"), default="native",
                   help="native C FMUs (default) or their pythonfmu twins")
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    import sys

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    out = Path(args.out)
    try:
        metrics = reproduce(out, jobs=args.jobs, stop=args.stop, plant_model=args.plant_model,
                            build=not args.no_build, log=log, fmus=args.fmus)
        status = 0
    except CasesFailed as exc:
        metrics, status = exc.metrics, 1
        for problem in exc.problems:
            print(f"ftcosim: error: {problem}", file=sys.stderr)
    print(table2_markdown(metrics))
    print(f"results in {out.resolve()}")
    return status
