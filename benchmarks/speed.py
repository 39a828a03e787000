#!/usr/bin/env python3
"""The figures of issue 10 (master speed), each against its goal: "met" or "NOT met".

1. ``ftcosim run scenarios/paper_ffdsc.toml`` end to end, process start to files written
   (goal <= 1.0 s), and its parts: Python start and imports (``-X importtime``), checking
   the scenario, the stepping loop alone (goal <= 0.5 s), writing the results.
2. The stepping loop against libcosim: the paper loop without signal sources (tau_ext held
   at its t = 0 value, as libcosim has no sources) exported as SSP, run by libcosimpy
   (``simulate_until``) and by ftcosim from the same archive (goal: ratio <= 1.5).
3. Master overhead per step: loop time minus the time inside the FMU calls, timed around
   each raw call (goal <= 10 us); with ``--callgrind``, the instructions per step inside
   the FMUs, in ctypes and in the master's Python (stable on a loaded machine).
4. ``ftcosim reproduce`` (five 20 s cases, tables, all figures; goal <= 5 s wall).
5. ``campaigns/monte_carlo.toml`` (200 runs of 20 s) on 2 workers (goal <= 90 s) with the
   memory of each worker along the campaign (goal: flat within 50 MB).

Every ratio is measured within one invocation. ``--tree DIR`` measures another ftcosim
package (e.g. a ``git archive`` of the commit before) with the same FMUs; ``--before DIR``
measures it beside the work tree's, interleaved, for a before/after table. Writes
out/benchmarks/speed.md (``--out`` to change); nothing in the work tree.

    python benchmarks/speed.py                      # everything (about 3 min)
    python benchmarks/speed.py --only run loop libcosim overhead --callgrind
    python benchmarks/speed.py --tree /tmp/before --only run loop
    python benchmarks/speed.py --before /tmp/before --only run  # before/after, interleaved
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCENARIOS = ROOT / "scenarios"
PAPER_FFDSC = SCENARIOS / "paper_ffdsc.toml"
FTCOSIM = Path(sys.executable).with_name("ftcosim")

GOALS = {"run": 1.0, "loop": 0.5, "libcosim": 1.5, "overhead": 10.0, "reproduce": 5.0,
         "campaign": 90.0, "memory": 50.0}
SECTIONS = ("run", "loop", "overhead", "libcosim", "reproduce", "campaign")


def verdict(value: float, goal: float) -> str:
    return "met" if value <= goal else "NOT met"


def _env(tree: Path | None) -> dict[str, str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    return env


def _child(code: str, tree: Path | None, *args: str, timeout: float = 1800) -> dict:
    """Run ``code`` in a fresh interpreter (the tree's ftcosim); its last line is JSON."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args],
                          capture_output=True, text=True, env=_env(tree), timeout=timeout,
                          cwd=tempfile.gettempdir())
    if proc.returncode != 0:
        raise RuntimeError(f"child failed ({proc.returncode}): {proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---- 1. ftcosim run end to end -----------------------------------------------------------
def _cli(tree: Path | None) -> list[str]:
    """The command line; for another tree ``python -m ftcosim`` (run it with ``cwd`` outside
    the work tree, or ``-m`` finds the work tree's package before ``PYTHONPATH``)."""
    if tree is None:
        return [str(FTCOSIM)]
    return [sys.executable, "-m", "ftcosim"]


def section_run(tree: Path | None, repeat: int) -> tuple[list[str], dict]:
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t0 = time.perf_counter()
            proc = subprocess.run([*_cli(tree), "run", str(PAPER_FFDSC), "--out", tmp],
                                  capture_output=True, text=True, env=_env(tree), cwd=tmp)
            walls.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                raise RuntimeError(proc.stderr)
        meta = json.loads((Path(tmp) / "paper_ffdsc.json").read_text())
    lean = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", NO_PLUGINS, str(PAPER_FFDSC), tmp],
                           capture_output=True, check=True, env=_env(tree), cwd=tmp)
            lean.append(time.perf_counter() - t0)
    imports = _imports(tree)
    parts = _phases(tree)
    best, med = min(walls), statistics.median(walls)
    lines = ["## 1. `ftcosim run scenarios/paper_ffdsc.toml`, end to end", "",
             f"Process start to files written (20 001 rows x 23 columns of CSV), best and "
             f"median of {repeat}.", "",
             "| quantity | value | goal | |", "|---|---:|---:|:---:|",
             f"| wall, best [s] | {best:.3f} | <= {GOALS['run']:g} | "
             f"**{verdict(best, GOALS['run'])}** |",
             f"| wall, median [s] | {med:.3f} | | |",
             f"| run as the JSON reports it (initialise, loop, files) [s] | "
             f"{meta['wall_time_s']:.3f} | | |",
             f"| the same command with the CLI's plugin modules (paper, campaign) not "
             f"imported, best [s] | {min(lean):.3f} | <= {GOALS['run']:g} | "
             f"{verdict(min(lean), GOALS['run'])} |", "",
             "Where the time goes (one run in one process, phases timed in order):", "",
             "| phase | s |", "|---|---:|"]
    lines += [f"| {k} | {v:.3f} |" for k, v in parts.items()]
    lines += ["", "Imports (`python -X importtime`, cumulative, of `ftcosim run`'s parser and "
              "the master; 0 = not imported):", "", "| module | ms |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in imports.items()]
    return lines, {"run_best": best, "run_median": med, "run_no_plugins": min(lean),
                   "phases": parts, "imports": imports}


NO_PLUGINS = """
import sys
from ftcosim.cli import build_parser
args = build_parser(plugins=[]).parse_args(["run", sys.argv[1], "--out", sys.argv[2]])
sys.exit(args.func(args))
"""

IMPORTS_OF_RUN = """
import sys
from ftcosim.cli import build_parser
build_parser()
import ftcosim.master.runner
print("matplotlib" in sys.modules)
"""


def _imports(tree: Path | None) -> dict[str, float]:
    proc = subprocess.run([sys.executable, "-X", "importtime", "-c", IMPORTS_OF_RUN],
                          capture_output=True, text=True, env=_env(tree),
                          cwd=tempfile.gettempdir())
    cum: dict[str, float] = {}
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, c, name = line.split("|")
        try:
            us = float(c.split()[-1]) if ":" not in c else float(c)
        except ValueError:
            continue
        cum[name.strip()] = max(cum.get(name.strip(), 0.0), us / 1000.0)
    keys = ["ftcosim", "ftcosim.master", "ftcosim.cli", "numpy", "fmpy", "ftcosim.paper",
            "ftcosim.paper.reproduce", "ftcosim.paper.figures", "matplotlib",
            "matplotlib.pyplot", "ftcosim.campaign.cli", "ftcosim.ssp"]
    out = {k: cum[k] for k in keys if k in cum}
    out["matplotlib"] = out.get("matplotlib", 0.0)
    return out


PHASES = """
import json, sys, time
t0 = time.perf_counter()
from ftcosim.cli import build_parser
build_parser()
t1 = time.perf_counter()
from ftcosim.master.runner import check_scenario, run_wiring
try:
    from ftcosim.master.stepper import Stepper
except ImportError:  # a baseline package from before the step plans
    from ftcosim.master.algorithms import Stepper
try:
    from ftcosim.master import sinks as rec
except ImportError:  # a baseline package from before recorder.py was cut by concern
    from ftcosim.master import recorder as rec
t2 = time.perf_counter()
wiring = check_scenario(sys.argv[1])
t3 = time.perf_counter()
box = {"loop": 0.0, "write": 0.0, "in_loop": 0.0}
adv = Stepper.advance
def advance(self):
    t, w = time.perf_counter(), box["write"]
    adv(self)
    box["loop"] = time.perf_counter() - t
    box["in_loop"] = box["write"] - w
Stepper.advance = advance
sink = getattr(rec, "CsvSink", None)
if sink is not None:
    for cls, names in ((sink, ("write",)),
                       (getattr(rec, "ProcessCsvSink", None), ("write", "close"))):
        for name in names if cls is not None else ():
            def timed(self, *a, _f=getattr(cls, name)):
                t = time.perf_counter()
                _f(self, *a)
                box["write"] += time.perf_counter() - t
            setattr(cls, name, timed)
else:
    wc = rec.write_csv
    def timed_csv(path, data):
        t = time.perf_counter()
        wc(path, data)
        box["write"] += time.perf_counter() - t
    import ftcosim.master.runner as runner
    runner.write_csv = timed_csv
import tempfile
with tempfile.TemporaryDirectory() as tmp:
    t4 = time.perf_counter()
    run_wiring(wiring, out=tmp)
    t5 = time.perf_counter()
print(json.dumps({"python start to main() [s]": t0 - T_START,
                  "imports of the command line (plugins included)": t1 - t0,
                  "check the scenario (TOML, 4 model descriptions, wiring)": t3 - t2,
                  "stepping loop (advance, CSV chunks handed over in it excluded)":
                      box["loop"] - box["in_loop"],
                  "CSV: formatting and writing, or handing rows to the writer process "
                  "and waiting for it at the end": box["write"],
                  "instantiate, initialise, free, JSON (the rest of run)":
                      t5 - t4 - box["loop"] - (box["write"] - box["in_loop"])}))
"""


def _phases(tree: Path | None) -> dict[str, float]:
    code = "import time\nT_START = time.perf_counter()\n" + PHASES
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, str(PAPER_FFDSC)], capture_output=True,
                          text=True, env=_env(tree), cwd=tempfile.gettempdir())
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    parts = json.loads(proc.stdout.strip().splitlines()[-1])
    parts.pop("python start to main() [s]")
    parts = {"Python start, site, interpreter exit (the rest)": total - sum(parts.values()),
             **parts, "total (this process)": total}
    return parts


# ---- 2. the loop alone, and 3. its overhead ---------------------------------------------
LOOP = """
import json, sys, time
from ftcosim.master.runner import check_scenario
from ftcosim.master.system import build_system
try:
    from ftcosim.master.stepper import Stepper
except ImportError:  # a baseline package from before the step plans
    from ftcosim.master.algorithms import Stepper
try:
    from ftcosim.master.sampling import Recorder
except ImportError:  # a baseline package from before recorder.py was cut by concern
    from ftcosim.master.recorder import Recorder
path, stop, algorithm, repeat = sys.argv[1], float(sys.argv[2]), sys.argv[3], int(sys.argv[4])
walls = []
for _ in range(repeat):
    wiring = check_scenario(path, stop=stop, algorithm=algorithm or None)
    system = build_system(wiring)
    stepper = Stepper(system, Recorder(system, 0, 1))
    stepper.recorder = Recorder(system, stepper.n_steps, wiring.scenario.record.every)
    stepper.recorder.sync = stepper.sync_inputs
    try:
        stepper.initialise()
        t = time.perf_counter()
        stepper.advance()
        walls.append(time.perf_counter() - t)
    finally:
        system.free()
print(json.dumps({"walls": walls, "steps": stepper.n_steps,
                  "columns": len(stepper.recorder.names)}))
"""


def loop_walls(path: Path, tree: Path | None, stop: float = 20.0, algorithm: str = "",
               repeat: int = 5) -> dict:
    return _child(LOOP, tree, str(path), str(stop), algorithm, str(repeat))


def section_loop(tree: Path | None, repeat: int) -> tuple[list[str], dict]:
    gs = loop_walls(PAPER_FFDSC, tree, repeat=repeat)
    jac = loop_walls(PAPER_FFDSC, tree, algorithm="jacobi", repeat=repeat)
    best, n = min(gs["walls"]), gs["steps"]
    lines = ["## 2. The stepping loop alone (paper_ffdsc, 20 s, h = 1 ms)", "",
             f"`Stepper.advance()` after initialisation, recording {gs['columns']} columns "
             f"at every step into memory; best of {repeat}.", "",
             "| algorithm | wall [s] | per step [us] | goal | |", "|---|---:|---:|---:|:---:|",
             f"| Gauss-Seidel (the scenario's) | {best:.3f} | {1e6 * best / n:.1f} | <= "
             f"{GOALS['loop']:g} s | **{verdict(best, GOALS['loop'])}** |",
             f"| Jacobi | {min(jac['walls']):.3f} | {1e6 * min(jac['walls']) / n:.1f} | | |"]
    return lines, {"loop_gs": best, "loop_jacobi": min(jac["walls"]), "steps": n}


OVERHEAD = """
import json, sys, time
from ftcosim.master import slaves
from ftcosim.master.runner import check_scenario
from ftcosim.master.system import build_system
try:
    from ftcosim.master.stepper import Stepper
except ImportError:  # a baseline package from before the step plans
    from ftcosim.master.algorithms import Stepper
try:
    from ftcosim.master.sampling import Recorder
except ImportError:  # a baseline package from before recorder.py was cut by concern
    from ftcosim.master.recorder import Recorder
path, repeat = sys.argv[1], int(sys.argv[2])
clock = time.perf_counter
spent = [0.0, 0]

def wrap(call):
    fn, args, name = call
    def timed(*a, _fn=fn):
        t0 = clock()
        status = _fn(*a)
        spent[0] += clock() - t0
        spent[1] += 1
        return status
    return (timed, args, name)

def wrap_readers(readers):
    return [(wrap((fn, args, name))[0], args, name, buf, pos)
            for fn, args, name, buf, pos in readers]

def run(timed):
    wiring = check_scenario(path)
    system = build_system(wiring)
    stepper = Stepper(system, Recorder(system, 0, 1))
    stepper.recorder = Recorder(system, stepper.n_steps, wiring.scenario.record.every)
    stepper.recorder.sync = stepper.sync_inputs
    try:
        stepper.initialise()
        if timed:
            for node in system.nodes:
                s = node.slave
                s.set_call, s.get_call, s.step_call = (wrap(s.set_call), wrap(s.get_call),
                                                       wrap(s.step_call))
            rec = stepper.recorder
            rec._extras = [(n, k, wrap_readers(r), names, mv)
                           for n, k, r, names, mv in rec._extras]
        spent[0], spent[1] = 0.0, 0
        t = clock()
        stepper.advance()
        return clock() - t, stepper.n_steps
    finally:
        system.free()

plain = min(run(False)[0] for _ in range(repeat))
best = None
for _ in range(repeat):
    wall, n = run(True)
    if best is None or wall < best[0]:
        best = (wall, spent[0], spent[1])
print(json.dumps({"plain": plain, "timed": best[0], "inside": best[1], "calls": best[2],
                  "steps": n}))
"""


def section_overhead(tree: Path | None, repeat: int, callgrind: bool) -> tuple[list[str], dict]:
    try:
        r = _child(OVERHEAD, tree, str(PAPER_FFDSC), str(repeat))
    except RuntimeError as exc:  # a package without the raw calls (before issue 10)
        return ["## 3. Master overhead per step", "", f"not measurable here: {exc}"[:400]], {}
    n = r["steps"]
    over = 1e6 * (r["plain"] - r["inside"]) / n
    upper = 1e6 * (r["timed"] - r["inside"]) / n
    lines = ["## 3. Master overhead per step (paper_ffdsc, Gauss-Seidel)", "",
             "Loop time minus the time inside the FMI calls. The calls (set, doStep, get and "
             "the recorder's Integer read) are timed one by one with `perf_counter` around "
             "the raw ctypes call in a second run; the overhead is the plain run's loop "
             "minus that time (the timing itself lands inside the calls: about 0.1 us per "
             "call), and, as an upper bound, the timed run's loop minus it.", "",
             "| quantity | value | goal | |", "|---|---:|---:|:---:|",
             f"| plain loop per step [us] | {1e6 * r['plain'] / n:.2f} | | |",
             f"| inside FMI calls per step [us] ({r['calls'] / n:.1f} calls) | "
             f"{1e6 * r['inside'] / n:.2f} | | |",
             f"| **master overhead per step [us]** | **{over:.2f}** | <= "
             f"{GOALS['overhead']:g} | **{verdict(over, GOALS['overhead'])}** |",
             f"| upper bound (timed loop minus inside) [us] | {upper:.2f} | | |"]
    data = {"overhead_us": over, "overhead_upper_us": upper,
            "inside_us": 1e6 * r["inside"] / n, "plain_us": 1e6 * r["plain"] / n,
            "calls_per_step": r["calls"] / n}
    if callgrind:
        cg = callgrind_per_step(tree)
        data["callgrind"] = cg
        lines += ["", "Instructions per step (`valgrind --tool=callgrind`, the difference of a "
                  "5.5 s and a 0.5 s run over 5000 steps; PYTHONHASHSEED=0):", "",
                  "| part | instructions per step | share |", "|---|---:|---:|"]
        total = cg["total"]
        for key, label in (("fmu", "inside the FMUs (below ffi_call)"),
                           ("ctypes", "ctypes and libffi dispatch"),
                           ("python", "the master's Python (loop, routing, recording)")):
            lines.append(f"| {label} | {cg[key]:,.0f} | {cg[key] / total:.2f} |")
        lines.append(f"| total | {total:,.0f} | 1.00 |")
    return lines, data


CG_RUN = """
import sys
from ftcosim.master.runner import check_scenario, run_wiring
run_wiring(check_scenario(sys.argv[1], stop=float(sys.argv[2])))
"""


def callgrind_per_step(tree: Path | None, path: Path = PAPER_FFDSC) -> dict:
    import re

    stats = []
    with tempfile.TemporaryDirectory() as tmp:
        for stop in (0.5, 5.5):
            out = Path(tmp) / f"cg.{stop}.out"
            env = {**_env(tree), "PYTHONHASHSEED": "0"}
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                            sys.executable, "-c", CG_RUN, str(path), str(stop)],
                           capture_output=True, env=env, check=True, cwd=tmp)
            text = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)],
                                  capture_output=True, text=True, check=True).stdout

            def inc(pattern: str, text: str = text) -> int:
                m = re.search(r"^\s*([\d,]+) \([^)]*\)\s+\S*" + pattern, text, re.M)
                return int(m.group(1).replace(",", "")) if m else 0
            total = int(re.search(r"([\d,]+) \(100\.0%\)\s+PROGRAM TOTALS",
                                  text).group(1).replace(",", ""))
            stats.append((total, inc(r"_ctypes\.c:PyCFuncPtr_call "), inc(r"\?\?\?:ffi_call ")))
    (t0, c0, f0), (t1, c1, f1) = stats
    n = 5000
    total, ctypes_, fmu = (t1 - t0) / n, (c1 - c0) / n, (f1 - f0) / n
    return {"total": total, "fmu": fmu, "ctypes": ctypes_ - fmu, "python": total - ctypes_}


# ---- 2b. libcosim ------------------------------------------------------------------------
NO_SIGNALS = """
# The paper loop of paper_ffdsc.toml with tau_ext held at its t = 0 value (libcosim has no
# signal sources): the same FMUs, parameters and connections, for ftcosim and libcosim.
description = "paper_ffdsc without signal sources (benchmark)"
[experiment]
start = 0.0
stop = {stop}
step = 1e-3
algorithm = "{algorithm}"
[components.reference]
fmu = "{fmus}/Reference.fmu"
[components.controller]
fmu = "{fmus}/Controller.fmu"
parameters = {{ mode = "ffdsc", paper_eq50 = true }}
[components.actuator]
fmu = "{fmus}/Actuator.fmu"
[components.plant]
fmu = "{fmus}/Plant.fmu"
parameters = {{ paper_eq50 = true }}
start = {{ tau_ext = [1.0, 1.0] }}
[connections]
"reference.yd" = "controller.yd"
"reference.dyd" = "controller.dyd"
"reference.ddyd" = "controller.ddyd"
"plant.q" = "controller.q"
"plant.dq" = "controller.dq"
"controller.v" = "actuator.v"
"actuator.tau_sd" = "controller.tau_sd"
"actuator.phi" = "controller.phi"
"actuator.tau" = "plant.tau"
[record]
variables = {record}
"""

LIBCOSIM = """
import json, os, sys, time
if sys.argv[4] == "pinned":  # libcosim's worker threads on one CPU: no cross-CPU wake-ups
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.ERROR)
ssp, steps, repeat = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
walls = {"observer": [], "none": []}
for _ in range(repeat):
    for kind in walls:
        execution = CosimExecution.from_ssp_file(ssp)
        if kind == "observer":
            observer = CosimObserver.create_last_value()
            execution.add_observer(observer=observer)
        t = time.perf_counter()
        assert execution.simulate_until(target_time=steps * 1_000_000)
        walls[kind].append(time.perf_counter() - t)
        assert execution.status().current_time == steps * 1_000_000
print(json.dumps(walls))
"""


def section_libcosim(tree: Path | None, repeat: int) -> tuple[list[str], dict]:
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return ["## 4. The stepping loop against libcosim", "", "libcosimpy is not installed."], {}
    from ftcosim.ssp.export import export_ssp

    record = json.dumps(["plant.q", "plant.dq", "controller.e1", "controller.v",
                         "actuator.tau_sd", "actuator.tau"])
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for algorithm in ("jacobi", "gauss-seidel"):
            toml = Path(tmp) / f"paper_nosignals_{algorithm}.toml"
            toml.write_text(NO_SIGNALS.format(stop=20.0, fmus=ROOT / "fmus", record=record,
                                              algorithm=algorithm))
            ssp = toml.with_suffix(".ssp")
            export_ssp(toml, ssp, integer_enums=True)
            ours = loop_walls(ssp, tree, repeat=repeat)
            rows[algorithm] = (ssp, min(ours["walls"]), ours["steps"])
        ssp, _, n = rows["jacobi"]
        free = _child(LIBCOSIM, None, str(ssp), str(n), str(repeat), "free")
        pinned = _child(LIBCOSIM, None, str(ssp), str(n), str(repeat), "pinned")
    # libcosim steps its slaves in a thread pool: on this 2-CPU machine it runs up to 5x
    # slower when the other CPU idles (each step wakes it) than when pinned to one CPU or
    # when the machine is busy. Its better figure is the reference.
    lc = {k: free[k] + pinned[k] for k in ("observer", "none")}
    theirs, bare = min(lc["observer"]), min(lc["none"])
    lines = ["## 4. The stepping loop against libcosim (same native FMUs, wiring and "
             "parameters, from one SSP archive)", "",
             "The paper loop of paper_ffdsc with tau_ext held at its t = 0 value (libcosim "
             "has no signal sources), 20 s at h = 1 ms; libcosimpy `simulate_until` with a "
             "last-value observer (and without any observer); ftcosim's `advance()` on the "
             f"same archive, recording what the archive names at every step; best of "
             f"{repeat}. Ratios against libcosim with its observer; in brackets against "
             "libcosim without one. libcosim steps its slaves in a thread pool; on this "
             "2-CPU machine that is up to 5x slower when the other CPU idles than when "
             f"its threads share one CPU: free {min(free['none']):.3f} s, pinned to one CPU "
             f"{min(pinned['none']):.3f} s (no observer); the better is used.", "",
             "| run | wall [s] | per step [us] | ftcosim / libcosim | goal | |",
             "|---|---:|---:|---:|---:|:---:|",
             f"| libcosim, last-value observer (its fixed-step algorithm, Jacobi-like) | "
             f"{theirs:.3f} | {1e6 * theirs / n:.1f} | | | |",
             f"| libcosim, no observer | {bare:.3f} | {1e6 * bare / n:.1f} | | | |"]
    out = {"libcosim": theirs, "libcosim_no_observer": bare}
    for algorithm, label in (("jacobi", "ftcosim, Jacobi"), ("gauss-seidel",
                                                            "ftcosim, Gauss-Seidel")):
        wall = rows[algorithm][1]
        ratio = wall / theirs
        goal = f"<= {GOALS['libcosim']:g}" if algorithm == "jacobi" else ""
        met = f"**{verdict(ratio, GOALS['libcosim'])}**" if algorithm == "jacobi" else ""
        lines.append(f"| {label} | {wall:.3f} | {1e6 * wall / n:.1f} | **{ratio:.2f}** "
                     f"({wall / bare:.2f}) | {goal} | {met} |")
        out[algorithm] = wall
        out[f"ratio_{algorithm}"] = ratio
    return lines, out


# ---- 4. reproduce --------------------------------------------------------------------------
def section_reproduce(tree: Path | None) -> tuple[list[str], dict]:
    with tempfile.TemporaryDirectory() as tmp:
        for flags in (["--no-build", "--quiet"], ["--no-build"]):  # older: no --quiet
            t0 = time.perf_counter()
            proc = subprocess.run([*_cli(tree), "reproduce", "--out", tmp, *flags],
                                  capture_output=True, text=True, env=_env(tree), cwd=tmp)
            wall = time.perf_counter() - t0
            if "unrecognized arguments" not in proc.stderr:
                break
        if proc.returncode != 0:
            return ["## 5. `ftcosim reproduce`", "", f"failed: {proc.stderr[-800:]}"], {}
        runs = []
        for line in (proc.stdout + proc.stderr).splitlines():
            if ": completed in " in line:
                try:
                    runs.append(float(line.rsplit(" in ", 1)[1].split()[0]))
                except (IndexError, ValueError):
                    pass
    lines = ["## 5. `ftcosim reproduce` (five 20 s cases, tables, all figures, 2 processes)",
             "", "| quantity | value | goal | |", "|---|---:|---:|:---:|",
             f"| wall [s] | {wall:.2f} | <= {GOALS['reproduce']:g} | "
             f"**{verdict(wall, GOALS['reproduce'])}** |"]
    if runs:
        lines.append(f"| sum of the five runs' own wall times [s] | {sum(runs):.2f} | | |")
    return lines, {"reproduce": wall, "runs": runs}


# ---- 5. campaign ---------------------------------------------------------------------------
def rss_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_with_rss(task):  # a worker's run, with its process id and memory after the run
    from ftcosim.campaign.metrics import execute_run

    row = execute_run(task)
    row["_rss"] = (os.getpid(), rss_mb())
    return row


def section_campaign(tree: Path | None, workers: int) -> tuple[list[str], dict]:
    code = f"""
import json, sys, time
sys.path.insert(0, {str(HERE)!r})
import speed
from ftcosim.campaign import campaign as cmod
from ftcosim.campaign.executors import ProcessPoolExecutorBackend
rss = {{}}
class Pool(ProcessPoolExecutorBackend):
    def run(self, fn, tasks, failed):
        for task, row in super().run(speed.run_with_rss, tasks, failed):
            pid, mb = row.pop("_rss", (None, None))
            if pid is not None:
                rss.setdefault(str(pid), []).append(mb)
            yield task, row
t = time.perf_counter()
summary = cmod.run_campaign(sys.argv[1], out=sys.argv[2], executor=Pool({workers}),
                            progress=False)
wall = time.perf_counter() - t
print(json.dumps({{"wall": wall, "runs": sum(summary.counts.values()),
                  "failed": summary.failed, "rss": rss}}))
"""
    with tempfile.TemporaryDirectory() as tmp:
        r = _child(code, tree, str(ROOT / "campaigns" / "monte_carlo.toml"), str(Path(tmp) / "mc"),
                   timeout=3600)
    growth = []
    for samples in r["rss"].values():
        if len(samples) > 1:
            growth.append(max(samples) - samples[0])
    worst = max(growth) if growth else math.nan
    lines = [f"## 6. `campaigns/monte_carlo.toml` ({r['runs']} runs of 20 s) on {workers} "
             "workers", "",
             "| quantity | value | goal | |", "|---|---:|---:|:---:|",
             f"| wall (pool start, scenario check, every run, the table) [s] | "
             f"{r['wall']:.1f} | <= {GOALS['campaign']:g} | "
             f"**{verdict(r['wall'], GOALS['campaign'])}** |",
             f"| runs per minute | {60 * r['runs'] / r['wall']:.0f} | | |",
             f"| failed runs | {r['failed']} | | |",
             f"| worst worker RSS growth from its first run to its peak [MB] | {worst:.1f} | <= "
             f"{GOALS['memory']:g} | **{verdict(worst, GOALS['memory'])}** |"]
    for pid, samples in sorted(r["rss"].items()):
        lines.append(f"| worker {pid}: RSS after its first / last run, runs [MB] | "
                     f"{samples[0]:.1f} / {samples[-1]:.1f}, {len(samples)} | | |")
    return lines, {"campaign": r["wall"], "memory_growth": worst, "runs": r["runs"]}


def section_before_after(before: Path, repeat: int, campaign: bool,
                         workers: int, label: str | None = None) -> tuple[list[str], dict]:
    """The same figures for another ftcosim package and this one, interleaved."""
    trees = {"before": before, "after": None}
    e2e: dict[str, list[float]] = {k: [] for k in trees}
    loop: dict[str, list[float]] = {k: [] for k in trees}
    adaptive: dict[str, list[float]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        controlled = Path(tmp) / "adaptive.toml"
        controlled.write_text(f'extends = "{PAPER_FFDSC}"\n[experiment]\nstop = 6.0\n'
                              'step_control = "adaptive"\nextrapolation = 1\n'
                              'min_step = 1.25e-4\nmax_step = 8e-3\n')
        for _ in range(repeat):
            for key, tree in trees.items():
                t0 = time.perf_counter()
                subprocess.run([*_cli(tree), "run", str(PAPER_FFDSC), "--out", tmp],
                               capture_output=True, check=True, env=_env(tree), cwd=tmp)
                e2e[key].append(time.perf_counter() - t0)
                loop[key].append(min(loop_walls(PAPER_FFDSC, tree, repeat=1)["walls"]))
                t0 = time.perf_counter()
                subprocess.run([*_cli(tree), "run", str(controlled), "--out", tmp],
                               capture_output=True, check=True, env=_env(tree), cwd=tmp)
                adaptive[key].append(time.perf_counter() - t0)
    rows = [("`ftcosim run scenarios/paper_ffdsc.toml`, process start to files [s]",
             min(e2e["before"]), min(e2e["after"])),
            ("stepping loop alone, Gauss-Seidel, 20 000 steps [s]",
             min(loop["before"]), min(loop["after"])),
            ("step control: paper_ffdsc 6 s, adaptive, extrapolation 1, `ftcosim run` [s]",
             min(adaptive["before"]), min(adaptive["after"]))]
    data = {"run": (rows[0][1], rows[0][2]), "loop": (rows[1][1], rows[1][2]),
            "adaptive": (rows[2][1], rows[2][2])}
    for key, tree in trees.items():
        data[f"reproduce_{key}"] = section_reproduce(tree)[1].get("reproduce", math.nan)
    rows.append(("`ftcosim reproduce` [s]", data["reproduce_before"], data["reproduce_after"]))
    if campaign:
        for key, tree in trees.items():
            data[f"campaign_{key}"] = section_campaign(tree, workers)[1]["campaign"]
        rows.append((f"`campaigns/monte_carlo.toml` on {workers} workers [s]",
                     data["campaign_before"], data["campaign_after"]))
    lines = ["## 0. Before and after", "",
             f"Before: {label or f'the ftcosim package in {before}'}; after: this work "
             f"tree's; the same "
             f"FMUs. Best of {repeat}, the two interleaved.", "",
             "| figure | before | after | before / after |", "|---|---:|---:|---:|"]
    lines += [f"| {label} | {a:.3f} | {b:.3f} | **{a / b:.2f}x** |" for label, a, b in rows]
    return lines, data


def run_sections(names: list[str], tree: Path | None, repeat: int, callgrind: bool,
                 workers: int) -> tuple[list[list[str]], dict]:
    parts, data = [], {}
    for name in SECTIONS:
        if name not in names:
            continue
        print(f"speed: {name} ...", file=sys.stderr, flush=True)
        if name == "run":
            lines, d = section_run(tree, repeat)
        elif name == "loop":
            lines, d = section_loop(tree, repeat)
        elif name == "libcosim":
            lines, d = section_libcosim(tree, repeat)
        elif name == "overhead":
            lines, d = section_overhead(tree, repeat, callgrind)
        elif name == "reproduce":
            lines, d = section_reproduce(tree)
        else:
            lines, d = section_campaign(tree, workers)
        parts.append(lines)
        data[name] = d
    return parts, data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--tree", type=Path, help="folder holding the ftcosim package to "
                        "measure (default: the work tree's)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--callgrind", action="store_true",
                        help="instructions per step of the loop (valgrind, about 1 min)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "benchmarks" / "speed.md")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON here")
    parser.add_argument("--before", type=Path,
                        help="also measure this ftcosim package beside the work tree's "
                             "(before/after table; with 'campaign' in --only, the campaign too)")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    parts, data = [], {}
    if args.before:
        print("speed: before/after ...", file=sys.stderr, flush=True)
        lines, d = section_before_after(args.before, args.repeat, "campaign" in args.only,
                                        args.workers)
        parts.append(lines)
        data["before_after"] = d
    more, d = run_sections(args.only, args.tree, args.repeat, args.callgrind, args.workers)
    parts += more
    data.update(d)
    head = ["# Issue 10: master speed", "",
            f"ftcosim package: {args.tree or ROOT}; load average before: "
            f"{', '.join(f'{x:.2f}' for x in load)}, after: "
            f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}."]
    text = "\n\n".join("\n".join(p) for p in [head, *parts]) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    if args.json:
        args.json.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
