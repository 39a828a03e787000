#!/usr/bin/env python3
"""Cost of one doStep (h = 1 ms) and of one batched getReal / setReal per FMU, through fmpy.

Each FMU is built from the current sources into a temporary directory, in both flavours
(native C and its pythonfmu twin, FMI 2.0), instantiated with its defaults, given nonzero
constant inputs, warmed up, then timed call by call with ``time.perf_counter_ns``; the
median is reported (robust to the scheduler's outliers) and the python / native ratio is
taken within the one run. ``--callgrind`` adds the instructions per native doStep counted
by ``valgrind --tool=callgrind`` (stable on a loaded machine). The budgets are a report,
not a test: the script exits 0 whatever it measures.

Examples::

    python benchmarks/step_cost.py                      # every FMU, both flavours
    python benchmarks/step_cost.py --only Plant --steps 5000 --callgrind
    python benchmarks/step_cost.py --profile Plant      # cProfile of the pythonfmu doStep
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
from ftcosim.fmubuild.native import build_native, fmi_headers  # noqa: E402

H = 1e-3
FLAVOURS = ("native", "python")
#: Budget of one doStep in microseconds (a 20 s scenario at 1 ms is 20000 steps per FMU):
#: the native goals of the native-FMU issue, and the older pythonfmu budgets.
BUDGET_US = {"native": {"Controller": 8.0, "Plant": 3.0, "Actuator": 1.5, "Reference": 1.0},
             "python": {"Controller": 150.0, "Plant": 40.0, "Actuator": 15.0,
                        "Reference": 15.0}}


def build(name: str, flavour: str, dest: Path) -> Path:
    """``name`` built in ``flavour`` into ``dest/<flavour>/``."""
    dest = Path(dest) / flavour
    return build_native(name, dest) if flavour == "native" else build_one(name, dest)


@dataclass
class Cost:
    name: str
    flavour: str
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


def measure(name: str, path: Path, steps: int, warmup: int, flavour: str = "python") -> Cost:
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
    return Cost(name, flavour, median_ns(step), p90, median_ns(get),
                median_ns(put) if put else 0.0, len(outs), len(ins))


def callgrind_instructions(name: str, path: Path, steps: int = 2000) -> float:
    """Instructions per native fmi2DoStep (h = 1 ms, default parameters, zero inputs).

    Counted by callgrind only inside fmi2DoStep (``--toggle-collect``), over ``steps``
    calls from the plain C host of the tests; nan when valgrind or gcc is missing.
    """
    import shutil
    import subprocess
    import zipfile

    from fmpy import read_model_description

    if not (shutil.which("valgrind") and shutil.which("gcc")):
        return float("nan")
    with tempfile.TemporaryDirectory() as tmp:
        host = Path(tmp) / "host"
        subprocess.run(["gcc", "-O2", f"-I{fmi_headers()}",
                        str(ROOT / "tests" / "c_host" / "fmu_host.c"), "-o", str(host),
                        "-ldl"], check=True)
        with zipfile.ZipFile(path) as zf:
            zf.extractall(Path(tmp) / "fmu")
        md = read_model_description(str(path))
        out = Path(tmp) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--toggle-collect=fmi2DoStep", str(host), str(Path(tmp) / "fmu"),
                        name, md.guid, repr(H), str(steps), "0"],
                       check=True, capture_output=True)
        for line in out.read_text().splitlines():
            if line.startswith("summary:") or line.startswith("totals:"):
                return int(line.split()[1]) / steps
    return float("nan")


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


def table(costs: list[Cost], instructions: dict[str, float] | None = None) -> str:
    """One row per FMU: each flavour's median doStep against its budget, the ratio."""
    by = {(c.name, c.flavour): c for c in costs}
    names = list(dict.fromkeys(c.name for c in costs))
    lines = ["| FMU | native doStep median (p90) [us] | budget | pythonfmu doStep median "
             "(p90) [us] | python / native | native instructions per doStep | "
             "getReal (n) native / python [us] | setReal (n) native / python [us] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name in names:
        nat, py = by.get((name, "native")), by.get((name, "python"))

        def cell(c: Cost | None) -> str:
            return f"{c.step_us:.2f} ({c.step_p90_us:.2f})" if c else "-"

        budget = BUDGET_US["native"].get(name, float("nan"))
        ok = "" if nat is None or nat.step_us <= budget else " **over**"
        ratio = f"{py.step_us / nat.step_us:.0f}x" if nat and py else "-"
        ir = (instructions or {}).get(name)
        ir_text = f"{ir:,.0f}" if ir is not None and ir == ir else "-"
        n_in = (nat or py).n_in
        get = " / ".join(f"{c.get_us:.2f}" if c else "-" for c in (nat, py))
        put = " / ".join(f"{c.set_us:.2f}" if c else "-" for c in (nat, py)) if n_in else "-"
        lines.append(f"| {name} | {cell(nat)}{ok} | {budget:g} | {cell(py)} | {ratio} | "
                     f"{ir_text} | {get} ({(nat or py).n_out}) | {put} ({n_in}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="example: python benchmarks/step_cost.py "
                                     "--only Plant Actuator --steps 5000 --callgrind")
    parser.add_argument("--only", nargs="+", choices=sorted(COMPONENTS), metavar="NAME")
    parser.add_argument("--flavour", choices=[*FLAVOURS, "both"], default="both")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--callgrind", action="store_true",
                        help="also count instructions per native doStep with valgrind")
    parser.add_argument("--profile", choices=sorted(COMPONENTS), metavar="NAME",
                        help="print a cProfile of NAME's pythonfmu doStep instead")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "benchmarks" / "step_cost.md",
                        help="report file (default: out/benchmarks/step_cost.md)")
    args = parser.parse_args(argv)
    names = args.only or [n for n, c in COMPONENTS.items()
                          if (COMPONENTS_DIR / c.folder / c.script).is_file()]
    flavours = FLAVOURS if args.flavour == "both" else (args.flavour,)
    with tempfile.TemporaryDirectory() as tmp:
        if args.profile:
            print(profile(args.profile, build(args.profile, "python", Path(tmp)), args.steps))
            return 0
        # Interleaved per component, so that both flavours see the same machine load.
        costs = [measure(n, build(n, f, Path(tmp)), args.steps, args.warmup, f)
                 for n in names for f in flavours]
        instructions = ({n: callgrind_instructions(n, build(n, "native", Path(tmp)))
                         for n in names} if args.callgrind and "native" in flavours else None)
    text = table(costs, instructions)
    print(text)
    report = (f"# Step cost per FMU (fmpy, h = {H * 1e3:g} ms)\n\n"
              f"Measured {time.strftime('%Y-%m-%d %H:%M %Z')} by `benchmarks/step_cost.py` "
              f"({args.steps} timed steps after {args.warmup} warm-up steps; median and 90th "
              "percentile of per-call times; get/set are one batched call over every Real "
              "output / input; instructions: callgrind inside fmi2DoStep only).\n\n"
              f"Machine: {machine()}; load average {os.getloadavg()[0]:.2f}.\n\n{text}\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
