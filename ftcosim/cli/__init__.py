"""Command line: ``ftcosim run | check | info | plot``.

Exit codes: 0 done, 1 the simulation failed, 2 bad input, 3 a constraint broke (``run
--strict``). Errors are one line each with no
traceback unless ``--debug``.

Adding a subcommand: write a module with ``register(subparsers)`` that adds its parser and
``set_defaults(func=handler)`` (``handler(args) -> int``), and list the module in
``PLUGIN_MODULES`` below; a listed module that does not exist yet is skipped.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import re
import shutil
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ftcosim.master.algorithms import algorithm_names
from ftcosim.master.errors import ScenarioError, SimulationError
from ftcosim.master.scenario import FMU_FLAVOURS, normalise_formats, parse_swaps
from ftcosim.master.scenario import parse_sets as _parse_sets

__all__ = ["main", "build_parser", "PLUGIN_MODULES", "info_lines", "result_units", "tidy_times"]

PLUGIN_MODULES = ["ftcosim.paper.reproduce", "ftcosim.campaign.cli", "ftcosim.ssp.export",
                  "ftcosim.ssp.container", "ftcosim.tuning.cli"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

_EXAMPLES = """examples:
  ftcosim check scenarios/paper.toml
  ftcosim run scenarios/paper.toml --out out/paper
  ftcosim run scenarios/paper.toml --stop 2 --algorithm jacobi --set controller.mode=fdsc
  ftcosim run scenarios/paper.toml --out out/swap --fmu plant=out/swap/CPlant.fmu
  ftcosim info fmus/Plant.fmu
  ftcosim plot out/paper/paper.csv "plant.q[1]" "controller.e1[1]"
  ftcosim reproduce --out out/paper
  ftcosim campaign campaigns/monte_carlo.toml --workers 2
  ftcosim export-ssp scenarios/paper.toml -o out/paper.ssp && ftcosim run out/paper.ssp
"""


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


def _formats(text: str) -> tuple[str, ...]:
    try:
        return normalise_formats(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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
    from ftcosim.master.validate import unit_of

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


def _wrap(text: str, width: int) -> list[str]:
    return textwrap.wrap(text, width=max(20, width)) or [""]


def info_lines(md: Any, name: str, width: int = 100) -> list[str]:
    """``ftcosim info``'s text: no line longer than ``width`` (names longer than a column
    are kept whole, descriptions wrap under their column)."""
    from ftcosim.master.validate import feedthrough_map, unit_of

    kinds = ", ".join(k for k, e in (("CS", md.coSimulation), ("ME", md.modelExchange)) if e)
    lines = [f"{name}: {md.modelName}  FMI {md.fmiVersion} {kinds}  model identifier "
             f"{(md.coSimulation or md.modelExchange).modelIdentifier}"]
    lines += ["  " + x for x in _wrap(f"guid {md.guid}  generated by {md.generationTool}",
                                      width - 2)]
    rows = [("name", "causality", "variability", "type", "unit", "start")]
    descriptions = ["description"]
    enums: dict[str, str] = {}
    for v in md.modelVariables:
        vtype = v.type
        if v.type == "Enumeration" and v.declaredType is not None:
            items = ", ".join(f"{it.name}={it.value}" for it in v.declaredType.items)
            enums[v.declaredType.name] = f"Enumeration({items})"
            vtype = v.declaredType.name
        start = "" if v.start is None else str(v.start)
        if v.type == "Enumeration" and v.declaredType is not None and v.start is not None:
            # the item's name, as scenarios and --set write it ("ffdsc", not "1")
            start = next((it.name for it in v.declaredType.items
                          if str(it.value) == str(v.start)), start)
        rows.append((v.name, v.causality or "", v.variability or "", vtype,
                     unit_of(md, v.name) or "", start if len(start) <= 24 else start[:21] + "..."))
        descriptions.append(v.description or "")
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    indent = 2 + sum(w + 2 for w in widths)
    room = width - indent
    for r, text in zip(rows, descriptions):
        head = "  " + "  ".join(c.ljust(w) for c, w in zip(r, widths))
        if room < 24:  # too little room beside the columns: the description goes below
            lines.append(head.rstrip())
            lines += [" " * 6 + x for x in _wrap(text, width - 6)] if text else []
            continue
        parts = _wrap(text, room)
        lines.append((head + "  " + parts[0]).rstrip())
        lines += [" " * indent + x for x in parts[1:]]
    if enums:
        lines.append("  enumeration types:")
        for tname, items in enums.items():
            lines += ["    " + x for x in _wrap(f"{tname} = {items}", width - 4)]
    ft = feedthrough_map(md)
    if ft:
        lines.append("  direct feedthrough (output <- inputs):")
        for out, ins in ft.items():
            text = f"{out} <- {', '.join(sorted(ins)) if ins else '(none)'}"
            lines += ["    " + x for x in _wrap(text, width - 4)]
    return lines


def cmd_info(args: argparse.Namespace) -> int:
    from ftcosim.master.validate import read_fmu

    path = Path(args.fmu)
    try:
        md = read_fmu(path)
    except ValueError as exc:
        raise ScenarioError(f"{path.name}: {exc}") from None
    width = args.width or max(60, shutil.get_terminal_size((100, 24)).columns)
    print("\n".join(info_lines(md, path.name, width)))
    return EXIT_OK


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


def _real_time_factor(text: str) -> float:
    from ftcosim.master.realtime import check_factor

    try:
        return check_factor(float(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


_FMUS_HELP = ("native: the FMUs the scenario names (default); python: the pythonfmu twin "
              "of each, <dir>/python/<Name>.fmu ([experiment] fmus)")
_FMU_HELP = ("use this FMU file for component COMP (path relative to the working "
             "directory); the scenario's settings the new FMU lacks are dropped with one "
             "warning; repeatable")

_RUN_EXAMPLES = """example:
  ftcosim run scenarios/paper.toml --out out/paper --stop 2 --set controller.mode=fdsc

  ftcosim run scenarios/paper.toml --out out/swap --fmu plant=out/swap/CPlant.fmu
      (the paper loop with another plant FMU: examples/README.md)

  ftcosim run fmus/Plant.fmu --set q0=0.3 --input tau.csv
      (one FMU alone; its columns are named plant.q[1], ...)

  ftcosim run scenarios/paper.toml --stop 5 --real-time
      (paced to the wall clock: 5 s of simulation take 5 s)

writes OUT/<scenario>.csv and OUT/<scenario>.json; a progress bar shows on a terminal.
exit 3 with --strict when the summary at the end lists a broken constraint.
"""
_CHECK_EXAMPLES = """example:
  ftcosim check scenarios/paper.toml --fmu plant=out/swap/CPlant.fmu

prints every problem at once (exit 2), or OK with the Gauss-Seidel step order (exit 0).
"""
_INFO_EXAMPLES = """example:
  ftcosim info fmus/Controller.fmu --width 120
"""
_PLOT_EXAMPLES = """examples:
  ftcosim plot out/paper/paper.csv "plant.q[1]" "controller.e1[1]" --png /tmp/q1.png
  ftcosim plot out/paper/paper.npz e1 plant.q
  ftcosim plot out/swap/default/paper.csv out/swap/cplant/paper.csv --vars plant.q --diff

units and titles come from the run's JSON (OUT/<scenario>.json beside the result file).
"""


def _para(text: str) -> str:
    """A description for RawDescriptionHelpFormatter (which does not wrap it)."""
    return textwrap.fill(text, 88)


def _add_core(sub: Any) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("run", help="run a scenario or one FMU", description=_para(
                       "Run a scenario (TOML, or an SSP archive) and write its results; or "
                       "one FMU file alone with its default experiment, as fmpy simulate "
                       "does. Ends with a summary of broken constraints and FMU warnings."),
                       epilog=_RUN_EXAMPLES, formatter_class=fmt)
    p.add_argument("scenario", help="scenario TOML file (docs/scenarios.md), .ssp archive or "
                                    ".fmu file")
    p.add_argument("--out", default="out",
                   help="folder for <scenario>.csv and <scenario>.json (default: out)")
    p.add_argument("--stop", type=float, help="override experiment stop time [s]")
    p.add_argument("--step", type=float, help="override communication step [s]")
    p.add_argument("--algorithm", choices=algorithm_names(),
                   help="override the master algorithm")
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", default=[],
                   help="set a parameter (TOML value: 1e-3, true, \"fdsc\"); repeatable")
    p.add_argument("--fmu", action="append", metavar="COMP=FMU", default=[], help=_FMU_HELP)
    p.add_argument("--fmus", choices=FMU_FLAVOURS, help=_FMUS_HELP)
    p.add_argument("--format", type=_formats, metavar="FORMATS",
                   help="result files: csv (default), npy, npz or several, e.g. csv,npz "
                        "(overrides [record] format)")
    p.add_argument("--input", metavar="CSV",
                   help="a run of one FMU: its inputs from this CSV (first column time, the "
                        "others named by input variables), as fmpy simulate --input-file")
    p.add_argument("--real-time", nargs="?", const=1.0, type=_real_time_factor,
                   metavar="FACTOR",
                   help="pace communication points to the wall clock, FACTOR times faster "
                        "than physical time (default 1); lateness is reported in the JSON "
                        "(docs/scenarios.md, 'Real time')")
    p.add_argument("--strict", action="store_true",
                   help="exit 3 when a constraint broke or an FMU warned (see the summary "
                        "at the end of the run; [experiment] strict = true)")
    p.add_argument("--isolate", action="append", metavar="COMP|all", default=[],
                   help="run this component's FMU (or every FMU: all) in a process of its "
                        "own, so that its crash or hang ends the run with one line and the "
                        "results kept (as process = \"separate\"); repeatable")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("check", help="validate a scenario without running it",
                       description=_para("Validate a scenario against its FMUs' model "
                                         "descriptions without instantiating anything."),
                       epilog=_CHECK_EXAMPLES, formatter_class=fmt)
    p.add_argument("scenario", help="scenario TOML file (docs/scenarios.md) or .ssp archive")
    p.add_argument("--fmu", action="append", metavar="COMP=FMU", default=[], help=_FMU_HELP)
    p.add_argument("--fmus", choices=FMU_FLAVOURS, help=_FMUS_HELP)
    p.add_argument("--plan", action="store_true",
                   help="also print the step plan: the operations of one macro step in order")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("info", help="list an FMU's variables and contract",
                       description=_para("List an FMU's variables (causality, variability, "
                                         "type, unit, start, description), its enumeration "
                                         "types and its direct feedthrough, from the model "
                                         "description alone."),
                       epilog=_INFO_EXAMPLES, formatter_class=fmt)
    p.add_argument("fmu", help="FMI 2.0 or 3.0 Co-Simulation FMU file (.fmu)")
    p.add_argument("--width", type=int, help="line width (default: the terminal's, else 100)")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("plot", help="plot result files into a PNG",
                       description=_para("Plot columns of result files of ftcosim run (CSV, "
                                         ".npy, .npz), one panel each, with their units; "
                                         "several files are overlaid with a legend, and "
                                         "--diff shows the second minus the first. Fault "
                                         "windows (a recorded fault_active) are shaded."),
                       epilog=_PLOT_EXAMPLES, formatter_class=fmt)
    p.add_argument("result", help="result file written by ftcosim run (.csv, .npy, .npz)")
    p.add_argument("variables", nargs="*", metavar="RESULT_OR_VARIABLE",
                   help="more result files to overlay, then the columns to plot: full names "
                        "(plant.q[1]), vectors (plant.q) or bare names (e1); default: all")
    p.add_argument("--vars", nargs="+", action="append", default=[], metavar="VAR",
                   help="columns to plot (the same as naming them after the files)")
    p.add_argument("--diff", action="store_true",
                   help="two files: a panel of the second minus the first under each column")
    p.add_argument("--png", help="output file (default: the first RESULT with .png)")
    p.set_defaults(func=cmd_plot)


def _add_globals(p: argparse.ArgumentParser, default: Any) -> None:
    """``--log-level`` and ``--debug``, before the subcommand (``default`` set) or after it
    (``default`` SUPPRESS: an option left out there keeps the value given before)."""
    p.add_argument("--log-level", default="WARNING" if default is None else default,
                   choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                   help="level of ftcosim and FMU log messages (FMU loggers are "
                        "ftcosim.fmu.<instance>)")
    p.add_argument("--debug", action="store_true",
                   default=False if default is None else default,
                   help="show tracebacks")


def build_parser(plugins: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ftcosim", description="Co-simulation master for FMI 2.0 and 3.0 Co-Simulation FMUs.",
        epilog=_EXAMPLES + "\nexit codes: 0 done, 1 simulation failed, 2 bad input, "
               "3 a constraint broke (run --strict), 130 interrupted (Ctrl-C or SIGTERM)",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_globals(parser, None)
    from ftcosim._version import __version__

    parser.add_argument("--version", action="version", version=f"ftcosim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_core(sub)
    for name in PLUGIN_MODULES if plugins is None else plugins:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        register: Callable[[Any], None] | None = getattr(module, "register", None)
        if register is not None:
            register(sub)
    for p in set(sub.choices.values()):  # --debug and --log-level after any subcommand too
        if "--debug" not in p._option_string_actions:
            _add_globals(p, argparse.SUPPRESS)
    return parser


#: ``t = 15.312000000000001`` in FMU log lines and errors: the time t0 + k h carries the
#: rounding of k h; 12 significant digits show the grid time without it.
_LONG_TIME = re.compile(r"(\bt = )(-?\d+\.\d{12,}(?:e[-+]?\d+)?)")


def tidy_times(text: str) -> str:
    """``text`` with every ``t = <float of 13+ digits>`` shown with 12 significant digits."""
    return _LONG_TIME.sub(lambda m: f"{m[1]}{float(m[2]):.12g}", text)


def one_line(text: str) -> str:
    """``text`` on one line: a message with line breaks (an FMU's log, a schema validator's
    report) must not continue on lines that lack the ``ftcosim: error:`` prefix."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


class _TidyFormatter(logging.Formatter):
    def formatMessage(self, record: logging.LogRecord) -> str:  # noqa: N802 - logging's name
        # The message only: a traceback (exc_info, --debug) keeps its lines.
        return tidy_times(one_line(super().formatMessage(record)))


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM through ftcosim._entry
        if "--debug" in (sys.argv[1:] if argv is None else argv):
            raise
        print(f"ftcosim: {_interrupted_line(exc)}", file=sys.stderr)
        return EXIT_INTERRUPTED


def _interrupted_line(exc: KeyboardInterrupt) -> str:
    result = getattr(exc, "result", None)
    t = getattr(exc, "time", None)
    if result is None or t is None:
        return "interrupted before the first step; nothing was run"
    files = ", ".join(str(p) for p in getattr(result, "paths", {}).values())
    during = getattr(exc, "during", None)
    if during is not None:  # ended inside a call that did not return (the watchdog)
        at = f" at t = {during[2]:.9g} s" if during[2] is not None else ""
        return (f"interrupted while component '{during[0]}' was in {during[1]}{at}; results "
                f"up to t = {t:.9g} s" + (f" in {files}" if files else ""))
    state = "all steps done" if result.status == "completed" else "results up to there"
    return f"interrupted at t = {t:.9g} s; {state}" + (f" in {files}" if files else "")


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_TidyFormatter("%(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=getattr(logging, args.log_level), handlers=[handler])
    try:
        return int(args.func(args))
    except BrokenPipeError:  # ftcosim info FMU | head: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except ScenarioError as exc:
        if args.debug:
            raise
        for problem in exc.problems:
            print(f"ftcosim: error: {tidy_times(one_line(problem))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SimulationError as exc:
        if args.debug:
            raise
        print(f"ftcosim: error: {tidy_times(one_line(str(exc)))}", file=sys.stderr)
        if exc.refused_setup:  # the FMU refused the set-up: bad input, nothing was run
            return EXIT_BAD_INPUT
        files = ", ".join(str(p) for p in exc.result.paths.values()) \
            if exc.result is not None else ""
        if files and not getattr(exc, "files_named", False):
            print(f"ftcosim: partial results in {files}", file=sys.stderr)
        return EXIT_FAILED
    except (OSError, ValueError) as exc:
        if args.debug:
            raise
        print(f"ftcosim: error: {tidy_times(one_line(str(exc)))}", file=sys.stderr)
        return EXIT_BAD_INPUT
