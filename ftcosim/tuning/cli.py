"""``ftcosim tune TUNE.toml``: the command line of tuning and calibration."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ftcosim.tuning.spec import TuningError

__all__ = ["register", "cmd_tune"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

_EXAMPLES = """examples:
  ftcosim tune tuning/ffdsc_gains.toml
  ftcosim tune tuning/table2_calibration.toml --workers 2
  ftcosim tune tuning/ffdsc_gains.toml --scheduler tcp://10.0.0.5:8786

A rerun with the same --out resumes: the optimiser (fixed seed) replays the evaluations
stored in OUT/results.csv without simulating them and goes on from where the last call
stopped; a finished tuning is not rerun. Progress with ETA goes to stderr.
writes OUT/results.csv (campaign table format, one row per run), evaluations.csv,
state.json, best.toml (the best point, extending the base scenario), report.md,
convergence.png, sensitivity.png.
exit codes: 0 done, 1 every evaluation failed, 2 bad tuning file or folder (also an
infeasible start point), 130 interrupted (evaluated runs kept; rerun to resume).
"""


def cmd_tune(args: argparse.Namespace) -> int:
    # scipy's optimisers load here, not when the command line is built (tests/
    # test_startup_imports.py: commands that only simulate import no scipy)
    from ftcosim.tuning.evaluate import AllFailed
    from ftcosim.tuning.tune import RESULTS, run_tuning

    out = Path(args.out) if args.out else None
    try:
        summary = run_tuning(args.tuning, out=out, workers=args.workers,
                             scheduler=args.scheduler, progress=not args.quiet)
    except AllFailed as exc:
        for problem in exc.problems:
            print(f"ftcosim: error: {problem}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        where = out / RESULTS if out else "the output folder's results.csv"
        print(f"ftcosim: interrupted; every finished run is in {where}; rerun the same "
              "command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except TuningError:
        raise  # the command line prints each problem on its line, exit 2
    print(summary.line(Path(args.tuning).name))
    return EXIT_OK


def register(sub: Any) -> None:
    """Add ``tune`` to the ``ftcosim`` subcommands (found via cli.PLUGIN_MODULES)."""
    p = sub.add_parser("tune", help="tune parameters over co-simulations of a set of cases",
                       description="Minimise an objective over campaign metrics (worst case "
                       "over a fault set, or the\nrelative error to reference values) with "
                       "scipy's differential evolution and a\nNelder-Mead/Powell polish, "
                       "every run on the campaign executors.",
                       epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("tuning", help="tuning TOML file (see docs/tuning.md)")
    p.add_argument("--out", help="output folder (default: the file's 'out', else "
                   "out/tuning/<name>)")
    p.add_argument("--workers", type=int, help="local worker processes (default: number of "
                   "CPUs; 0 = in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. "
                   "tcp://host:8786 (needs ftcosim[cluster])")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_tune)
