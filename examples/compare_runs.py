"""Compare two result CSVs of ``ftcosim run`` column by column (the swap example).

    .venv/bin/python examples/compare_runs.py out/swap/default/paper.csv out/swap/cplant/paper.csv

Prints which FMU each run used for each component that differs (from the JSON beside
each CSV), for every column both files share the largest absolute difference over the
run, and Table 2's quantity (max |e1_i| over the fault windows of eq. 52) of each file when
it recorded controller.e1. Exit code 0 when every difference is at most --tol (default
1e-6), else 1.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ftcosim.master import read_csv
from ftcosim.paper.analysis import FAULT_WINDOWS, window_max


def differences(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Largest |a - b| per shared column (NaN when the time grids differ)."""
    if a.shape != b.shape or not np.array_equal(a["time"], b["time"]):
        raise ValueError("the two runs have different time grids; rerun with the same "
                         "--stop/--step and [record] settings")
    names = [n for n in a.dtype.names if n != "time" and n in b.dtype.names]
    return {n: float(np.max(np.abs(a[n] - b[n]))) for n in names}


def table2(data: np.ndarray) -> tuple[float, float] | None:
    """max |e1_i| over both fault windows, or None without controller.e1."""
    names = data.dtype.names
    if "controller.e1[1]" not in names:
        return None
    t = data["time"]
    return tuple(max(window_max(t, data[f"controller.e1[{i}]"], a, b)
                     for a, b in FAULT_WINDOWS) for i in (1, 2))


def fmus_used(csv: Path) -> dict[str, str]:
    """component -> "file (model name, generation tool)" from the run's JSON, if present."""
    meta = csv.with_suffix(".json")
    if not meta.is_file():
        return {}
    fmus = json.loads(meta.read_text(encoding="utf-8")).get("fmus", {})
    return {comp: f"{Path(f['path']).name} ({f['modelName']}, {f['generationTool']})"
            for comp, f in fmus.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("reference", type=Path, help="result CSV of the default run")
    p.add_argument("other", type=Path, help="result CSV of the run with the swapped FMU")
    p.add_argument("--tol", type=float, default=1e-6, help="largest accepted difference")
    args = p.parse_args(argv)
    a, b = read_csv(args.reference), read_csv(args.other)
    used_a, used_b = fmus_used(args.reference), fmus_used(args.other)
    for comp in sorted(set(used_a) | set(used_b)):
        if used_a.get(comp) != used_b.get(comp):
            print(f"{comp}: {used_a.get(comp, '?')} -> {used_b.get(comp, '?')}")
    diffs = differences(a, b)
    width = max(len(n) for n in diffs)
    for name, d in diffs.items():
        print(f"{name:<{width}}  max |difference| = {d:.3e}")
    for label, data in (("reference", a), ("other", b)):
        e = table2(data)
        if e is not None:
            print(f"Table 2, {label}: e11 = {e[0]:.6f} rad, e12 = {e[1]:.6f} rad")
    worst = max(diffs.values(), default=0.0)
    print(f"largest difference {worst:.3e} ({'within' if worst <= args.tol else 'ABOVE'} "
          f"--tol {args.tol:g})")
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
