"""Stored reference results of the paper scenarios (FMI cross-check style).

For each scenario ``S`` of :data:`SCENARIOS`, ``scenarios/references/S_ref.opt`` holds the
experiment (StartTime, StopTime, StepSize) and ``S_ref.csv`` a recorded subset of the
co-simulation result on a short horizon that covers the first fault (t in [0, 6] s).
A test reruns each scenario and compares with :func:`compare`, so a change that moves
the results is seen. Regenerate (after an intended change) with
``python -m ftcosim.paper.references``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ftcosim.fmubuild.crosscheck import read_opt
from ftcosim.paper.reproduce import SCENARIOS_DIR

__all__ = ["SCENARIOS", "REF_DIR", "STOP", "COLUMNS", "write", "compare", "load"]

SCENARIOS = ("paper_ffdsc", "paper_fdsc", "paper_uncompensated", "paper_mb", "paper_pd",
             "fault_free")
REF_DIR = SCENARIOS_DIR / "references"
STOP, STEP, EVERY = 6.0, 1e-3, 10
COLUMNS = ("plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]", "controller.v[1]",
           "controller.v[2]", "controller.e1[1]", "controller.e1[2]",
           "actuator.tau_sd[1]", "actuator.tau_sd[2]")
#: Band of :func:`compare`: |y - y_ref| <= ATOL * scale + RTOL * |y_ref|, scale = max |y_ref|.
#: Same code on the same machine gives identical numbers; the band leaves room for another
#: libm or BLAS, not for a change of the models or the algorithm. The references come from
#: the native FMUs (the default). F-DSC and MB amplify round-off (after about 4 s and 3.3 s:
#: tests/test_native_loop.py), so their rows hold only for the same compiled models and libm.
RTOL, ATOL = 1e-6, 1e-7


def _sampled(data: np.ndarray) -> np.ndarray:
    """Every EVERY-th row of the full-rate result, restricted to COLUMNS."""
    rows = data[::EVERY]
    return np.column_stack([rows["time"], *(rows[c] for c in COLUMNS)])


def write(stem: str) -> Path:
    """Run scenario ``stem`` on [0, STOP] and store its reference files."""
    from ftcosim.master import run

    result = run(SCENARIOS_DIR / f"{stem}.toml", stop=STOP, step=STEP)
    REF_DIR.mkdir(parents=True, exist_ok=True)
    (REF_DIR / f"{stem}_ref.opt").write_text(
        f"StartTime, 0.0\nStopTime, {STOP!r}\nStepSize, {STEP!r}\nRelTol, {RTOL!r}\n")
    path = REF_DIR / f"{stem}_ref.csv"
    header = ",".join(f'"{c}"' for c in ("time", *COLUMNS))
    np.savetxt(path, _sampled(result.data), delimiter=",", header=header, comments="",
               fmt="%.17g")
    return path


def load(stem: str) -> tuple[dict[str, float], np.ndarray]:
    """The stored experiment and reference rows of ``stem``."""
    opt = read_opt(REF_DIR / f"{stem}_ref.opt")
    ref = np.loadtxt(REF_DIR / f"{stem}_ref.csv", delimiter=",", skiprows=1)
    return opt, ref


def compare(stem: str, data: np.ndarray) -> list[str]:
    """Every column of ``data`` (a full-rate result) outside the band of the reference."""
    _opt, ref = load(stem)
    got = _sampled(data)
    if got.shape != ref.shape:
        return [f"{stem}: result has shape {got.shape}, reference {ref.shape}"]
    problems = []
    if np.max(np.abs(got[:, 0] - ref[:, 0])) > 1e-12:
        problems.append(f"{stem}: time grids differ")
    for j, col in enumerate(COLUMNS, start=1):
        scale = max(float(np.max(np.abs(ref[:, j]))), 1e-12)
        err = np.abs(got[:, j] - ref[:, j])
        bound = ATOL * scale + RTOL * np.abs(ref[:, j])
        if np.any(err > bound):
            k = int(np.argmax(err - bound))
            problems.append(f"{stem}: {col} leaves the band at t = {got[k, 0]:.3f} s "
                            f"(|diff| = {err[k]:.3g}, band {bound[k]:.3g})")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    args = parser.parse_args(argv)
    for stem in args.only:
        print(f"wrote {write(stem)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
