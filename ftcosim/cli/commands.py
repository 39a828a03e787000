"""The ``run``, ``check`` and ``plot`` subcommands, and the progress bar of a run."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from ftcosim.cli.report import EXIT_OK, one_line, tidy_times
from ftcosim.master.errors import ScenarioError
from ftcosim.master.overrides import parse_sets as _parse_sets
from ftcosim.master.overrides import parse_swaps

__all__ = ["Progress", "cmd_check", "cmd_plot", "cmd_run", "result_units"]


class Progress:
    """A dependency-free progress bar on stderr, shown only on a tty after a few seconds."""

    def __init__(self, delay: float = 2.0, stream: Any = None):
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self.delay = delay
        self.shown = False

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < self.delay and not self.shown:
            return
        self.shown = True
        frac = k / n
        bar = "#" * int(30 * frac)
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        self.stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  eta {eta:5.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def _swaps(args: argparse.Namespace) -> dict[str, Path]:
    return parse_swaps(getattr(args, "fmu", None))


def _previous_input(folder: Path, stem: str) -> str | None:
    """The input file whose results ``folder/<stem>.json`` holds, if any."""
    meta = folder / f"{stem}.json"
    if not meta.is_file():
        return None
    try:
        return str(json.loads(meta.read_text(encoding="utf-8")).get("scenario_file") or "")
    except (OSError, ValueError):
        return None


def _wiring_for_run(args: argparse.Namespace) -> Any:
    from ftcosim.master.runner import check_scenario

    one_fmu = Path(args.scenario).suffix.lower() == ".fmu"
    # One FMU: a variable needs no component in front (--set q0=0.3, as fmpy's start values)
    sets = _parse_sets([s if not one_fmu or "." in s.partition("=")[0] else f"_.{s}"
                        for s in args.set])
    if one_fmu:
        sets = {k.removeprefix("_."): v for k, v in sets.items()}
    if args.input is None:
        return check_scenario(args.scenario, stop=args.stop, step=args.step,
                              algorithm=args.algorithm, sets=sets, fmus=args.fmus,
                              swap=_swaps(args))
    if not one_fmu:
        raise ScenarioError(f"{Path(args.scenario).name}: --input applies to a run of one "
                            "FMU (ftcosim run X.fmu); a scenario names its inputs in [signals]")
    if args.fmus not in (None, "native") or args.fmu:
        raise ScenarioError("--fmus and --fmu apply to scenarios; give the FMU file itself")
    from ftcosim.master.fmu_scenario import fmu_scenario
    from ftcosim.master.runner import log
    from ftcosim.master.validate import check

    wiring = check(fmu_scenario(args.scenario, stop=args.stop, step=args.step,
                                algorithm=args.algorithm, sets=sets, inputs=args.input))
    for warning in wiring.warnings:
        log.warning("%s", warning)
    return wiring


def _start_values(wiring: Any) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """(the scenario's settings, the FMUs' start values) by component and variable."""
    settings = {comp: {var.name: value for var, value in values}
                for comp, values in wiring.settings.items()}
    starts = {comp: {v.name: v.start for v in md.modelVariables if v.start is not None}
              for comp, md in wiring.models.items()}
    return settings, starts


def _constraint_summary(result: Any, wiring: Any, tally: Any) -> list[str]:
    from ftcosim.results.constraints import broken_constraints, torque_limits

    try:
        data = result.data
    except (OSError, ValueError) as exc:  # the files went away: say so, judge the warnings
        print(f"ftcosim: warning: no constraint check: {exc}", file=sys.stderr)
        data = None
    from ftcosim.master.variables import unit_of

    units = {f"{comp}.{v.name}": unit_of(md, v.name) or "-"
             for comp, md in wiring.models.items() for v in md.modelVariables}
    return broken_constraints(data, torque_limits(*_start_values(wiring)), tally, units)


def cmd_run(args: argparse.Namespace) -> int:
    from ftcosim.master.runner import run_wiring
    from ftcosim.results.constraints import EXIT_STRICT, WarningTally

    # Counted from the check on: repeats of an FMU warning are held back and summed up.
    tally = WarningTally()
    handlers = tally.attach()
    try:
        wiring = _wiring_for_run(args)
        if args.isolate:
            from ftcosim.master.runner import isolate_components

            isolate_components(wiring, args.isolate)
        scenario = wiring.scenario
        folder, stem = Path(args.out), scenario.path.stem
        before = _previous_input(folder, stem)
        if before and before != str(scenario.path):
            # Results are named by the input's stem: out/paper.csv of scenarios/paper.toml
            # and of out/paper.ssp are the same file. Say so rather than replace it silently.
            print(f"ftcosim: warning: {folder / stem}.csv held the results of {before}; "
                  f"replacing them with those of {scenario.path} (give --out to keep both)",
                  file=sys.stderr)
        progress = Progress()
        try:
            # keep_data=False: the rows go to the files; the constraint check reads them back.
            result = run_wiring(wiring, out=folder, progress=progress, keep_data=False,
                                result_format=args.format, real_time=args.real_time)
        finally:
            progress.close()
    finally:
        tally.detach(handlers)
    meta = result.meta
    files = ", ".join(str(p) for p in result.paths.values())
    print(f"{Path(args.scenario).name}: completed {meta['steps']} steps to "
          f"t = {meta['stop_time_reached']:.6g} s in {meta['wall_time_s']:.2f} s"
          + (f"; results in {files}" if files else ""))
    if "real_time" in meta:
        rt = meta["real_time"]
        print(f"real time x{rt['factor']:g}: {rt['missed_deadlines']} of {rt['points']} "
              f"points late (max {1e3 * rt['max_lateness_s']:.3g} ms, p99 "
              f"{1e3 * rt['p99_lateness_s']:.3g} ms)")
    broken = _constraint_summary(result, wiring, tally)
    strict = args.strict or scenario.experiment.strict
    if broken:
        print(f"ftcosim: warning: constraint summary: {len(broken)} "
              f"{'entry' if len(broken) == 1 else 'entries'}"
              + (" (--strict: exit 3)" if strict else " (--strict makes this exit 3)"),
              file=sys.stderr)
        for line in broken:
            # each entry on a line of its own, prefixed as every line of ours on stderr
            print(f"ftcosim: warning: {tidy_times(one_line(line))}", file=sys.stderr)
    return EXIT_STRICT if broken and strict else EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from ftcosim.master.runner import checked
    from ftcosim.master.system import step_order

    wiring = checked(args.scenario, fmus=args.fmus, swap=_swaps(args))
    for warning in wiring.warnings:
        print(f"ftcosim: warning: {one_line(warning)}", file=sys.stderr)
    n_in = sum(len(node) for node in [wiring.connections, wiring.signals])
    print(f"{Path(args.scenario).name}: OK: {len(wiring.models)} components, "
          f"{len(wiring.connections)} scalar connections, {len(wiring.signals)} signals, "
          f"{len(wiring.events)} events, {n_in} driven inputs; Gauss-Seidel order: "
          f"{' -> '.join(step_order(wiring))}")
    for name, spec in wiring.scenario.components.items():
        if spec.replaces is not None:
            md = wiring.models[name]
            print(f"  {name}: {spec.fmu} ({md.modelName}, {md.generationTool}) replaces "
                  f"{spec.replaces}")
    if args.plan:
        _print_plan(wiring)
    return EXIT_OK


def _print_plan(wiring: Any) -> None:
    """The step plan of one macro step (docs/architecture.md), one operation a line."""
    from ftcosim.master.algorithms import get_algorithm
    from ftcosim.master.system import build_system

    system = build_system(wiring)  # slaves made, nothing loaded or instantiated
    name = wiring.scenario.experiment.algorithm
    print(f"step plan ({name}; START = t_k, END = t_k+1):")
    for line in get_algorithm(name).plan(system).describe().splitlines():
        print(f"  {line}")


def _plot_inputs(args: argparse.Namespace) -> tuple[list[Path], list[str]]:
    """Result files (the leading arguments that name one) and the columns asked for."""
    files = [Path(args.result)]
    rest = list(args.variables)
    while rest and (Path(rest[0]).suffix.lower() in _RESULT_SUFFIXES or Path(rest[0]).is_file()):
        files.append(Path(rest.pop(0)))
    return files, rest + [v for group in args.vars for v in group]


def result_units(path: Path, names: list[str]) -> tuple[dict[str, str], str | None]:
    """Units of result columns, from the run's JSON beside ``path``: see
    :func:`ftcosim.results.plot.result_units`."""
    from ftcosim.results.plot import result_units as units

    return units(Path(path), names)


_RESULT_SUFFIXES = (".csv", ".npy", ".npz")


def cmd_plot(args: argparse.Namespace) -> int:
    from ftcosim.results.plot import load, plot_results

    files, wanted = _plot_inputs(args)
    results = [load(path) for path in files]
    png = Path(args.png) if args.png else files[0].with_suffix(".png")
    for line in plot_results(results, wanted or None, png, diff=args.diff):
        print(f"ftcosim: warning: {line}", file=sys.stderr)
    print(f"wrote {png}")
    return EXIT_OK
