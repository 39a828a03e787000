#!/usr/bin/env python3
"""Model Exchange speed (issue 21, item 6): the paper loop as one ME system beside the
fixed-step co-simulation loop, and the master's cost per right-hand-side evaluation.

1. Wall time of scenarios/paper.toml (F-FDSC, 20 s at h = 1 ms unless --stop) run as
   co-simulation (fixed step) and as one ME system (scenarios/paper_me.toml's settings:
   ``interface = "me"``, CVode Adams, rtol 1e-8), side by side in this process, best of
   --repeat each; process CPU time beside the wall (the steadier figure on a shared
   machine). Goal: ME wall <= 3x the fixed-step CS wall.
2. Cost of one right-hand-side evaluation of the four FMUs (set time and states, route
   the connections, get derivatives) as the ME group makes it, against the FMUs' own
   calls alone (the same raw calls on the same prebuilt arguments, in a plain loop), at
   the initial point, best of --repeat. Goal: master cost <= 2x the FMUs' own calls.

With ``--callgrind``, the same evaluation counted in instructions: two callgrind runs of
this script's ``--rhs-loop N`` (N = 0 and 300 evaluations as CVode calls them), their
difference per evaluation split into the FMUs' own code (their libraries and libm) and the
rest (the master, ctypes, Python).

Not a timed test: run it by hand and read the figures.

    python benchmarks/me_speed.py [--stop 20] [--repeat 3] [--callgrind]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ftcosim  # noqa: E402
from ftcosim.master.runner import check_scenario  # noqa: E402
from ftcosim.master.sampling import Recorder  # noqa: E402
from ftcosim.master.stepper import Stepper  # noqa: E402
from ftcosim.master.system import build_system  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.toml"
PAPER_ME = ROOT / "scenarios" / "paper_me.toml"


def timed_run(scenario: Path, stop: float, repeat: int) -> tuple[float, float, dict]:
    """Best wall and CPU time of ``repeat`` runs, and the last run's metadata."""
    best_wall = best_cpu = float("inf")
    meta: dict = {}
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = ftcosim.run(scenario, stop=stop)
        best_wall = min(best_wall, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
        meta = result.meta
    return best_wall, best_cpu, meta


def rhs_cost(repeat: int, n: int = 2000) -> dict[str, float]:
    """Microseconds per evaluation: the group's, its solver callback's, the FMU calls'."""
    wiring = check_scenario(PAPER_ME, stop=0.01)
    system = build_system(wiring)
    stepper = Stepper(system, None)
    stepper.attach(Recorder(system, stepper.n_steps, 1))
    stepper.initialise()
    group = system.nodes[0].slave
    calls = []
    for i, _m in enumerate(group.members):  # in the order the evaluation makes them
        calls += [group._me[i][k] for k in ("time", "states") if k in group._me[i]]
    for i, m in enumerate(group.members):
        if m.in_mv is not None and len(m.in_mv):
            calls.append(m.set_call)
        if m.out_mv is not None and len(m.out_mv):
            calls.append(m.get_call)
        if "derivatives" in group._me[i]:
            calls.append(group._me[i]["derivatives"])
    solver = group.solver
    # the states' and the derivatives' vectors (the tolerances' vector, no longer needed,
    # takes the derivatives): the states stay those of the initial point
    y, ydot = solver._y, solver._tol
    rhs, f = group._rhs, solver._f

    def best(body) -> float:
        out = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            body()
            out = min(out, (time.perf_counter() - t0) / n * 1e6)
        return out

    def fmus() -> None:
        for _ in range(n):
            for fn, args, _name in calls:
                fn(*args)

    def group_rhs() -> None:
        for k in range(n):
            rhs(1e-9 * k)

    def callback() -> None:
        for k in range(n):
            f(1e-9 * k, y, ydot, None)

    out = {"fmu_calls_us": best(fmus), "group_rhs_us": best(group_rhs),
           "solver_callback_us": best(callback), "states": group.nx,
           "calls_per_evaluation": len(calls)}
    system.free()
    return out


def rhs_loop(n: int) -> None:
    """``n`` evaluations as CVode calls them (what --callgrind counts)."""
    wiring = check_scenario(PAPER_ME, stop=0.01)
    system = build_system(wiring)
    stepper = Stepper(system, None)
    stepper.attach(Recorder(system, stepper.n_steps, 1))
    stepper.initialise()
    solver = system.nodes[0].slave.solver
    for k in range(n):
        solver._f(1e-9 * k, solver._y, solver._tol, None)


def callgrind(n: int = 300) -> dict[str, float]:
    """Instructions per evaluation: total, inside the FMUs (their .so and libm), the rest."""
    import re
    import subprocess

    counts = {}
    with tempfile.TemporaryDirectory() as tmp:
        for runs in (0, n):
            out = Path(tmp) / f"cg.{runs}"
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            sys.executable, __file__, "--rhs-loop", str(runs)], check=True,
                           capture_output=True)
            text = subprocess.run(["callgrind_annotate", "--inclusive=no", "--threshold=100",
                                   str(out)], check=True, capture_output=True,
                                  text=True).stdout
            total = fmu = 0
            for line in text.splitlines():
                m = re.match(r"^\s*([\d,]+)\s+(.*)$", line)
                if not m:
                    continue
                ir = int(m.group(1).replace(",", ""))
                if "PROGRAM TOTALS" in m.group(2):
                    total = ir
                elif re.search(r"(Controller|Plant|Actuator|Reference)\.so|libm[.-]", line):
                    fmu += ir
            counts[runs] = (total, fmu)
    total = (counts[n][0] - counts[0][0]) / n
    fmu = (counts[n][1] - counts[0][1]) / n
    return {"total": total, "fmu": fmu, "rest": total - fmu}


def section(stop: float = 20.0, repeat: int = 3, instructions: bool = False) -> list[str]:
    """The report's lines (also section 8 of benchmarks/run_all.py)."""
    cs_wall, cs_cpu, _ = timed_run(PAPER, stop, repeat)
    me_wall, me_cpu, meta = timed_run(PAPER_ME, stop, repeat)
    stats = next(iter(meta["model_exchange"].values()))
    ratio, cpu_ratio = me_wall / cs_wall, me_cpu / cs_cpu
    cost = rhs_cost(repeat)
    over = cost["group_rhs_us"] / cost["fmu_calls_us"]
    call = cost["solver_callback_us"] / cost["fmu_calls_us"]
    lines = [
        f"## 8. Model Exchange: the paper loop as one ME system ({stop:g} s, best of "
        f"{repeat}; benchmarks/me_speed.py)", "",
        "| run | wall [s] | CPU [s] |", "|---|---:|---:|",
        f"| co-simulation, fixed step h = 1 ms (scenarios/paper.toml) | {cs_wall:.2f} | "
        f"{cs_cpu:.2f} |",
        f"| one ME system, {stats['solver']}, rtol 1e-8 (scenarios/paper_me.toml) | "
        f"{me_wall:.2f} | {me_cpu:.2f} |", "",
        f"**ME / CS: wall {ratio:.1f}x, CPU {cpu_ratio:.1f}x** (goal <= 3x: "
        f"{'met' if ratio <= 3 else 'NOT met'}). ME solver: {stats['states']} states, "
        f"{stats['event_indicators']} event indicators, {stats['steps']} steps, "
        f"{stats['rhs_evaluations']} right-hand-side and {stats['root_evaluations']} "
        f"event-indicator evaluations, {stats['events']} events.", "",
        f"One right-hand-side evaluation of the four FMUs ({cost['states']} states, "
        f"{cost['calls_per_evaluation']} FMI calls), at the initial point:", "",
        "| what | us per evaluation |", "|---|---:|",
        f"| the FMUs' own calls alone (same raw calls, plain loop) | "
        f"{cost['fmu_calls_us']:.1f} |",
        f"| the ME group's evaluation (routes, NaN check) | {cost['group_rhs_us']:.1f} |",
        f"| ... as CVode calls it (state and derivative copies) | "
        f"{cost['solver_callback_us']:.1f} |", "",
        f"**Master cost per evaluation: {over:.2f}x the FMUs' own calls** (goal <= 2x: "
        f"{'met' if over <= 2 else 'NOT met'}); with CVode's callback {call:.2f}x."]
    if instructions:
        cg = callgrind()
        ratio = cg["total"] / cg["fmu"]
        lines += ["", "Instructions per evaluation as CVode calls it (callgrind, 300 "
                  "evaluations less none):", "",
                  "| where | instructions |", "|---|---:|",
                  f"| inside the FMUs (their libraries, libm) | {cg['fmu']:,.0f} |",
                  f"| the rest (ME group, ctypes, Python) | {cg['rest']:,.0f} |",
                  f"| total | {cg['total']:,.0f} |", "",
                  f"**In instructions: {ratio:.2f}x the FMUs' own** (goal <= 2x: "
                  f"{'met' if ratio <= 2 else 'NOT met'}); Python's instructions are cheaper "
                  "per cycle than the models' arithmetic, hence the lower ratio in time."]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--callgrind", action="store_true")
    ap.add_argument("--rhs-loop", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.rhs_loop is not None:
        rhs_loop(args.rhs_loop)
        return 0
    print(f"# Model Exchange speed, load average {os.getloadavg()[0]:.2f}\n")
    print("\n".join(section(args.stop, args.repeat, args.callgrind)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
