"""``ftcosim campaign`` and ``ftcosim campaign-report``: the command line of campaigns."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ftcosim.campaign.campaign import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    _default_out,
    load_campaign,
    run_campaign,
)
from ftcosim.campaign.table import RESULTS

__all__ = ["add_campaign_parsers", "register", "cmd_campaign", "cmd_campaign_report", "main"]

# -- command line ------------------------------------------------------------------------------

_EXAMPLES = """examples:
  ftcosim campaign campaigns/fault_severity.toml --out out/fault_severity
  ftcosim campaign campaigns/monte_carlo.toml --workers 8
  ftcosim campaign campaigns/monte_carlo.toml --scheduler tcp://10.0.0.5:8786
  ftcosim campaign campaigns/fault_severity.toml --limit 3     # try the first 3 runs

A rerun with the same --out resumes: runs already in results.csv are skipped. One campaign
at a time writes a folder: a second one on it is refused at once. Progress goes to
stderr: a bar on a terminal, else a line every 5 % of the runs and every 5 s.
Afterwards, plots and worst cases: ftcosim campaign-report out/fault_severity
exit codes: 0 every run recorded and none failed (constraint violations are results, not
failures), 1 some run failed (recorded with its error), 2 bad campaign file, folder or
option (also: another campaign is writing the folder), 130 interrupted (finished runs
are kept; rerun to resume).
"""

_REPORT_EXAMPLES = """example:
  ftcosim campaign-report out/fault_severity --x D --y bias --metric e1_fault_max

writes FOLDER/distributions.png, heatmap.png, violations.png (axes with the units the
FMUs declare) and report.md (worst runs, each with the command that reproduces it).
exit codes: 0 written, 2 not a campaign folder or an unknown --x/--y/--by/--metric.
"""


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1 (the number of new runs to "
                                         "do now; leave it out for all)")
    return value


def cmd_campaign(args: argparse.Namespace) -> int:
    out: Path | None = None
    try:
        c = load_campaign(args.campaign)
        out = Path(args.out) if args.out else _default_out(c)
        summary = run_campaign(c, out=out, workers=args.workers, scheduler=args.scheduler,
                               retry_failed=args.retry_failed, limit=args.limit,
                               progress=not args.quiet)
    except KeyboardInterrupt:
        if out is None:
            print("ftcosim: interrupted while reading the campaign file; nothing was run",
                  file=sys.stderr)
        else:
            print(f"ftcosim: interrupted; the finished runs are in {out / RESULTS}; rerun "
                  "the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(summary.line(c.label))
    return EXIT_FAILED if summary.failed else EXIT_OK


def cmd_campaign_report(args: argparse.Namespace) -> int:
    from ftcosim.campaign.report import write_report

    paths = write_report(args.folder, x=args.x, y=args.y, metric=args.metric, by=args.by,
                         worst=args.worst)
    for p in paths:
        print(f"wrote {p}")
    return EXIT_OK


def add_campaign_parsers(subparsers: Any) -> None:
    """Add ``campaign`` and ``campaign-report`` to an argparse subparsers object."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = subparsers.add_parser("campaign", help="run many co-simulations from a campaign file",
                              description="Run every run of a campaign file (grid axes x "
                              "random draws over scenario\nparameters) and append one row per "
                              "finished run to OUT/results.csv.", epilog=_EXAMPLES,
                              formatter_class=fmt)
    p.add_argument("campaign", help="campaign TOML file (see docs/campaigns.md)")
    p.add_argument("--out", help="results folder (default: the file's 'out', else "
                   "out/campaigns/<name>)")
    p.add_argument("--workers", type=int, help="local worker processes (default: number of "
                   "CPUs; 0 = run in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed "
                   "scheduler, e.g. tcp://host:8786 (needs ftcosim[cluster])")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    p.add_argument("--limit", type=_at_least_one, metavar="N", help="run at most N (>= 1) "
                   "new runs; the summary says how many are left for a later call")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign)
    p = subparsers.add_parser("campaign-report", help="plots and worst cases of a campaign",
                              description="Summary plots (metric per mode, heat map over two "
                              "axes, constraint-violation\nmap) and report.md with the worst "
                              "runs and the command that reproduces each.",
                              epilog=_REPORT_EXAMPLES, formatter_class=fmt)
    p.add_argument("folder", help="results folder written by ftcosim campaign")
    p.add_argument("--x", help="axis for the heat maps' x (default: first numeric axis)")
    p.add_argument("--y", help="axis for the heat maps' y (default: second numeric axis)")
    p.add_argument("--by", help="axis that groups the distributions (default: the one "
                   "setting controller.mode, else none)")
    p.add_argument("--metric", help="metric of the heat map and the worst-case ranking "
                   "(default: the file's [report] metric, else e1_fault_max)")
    p.add_argument("--worst", type=int, default=10, help="rows in the worst-case table")
    p.set_defaults(func=cmd_campaign_report)


#: ftcosim.cli's plugin hook (``PLUGIN_MODULES``) calls ``register(subparsers)``.
register = add_campaign_parsers


def main(argv: list[str] | None = None) -> int:
    """``python -m ftcosim.campaign FILE ...``: ``ftcosim campaign FILE ...``."""
    from ftcosim.cli import main as cli_main

    argv = list(sys.argv[1:] if argv is None else argv)
    at = 1 if argv[:1] == ["--debug"] else 0  # the subcommand defaults to campaign
    if len(argv) > at and argv[at] not in ("campaign", "campaign-report", "-h", "--help"):
        argv.insert(at, "campaign")
    return cli_main(argv)
