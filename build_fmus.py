#!/usr/bin/env python3
"""Build the component FMUs (default: all 16); fails on any compiler or validator problem.

Native C FMUs (what every scenario uses): FMI 2.0 in fmus/, FMI 3.0 in fmus/fmi3/, each
with a linux64 binary (system C compiler), a win64 binary (mingw-w64 cross compiler
x86_64-w64-mingw32-gcc) and an aarch64 Linux binary (aarch64-linux-gnu-gcc); a cross
compiler that is missing: no binary of its platform and one warning, unless --platform
names it, which is then an error. pythonfmu FMUs of the same components (the Python
models inside): FMI 2.0 in fmus/python/, FMI 3.0 in fmus/python/fmi3/.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ftcosim.fmubuild.build import COMPONENTS, BuildError  # noqa: E402
from ftcosim.fmubuild.flavours import FLAVOURS, build_flavour  # noqa: E402
from ftcosim.fmubuild.native import (  # noqa: E402
    TARGETS,
    build_native_all,
    no_cross_message,
    resolve_platforms,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  python build_fmus.py\n"
               "  python build_fmus.py --flavour native --fmi 2 --only Plant Controller\n"
               "  python build_fmus.py --flavour native --platform win64   # win64 required\n"
               "  python build_fmus.py --stale --dest /tmp/fmus")
    parser.add_argument("--dest", type=Path,
                        help="root folder (default: fmus/); the layout below it is the same")
    parser.add_argument("--flavour", choices=["native", "python", "all"], default="all",
                        help="native C FMUs, pythonfmu FMUs, or both (default)")
    parser.add_argument("--fmi", choices=["2", "3", "all"], default="all",
                        help="FMI version (default: both)")
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME",
                        help=f"build only these ({', '.join(COMPONENTS)})")
    parser.add_argument("--platform", nargs="+", choices=list(TARGETS), metavar="NAME",
                        help="binaries of the native FMUs (linux64, win64, aarch64); linux64 "
                             "is always built, a platform named here without its "
                             "compiler is an error (default: linux64, and win64 / aarch64 "
                             "when x86_64-w64-mingw32-gcc / aarch64-linux-gnu-gcc is "
                             "installed, else one warning)")
    parser.add_argument("--stale", action="store_true",
                        help="skip FMUs already built from the current sources "
                             "(and with every binary asked for)")
    args = parser.parse_args(argv)
    root = args.dest or Path(__file__).resolve().parent / "fmus"
    flavours = [f for f in FLAVOURS
                if args.flavour in ("all", f.kind) and args.fmi in ("all", str(f.fmi))]
    try:
        platforms: tuple[str, ...] = ()
        if any(f.kind == "native" for f in flavours):
            platforms = resolve_platforms(args.platform, warn=False)
            if args.platform is None and no_cross_message():
                print(f"build_fmus.py: warning: {no_cross_message()}", file=sys.stderr)
        for flavour in flavours:
            if flavour.kind == "native":
                paths = build_native_all(flavour.dest(root), args.only, fmi=flavour.fmi,
                                         only_stale=args.stale, platforms=platforms)
                what = f" [{', '.join(platforms)}]"
            else:
                paths = build_flavour(flavour, root, args.only, only_stale=args.stale)
                what = ""
            for path in paths:
                print(f"built {path}{what} (0 validator problems)")
    except BuildError as exc:
        print(f"build_fmus.py: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
