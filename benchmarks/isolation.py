#!/usr/bin/env python3
"""What an out-of-process component costs (issue 22), in-process and isolated side by side.

1. One round trip on the native plant: set inputs, doStep, get outputs through the
   slave's raw calls (what the compiled loop calls), in process (ctypes) and isolated
   (shared memory + one request byte, one reply byte; :mod:`ftcosim.master.isolate`).
   Goal: isolated <= in process + 10 us.
2. The paper loop (scenarios/paper.toml, 4 FMUs, no files), every FMU in process and every
   FMU isolated (children started by a warm-up run). Goal: isolated <= 3x in process.

Best of ``--repeat`` rounds, the two ways interleaved within each round. Not a timed test:
run it by hand and read the figures.

    python benchmarks/isolation.py [--steps 20000] [--stop 5] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmpy import read_model_description  # noqa: E402

from ftcosim.master.fmi2 import Fmi2Slave  # noqa: E402
from ftcosim.master.hostpool import shutdown_hosts  # noqa: E402
from ftcosim.master.isolate import IsolatedSlave  # noqa: E402
from ftcosim.master.runner import check_scenario, isolate_components, run_wiring  # noqa: E402

PLANT = ROOT / "fmus" / "Plant.fmu"
PAPER = ROOT / "scenarios" / "paper.toml"


def _bound(cls: type) -> object:
    md = read_model_description(str(PLANT), validate=False)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    slave = cls("plant", PLANT, md)
    slave.instantiate(0.0, 100.0)
    slave.bind_io([vrs[n] for n in ("tau[1]", "tau[2]", "tau_ext[1]", "tau_ext[2]")],
                  [vrs[n] for n in ("q[1]", "q[2]", "dq[1]", "dq[2]")])
    slave.use_clock(slave.t_arg, slave.h_arg)
    slave.enter_initialization()
    slave.exit_initialization()
    return slave


def round_trip(slave: object, steps: int) -> float:
    """Seconds per set + doStep + get (the raw calls, statuses checked as the loop does)."""
    sf, sa, _ = slave.set_call
    df, da, _ = slave.step_call
    gf, ga, _ = slave.get_call
    tk, hk = slave.t_arg, slave.h_arg
    hk.value = 1e-3
    inputs = slave.in_mv
    t0 = time.perf_counter()
    for k in range(steps):
        inputs[0] = 0.001 * (k % 7)
        tk.value = k * 1e-3
        if sf(*sa) > 1 or df(*da) > 1 or gf(*ga) > 1:
            raise RuntimeError("a call failed")
    return (time.perf_counter() - t0) / steps


def paper_loop(stop: float, isolated: bool) -> float:
    wiring = check_scenario(PAPER, stop=stop)
    if isolated:
        isolate_components(wiring, "all")
    t0 = time.perf_counter()
    run_wiring(wiring)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--stop", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"Machine: {platform.processor() or platform.machine()}, nproc {os.cpu_count()}, "
          f"Python {platform.python_version()}; load average at start {load}\n")

    inproc, isolated = _bound(Fmi2Slave), _bound(IsolatedSlave)
    rt = {"in process": [], "isolated": []}
    for _ in range(args.repeat):
        rt["in process"].append(round_trip(inproc, args.steps))
        rt["isolated"].append(round_trip(isolated, args.steps))
    for s in (inproc, isolated):
        s.terminate()
        s.free()
    a, b = min(rt["in process"]) * 1e6, min(rt["isolated"]) * 1e6
    print(f"### Round trip on the native plant (set 4 inputs, doStep, get 4 outputs), "
          f"{args.steps} steps, best of {args.repeat}\n")
    print("| way | us per round trip | median of rounds |\n|---|---:|---:|")
    for name, vals in rt.items():
        vals = sorted(v * 1e6 for v in vals)
        print(f"| {name} | {vals[0]:.2f} | {vals[len(vals) // 2]:.2f} |")
    verdict = "met" if b - a <= 10.0 else "NOT met"
    print(f"| **isolated - in process** | **{b - a:.2f}** (goal <= 10) | **{verdict}** |\n")

    paper_loop(0.05, True)  # starts the four children; later runs reuse them
    loop = {"in process": [], "isolated": []}
    for _ in range(args.repeat):
        loop["in process"].append(paper_loop(args.stop, False))
        loop["isolated"].append(paper_loop(args.stop, True))
    a, b = min(loop["in process"]), min(loop["isolated"])
    n = round(args.stop / 1e-3)
    print(f"### Paper loop (scenarios/paper.toml, {args.stop:g} s, {n} steps, 4 FMUs, no "
          f"files), best of {args.repeat}\n")
    print("| way | run [s] | us per step |\n|---|---:|---:|")
    print(f"| every FMU in process | {a:.3f} | {a / n * 1e6:.1f} |")
    print(f"| every FMU isolated | {b:.3f} | {b / n * 1e6:.1f} |")
    verdict = "met" if b / a <= 3.0 else "NOT met"
    print(f"| **isolated / in process** | **{b / a:.2f}x** (goal <= 3x) | **{verdict}** |")
    shutdown_hosts()


if __name__ == "__main__":
    main()
