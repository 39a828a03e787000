"""The ``ftcosim`` console command: Ctrl-C and SIGTERM handled from its first instruction.

Importing the command line takes ~0.2 s (numpy, fmpy); a signal in that window would
otherwise print a KeyboardInterrupt traceback or, for SIGTERM, end the process silently.
"""
from __future__ import annotations

import signal
import sys

EXIT_INTERRUPTED = 130


def main() -> int:
    # SIGTERM like Ctrl-C: a KeyboardInterrupt, which every stage below handles (a run
    # defers both to its next step boundary: ftcosim.master.interrupts).
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        from ftcosim.cli import main as cli_main
    except KeyboardInterrupt:
        print("ftcosim: interrupted before the first step (while starting); nothing was run",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    code = cli_main()
    # A process that loaded a pythonfmu FMU can abort in the C runtime's exit handlers
    # (a pythonfmu 0.7.0 bug): end it without them, keeping the exit code.
    from ftcosim.master.process_exit import exit_code

    return exit_code(code)


if __name__ == "__main__":
    sys.exit(main())
