#!/usr/bin/env python3
"""Build every component FMU into fmus/ (or --dest); fails on any validator problem."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ftcosim.fmubuild.build import COMPONENTS, BuildError, build_all  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, epilog="example: python build_fmus.py "
                                     "--only Plant Controller --dest /tmp/fmus; "
                                     "python build_fmus.py --fmi 3")
    parser.add_argument("--dest", type=Path,
                        help="output folder (default: fmus/, or fmus/fmi3/ with --fmi 3)")
    parser.add_argument("--fmi", choices=["2", "3"], default="2",
                        help="FMI version: 2 (pythonfmu, default) or 3 (pythonfmu3, same "
                             "model code)")
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME",
                        help=f"build only these ({', '.join(COMPONENTS)})")
    parser.add_argument("--stale", action="store_true",
                        help="skip FMUs already built from the current sources")
    args = parser.parse_args(argv)
    fmus = Path(__file__).resolve().parent / "fmus"
    if args.fmi == "3":
        from ftcosim.fmubuild.build3 import build3_all as build

        dest = args.dest or fmus / "fmi3"
    else:
        build, dest = build_all, args.dest or fmus
    try:
        for path in build(dest, args.only, only_stale=args.stale):
            print(f"built {path} (0 validator problems)")
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
