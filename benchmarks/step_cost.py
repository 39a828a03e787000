#!/usr/bin/env python3
"""Cost of one doStep (h = 1 ms) and of one batched getReal / setReal per FMU, through fmpy.

Each FMU is built from the current sources into a temporary directory, instantiated with
its defaults, given nonzero constant inputs, warmed up, then timed call by call with
``time.perf_counter_ns``; the median is reported (robust to the scheduler's outliers).
The budgets are a report, not a test: the script exits 0 whatever it measures.

Examples::

    python benchmarks/step_cost.py                      # every available FMU
    python benchmarks/step_cost.py --only Plant --steps 5000
    python benchmarks/step_cost.py --profile Plant      # cProfile of the Plant's doStep
"""
from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR, build_one  # noqa: E402

H = 1e-3
#: Budget of one doStep in microseconds (a 20 s scenario at 1 ms is 20000 steps per FMU).
BUDGET_US = {"Controller": 150.0, "Plant": 40.0, "Actuator": 15.0, "Reference": 15.0}


@dataclass
class Cost:
    name: str
    step_us: float
    step_p90_us: float
    get_us: float
    set_us: float
    n_out: int
    n_in: int


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import fmpy
    import numpy
    import pythonfmu

    return (f"{cpu}, nproc {os.cpu_count()}, {platform.system()} {platform.machine()}, "
            f"Python {platform.python_version()}, fmpy {fmpy.__version__}, "
            f"pythonfmu {pythonfmu.__version__}, numpy {numpy.__version__}")


def open_fmu(path: Path):
    from fmpy import extract, instantiate_fmu, read_model_description

    md = read_model_description(str(path))
    unzipdir = extract(str(path))
    fmu = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return md, fmu


def median_ns(samples: list[int]) -> float:
    return statistics.median(samples) / 1000.0


def measure(name: str, path: Path, steps: int, warmup: int) -> Cost:
    md, fmu = open_fmu(path)
    ins = [v.valueReference for v in md.modelVariables
           if v.causality == "input" and v.type == "Real"]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    values = [0.5 + 0.25 * i for i in range(len(ins))]
    if ins:
        fmu.setReal(ins, values)
    clock = time.perf_counter_ns
    for k in range(warmup):
        fmu.doStep(k * H, H)
    step: list[int] = []
    for k in range(warmup, warmup + steps):
        t0 = clock()
        fmu.doStep(k * H, H)
        step.append(clock() - t0)
    get: list[int] = []
    put: list[int] = []
    for _ in range(steps):
        t0 = clock()
        fmu.getReal(outs)
        get.append(clock() - t0)
        if ins:
            t0 = clock()
            fmu.setReal(ins, values)
            put.append(clock() - t0)
    fmu.terminate()
    fmu.freeInstance()
    p90 = statistics.quantiles(step, n=10)[-1] / 1000.0
    return Cost(name, median_ns(step), p90, median_ns(get), median_ns(put) if put else 0.0,
                len(outs), len(ins))


def profile(name: str, path: Path, steps: int) -> str:
    """cProfile of ``steps`` doSteps (pythonfmu runs the slave in this interpreter)."""
    md, fmu = open_fmu(path)
    for k in range(100):
        fmu.doStep(k * H, H)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(100, 100 + steps):
        fmu.doStep(k * H, H)
    prof.disable()
    fmu.terminate()
    fmu.freeInstance()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    return buf.getvalue()


def table(costs: list[Cost]) -> str:
    lines = ["| FMU | doStep median [us] | doStep p90 [us] | budget [us] | within | "
             "getReal (n) [us] | setReal (n) [us] |",
             "|---|---:|---:|---:|:---:|---:|---:|"]
    for c in costs:
        budget = BUDGET_US.get(c.name, float("nan"))
        ok = "yes" if c.step_us <= budget else "**no**"
        put = f"{c.set_us:.1f} ({c.n_in})" if c.n_in else "- (0)"
        lines.append(f"| {c.name} | {c.step_us:.1f} | {c.step_p90_us:.1f} | {budget:.0f} | "
                     f"{ok} | {c.get_us:.1f} ({c.n_out}) | {put} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="example: python benchmarks/step_cost.py "
                                     "--only Plant Actuator --steps 5000")
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--profile", choices=sorted(COMPONENTS), metavar="NAME",
                        help="print a cProfile of NAME's doStep instead of the table")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("step_cost.md"))
    args = parser.parse_args(argv)
    names = args.only or [n for n, c in COMPONENTS.items()
                          if (COMPONENTS_DIR / c.folder / c.script).is_file()]
    with tempfile.TemporaryDirectory() as tmp:
        if args.profile:
            print(profile(args.profile, build_one(args.profile, Path(tmp)), args.steps))
            return 0
        costs = [measure(n, build_one(n, Path(tmp)), args.steps, args.warmup) for n in names]
    text = table(costs)
    print(text)
    report = (f"# Step cost per FMU (fmpy, h = {H * 1e3:g} ms)\n\n"
              f"Measured {time.strftime('%Y-%m-%d %H:%M %Z')} by `benchmarks/step_cost.py` "
              f"({args.steps} timed steps after {args.warmup} warm-up steps; median and 90th "
              "percentile of per-call times; get/set are one batched call over every Real "
              "output / input).\n\n"
              f"Machine: {machine()}.\n\n{text}\n")
    args.out.write_text(report)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
