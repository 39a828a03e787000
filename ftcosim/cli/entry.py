"""``ftcosim``'s main: the parsed command run, its errors one line each, its exit code."""
from __future__ import annotations

import logging
import os
import sys

from ftcosim.cli.parser import build_parser
from ftcosim.cli.report import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    _TidyFormatter,
    one_line,
    tidy_times,
)
from ftcosim.master.errors import ScenarioError, SimulationError

__all__ = ["main"]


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
