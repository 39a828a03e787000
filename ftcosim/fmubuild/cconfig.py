"""The C side of a component's interface table: ``<name>_config.h`` for its native model.

Value references are row indices of ``VARIABLES`` (as in the pythonfmu FMUs); the header
gives each one a C name (``tau[1]`` -> ``VR_tau_1``, ``fault[2].D[1]`` ->
``VR_fault_2_D_1``), the variable table the FMI front-ends check calls against, and the
instantiation token. Run ``python -m ftcosim.fmubuild.cconfig Plant DIR`` to write one.
"""
from __future__ import annotations

import argparse
import math
import re
from pathlib import Path
from types import ModuleType

from ftcosim.fmubuild.me_description import config_section

__all__ = ["c_name", "config_header"]

_TYPES = {"Real": "FTC_REAL", "Integer": "FTC_INTEGER", "Boolean": "FTC_BOOLEAN",
          "Enumeration": "FTC_ENUMERATION"}
_CAUSALITIES = {"parameter": "FTC_PARAMETER", "input": "FTC_INPUT", "output": "FTC_OUTPUT"}


def c_name(name: str) -> str:
    """C identifier of an FMI variable name: ``fault[2].D[1]`` -> ``VR_fault_2_D_1``."""
    ident = re.sub(r"[\[\].]+", "_", name).strip("_")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", ident):
        raise ValueError(f"variable {name!r} has no C identifier")
    return f"VR_{ident}"


def _c_double(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"start value {x!r} is not finite")
    text = repr(float(x))
    return text if any(c in text for c in ".en") else text + ".0"


def _start(row: dict) -> str:
    if row["causality"] == "output":
        return "0.0"
    start = row.get("start", 0)
    if isinstance(start, bool):
        return "1.0" if start else "0.0"
    return _c_double(float(start))


def config_header(itf: ModuleType, token: str) -> str:
    """The text of ``<name>_config.h`` for interface table ``itf``."""
    rows = list(itf.VARIABLES)
    ident = itf.MODEL_NAME.upper()
    names = [c_name(r["name"]) for r in rows]
    if len(set(names)) != len(names):
        raise ValueError(f"{itf.MODEL_NAME}: two variables map to one C name")
    out = [f"/* Generated from {itf.__name__} by ftcosim.fmubuild.cconfig: do not edit. */",
           f"#ifndef {ident}_CONFIG_H", f"#define {ident}_CONFIG_H", "",
           '#include "ftc_model.h"', "",
           f'#define MODEL_IDENTIFIER_STRING "{itf.MODEL_NAME}"',
           f'#define INSTANTIATION_TOKEN "{token}"',
           f"#define N_VARS {len(rows)}", "", "enum {"]
    for vr, (cname, row) in enumerate(zip(names, rows)):
        out.append(f"    {cname} = {vr}, /* {row['name']}: {row['causality']} {row['type']} */")
    out += ["};", "", "static const FtcVar MODEL_VARS[N_VARS] = {"]
    for row in rows:
        out.append(f'    {{"{row["name"]}", {_TYPES[row["type"]]}, '
                   f'{_CAUSALITIES[row["causality"]]}, {_start(row)}}},')
    out += ["};", "", "/* Model Exchange (ftcosim.fmubuild.me_description) */",
            *config_section(itf), "", f"#endif /* {ident}_CONFIG_H */", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    from ftcosim.fmubuild.build import load_interface

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("component", help="Plant, Actuator, Controller or Reference")
    parser.add_argument("dest", type=Path, help="folder to write <name>_config.h into")
    parser.add_argument("--token", default="{00000000-0000-0000-0000-000000000000}")
    args = parser.parse_args(argv)
    itf = load_interface(args.component)
    path = args.dest / f"{args.component.lower()}_config.h"
    path.write_text(config_header(itf, args.token))
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
