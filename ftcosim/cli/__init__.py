"""Command line: ``ftcosim run | check | info | plot``.

Exit codes: 0 done, 1 the simulation failed, 2 bad input, 3 a constraint broke (``run
--strict``). Errors are one line each with no
traceback unless ``--debug``.

Adding a subcommand: write a module with ``register(subparsers)`` that adds its parser and
``set_defaults(func=handler)`` (``handler(args) -> int``), and list the module in
``PLUGIN_MODULES`` (:mod:`ftcosim.cli.parser`); a listed module that does not exist yet is
skipped. The modules: ``entry`` (main), ``parser``, ``commands`` (run, check, plot),
``info``, ``report`` (exit codes, one-line messages).
"""
from ftcosim.cli.commands import Progress, result_units
from ftcosim.cli.entry import main
from ftcosim.cli.info import info_lines
from ftcosim.cli.parser import PLUGIN_MODULES, build_parser
from ftcosim.cli.report import one_line, tidy_times

__all__ = ["main", "build_parser", "PLUGIN_MODULES", "info_lines", "result_units", "tidy_times",
           "one_line", "Progress"]
