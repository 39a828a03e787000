"""The ``ftcosim`` argument parser: the core subcommands, their help, and the plugins'."""
from __future__ import annotations

import argparse
import importlib
import textwrap
from collections.abc import Callable
from typing import Any

from ftcosim.cli.commands import cmd_check, cmd_plot, cmd_run
from ftcosim.cli.info import cmd_info
from ftcosim.master.algorithms import algorithm_names
from ftcosim.master.schema import FMU_FLAVOURS, normalise_formats

__all__ = ["PLUGIN_MODULES", "build_parser"]

PLUGIN_MODULES = ["ftcosim.paper.reproduce", "ftcosim.campaign.cli", "ftcosim.ssp.export",
                  "ftcosim.ssp.container", "ftcosim.tuning.cli"]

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


def _formats(text: str) -> tuple[str, ...]:
    try:
        return normalise_formats(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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
