#!/usr/bin/env python3
"""Build every component FMU into fmus/ (or --dest); fails on any validator problem."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ftcosim.build import COMPONENTS, BuildError, build_all  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, epilog="example: python build_fmus.py "
                                     "--only Plant Controller --dest /tmp/fmus")
    parser.add_argument("--dest", type=Path, default=Path(__file__).resolve().parent / "fmus")
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME",
                        help=f"build only these ({', '.join(COMPONENTS)})")
    parser.add_argument("--stale", action="store_true",
                        help="skip FMUs already built from the current sources")
    args = parser.parse_args(argv)
    try:
        for path in build_all(args.dest, args.only, only_stale=args.stale):
            print(f"built {path} (0 validator problems)")
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
