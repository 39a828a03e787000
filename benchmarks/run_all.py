#!/usr/bin/env python3
"""Every benchmark in one run, written to out/benchmarks/RESULTS.md with the machine noted.

0. Issue 10's goals, each "met" or "NOT met" (``speed.py``: ``ftcosim run`` end to end,
   the loop alone, master overhead per step, against libcosim, ``reproduce``, the Monte
   Carlo campaign on 2 workers and its workers' memory).
1. Per-FMU step cost (``step_cost.measure``: doStep, batched getReal / setReal).
2. Master overhead share on the paper run (``master_overhead.run_timed``).
3. Our master against libcosim on the same FMUs (``master_overhead.libcosim_run``).
4. The 20 s paper run beside the monolithic reference (ftcosim.paper.monolithic, RK4 at the same
   h): wall time and Table 2's max |e1| in the fault windows.
5. Campaign throughput at 1 and 2 local workers, parallel efficiency T1 / (2 T2).
6. Memory growth over 200 sequential short campaign runs in one process (RSS from
   /proc/self/statm, in a fresh child process; goal < 50 MB).
7. ``ftcosim reproduce``: the five 20 s Table 2 cases on two processes (goal <= 15 s),
   beside the sum of the five runs' own wall times.
8. Model Exchange (``me_speed.section``): the paper loop as one ME system (CVode Adams,
   rtol 1e-8) beside the fixed-step CS loop (goal <= 3x), and the master's cost per
   right-hand-side evaluation against the FMUs' own calls (goal <= 2x; in instructions
   with --callgrind).

Figures are ratios measured within this one invocation, so they compare like with like on
whatever machine runs it. Not a test: it always writes what it measured.

    python benchmarks/run_all.py                # full: 20 s paper run (about 6 min)
    python benchmarks/run_all.py --stop 2       # quicker: 2 s runs where 20 s is the default
    python benchmarks/run_all.py --skip libcosim --memory-runs 50
    python benchmarks/run_all.py --update       # also rewrite the tracked benchmarks/RESULTS.md
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]

import master_overhead  # noqa: E402
import me_speed  # noqa: E402
import speed  # noqa: E402
import step_cost  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.toml"
MEMORY_GOAL_MB = 50.0
SECTIONS = ("speed", "step", "overhead", "libcosim", "monolithic", "campaign", "memory",
            "reproduce", "me")


def rss_mb() -> float:
    """Resident set size of this process [MB], from /proc/self/statm (no psutil)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def section_step_cost(steps: int) -> list[str]:
    names = [n for n, c in step_cost.COMPONENTS.items()
             if (step_cost.COMPONENTS_DIR / c.folder / c.script).is_file()]
    with tempfile.TemporaryDirectory() as tmp:
        costs = [step_cost.measure(n, step_cost.build(n, f, Path(tmp)), steps, 200, f)
                 for n in names for f in step_cost.FLAVOURS]
        instructions = {n: step_cost.callgrind_instructions(
            n, step_cost.build(n, "native", Path(tmp))) for n in names}
    lines = ["## 1. Step cost per FMU (fmpy, h = 1 ms)", "",
             f"{steps} timed calls after 200 warm-up steps; medians. Native C FMUs beside "
             "their pythonfmu twins; instructions counted by callgrind inside fmi2DoStep.", "",
             step_cost.table(costs, instructions), ""]
    for flavour in step_cost.FLAVOURS:
        mine = [c for c in costs if c.flavour == flavour]
        total = sum(c.step_us for c in mine)
        lines += [f"| {flavour}: FMU | share of the four doSteps |", "|---|---:|"]
        lines += [f"| {c.name} | {c.step_us / total:.2f} |" for c in mine] + [""]
    return lines


def _plain(stop: float) -> tuple[float, float]:
    """(wall, CPU) of one plain paper run; master_overhead.run_plain gave only the wall once."""
    out = master_overhead.run_plain(PAPER, stop)
    return (float(out[0]), float(out[1])) if isinstance(out, tuple) else (float(out), math.nan)


def _plain_wall(stop: float) -> float:
    return _plain(stop)[0]


def section_overhead(stop: float) -> tuple[list[str], float]:
    n = round(stop / 1e-3)
    plain, cpu = min(_plain(stop) for _ in range(2))
    timed = master_overhead.run_timed(PAPER, stop)
    wall, fmu, calls = timed[:3]
    per: dict[str, float] = timed[3] if len(timed) > 3 else {}
    overhead = wall - fmu
    lines = [f"## 2. Master overhead (scenarios/paper.toml, {stop:g} s, {n} steps)", "",
             "| quantity | value |", "|---|---:|",
             f"| wall, best of 2 [s] | {plain:.3f} |",
             f"| wall per step [us] | {1e6 * plain / n:.1f} |",
             f"| CPU time of that run [s] (CPU / wall) | {cpu:.3f} ({cpu / plain:.2f}) |",
             f"| timed run: inside FMU calls [s] | {fmu:.3f} ({calls / n:.1f} calls/step) |",
             f"| timed run: master overhead [s] | {overhead:.3f} |",
             f"| **master overhead share** | **{overhead / wall:.3f}** (goal <= 0.15) |",
             f"| goal | the whole 20 s run <= 3 s: {'met' if plain <= 3.0 else 'not met'} |"]
    if per:
        comps: dict[str, float] = {}
        for key, t in per.items():
            comps[key.split(".")[0]] = comps.get(key.split(".")[0], 0.0) + t
        lines += ["", "| component | share of the timed run's wall inside its FMI calls |",
                  "|---|---:|"]
        lines += [f"| {c} | {t / wall:.3f} |" for c, t in sorted(comps.items())]
    lines += ["", "The timed run wraps every hot-path FMI call; its wrappers count as master "
              "overhead, so the share is an upper bound."]
    return lines, plain


def section_libcosim(stop: float, ours: float) -> list[str]:
    lines = [f"## 3. ftcosim against libcosim (same four FMUs, {stop:g} s)", "",
             "| libcosim run | libcosim wall [s] | ftcosim wall [s] | libcosim / ftcosim |",
             "|---|---:|---:|---:|"]
    for constant, how in ((False, "step() + override manipulator for tau_ext each step"),
                          (True, "one simulate_until, tau_ext held at t0")):
        try:
            lc = master_overhead.libcosim_run(PAPER, stop, constant)
        except (RuntimeError, SystemExit, OSError) as exc:
            lines.append(f"| {how} | failed: {str(exc)[:120]} | | |")
            continue
        lines.append(f"| {how} | {lc['wall']:.3f} | {ours:.3f} | **{lc['wall'] / ours:.2f}** |")
    return lines


def section_monolithic(stop: float) -> list[str]:
    import numpy as np

    import ftcosim
    from ftcosim.paper import monolithic

    windows = tuple((a, b) for a, b in ((5.0, 10.0), (13.0, 18.0)) if a < stop)
    t0 = time.perf_counter()
    res = ftcosim.run(PAPER, stop=stop)
    cosim = time.perf_counter() - t0
    t0 = time.perf_counter()
    mono = monolithic.simulate("ffdsc", t_end=stop, method="rk4", h=1e-3)
    mono_wall = time.perf_counter() - t0
    lines = [f"## 4. Paper run ({stop:g} s, F-FDSC) beside the monolithic reference", "",
             "| | co-simulation (4 FMUs, Gauss-Seidel, h = 1 ms) | monolithic (one ODE, RK4, "
             "h = 1 ms) | ratio |", "|---|---:|---:|---:|",
             f"| wall [s] | {cosim:.3f} | {mono_wall:.3f} | {cosim / mono_wall:.2f} |"]
    if windows:
        t = res["time"]
        mask = np.any([(t >= a) & (t <= b) for a, b in windows], axis=0)
        ref = monolithic.fault_windows_max(mono, windows)[0]
        for i in (1, 2):
            ours = float(np.max(np.abs(res[f"controller.e1[{i}]"][mask])))
            lines.append(f"| max \\|e1{i}\\| in fault windows [rad] | {ours:.5f} | "
                         f"{ref[i - 1]:.5f} | {ours / ref[i - 1]:.3f} |")
    else:
        lines.append("| (no fault window before stop) | | | |")
    lines += ["", "The co-simulation exchanges values once per 1 ms step (the controller sees "
              "tau_sd of the previous step); the monolithic RK4 evaluates the whole loop at "
              "every stage, so small differences in e1 are the coupling error."]
    return lines


def _campaign_file(folder: Path, runs: int, stop: float) -> Path:
    d_values = ", ".join(f"{0.1 + 0.6 * k / max(1, runs - 1):.4f}" for k in range(runs))
    text = f"""
scenario = "{PAPER}"
[experiment]
stop = {stop}
[set]
"actuator.fault[1].start" = {0.3 * stop}
"actuator.fault[1].stop" = {0.8 * stop}
[[axes]]
name = "D"
targets = ["actuator.fault[1].D[1]", "actuator.fault[1].D[2]"]
values = [{d_values}]
[metrics]
settle_time = {0.5 * stop}
"""
    path = folder / "bench.toml"
    path.write_text(text)
    return path


def _run_times(folder: Path) -> tuple[list[float], list[float]]:
    """(wall, CPU) seconds of each run, from the campaign's timings.csv."""
    rows = [line.split(",") for line in (folder / "timings.csv").read_text().splitlines() if line]
    return [float(r[1]) for r in rows], [float(r[2]) for r in rows]


def section_campaign(runs: int, stop: float) -> list[str]:
    from ftcosim.campaign.campaign import run_campaign

    walls, per_run, per_cpu = {}, {}, {}
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        path = _campaign_file(Path(tmp), runs, stop)
        for workers in (1, 2):
            t0 = time.perf_counter()
            summary = run_campaign(path, out=Path(tmp) / f"w{workers}", workers=workers,
                                   progress=False)
            walls[workers] = time.perf_counter() - t0
            per_run[workers], per_cpu[workers] = _run_times(Path(tmp) / f"w{workers}")
            assert summary.failed == 0, summary.counts
        same = (Path(tmp) / "w1" / "results.csv").read_bytes() == \
            (Path(tmp) / "w2" / "results.csv").read_bytes()
    eff = walls[1] / (2 * walls[2])
    lines = [f"## 5. Campaign throughput ({runs} runs of {stop:g} s, local process pool)", "",
             f"Load average before: {', '.join(f'{x:.2f}' for x in load)}.", "",
             "| workers | wall [s] | runs / min | speed-up | mean run wall [s] | mean run CPU "
             "[s] | busy share |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for w in (1, 2):
        mean, mcpu = sum(per_run[w]) / runs, sum(per_cpu[w]) / runs
        busy = sum(per_run[w]) / (w * walls[w])
        lines.append(f"| {w} | {walls[w]:.2f} | {60 * runs / walls[w]:.1f} | "
                     f"{walls[1] / walls[w]:.2f} | {mean:.3f} | {mcpu:.3f} | {busy:.2f} |")
    # What the pool would reach on free CPUs: the runs' own CPU time stays put when the
    # machine is shared, while their wall time stretches.
    t1 = walls[1] - sum(per_run[1]) + sum(per_cpu[1])
    t2 = walls[2] - (sum(per_run[2]) - sum(per_cpu[2])) / 2
    ideal = t1 / (2 * t2)
    lines += ["", f"**Parallel efficiency T1 / (2 T2) = {eff:.2f}**; tables identical at 1 and "
              f"2 workers: {same}. Wall includes spawning the pool and checking the scenario; "
              "busy share = time inside runs / (workers x wall). When the mean run wall grows "
              "with the workers while its CPU time does not, the CPUs were shared with other "
              "processes (see the load average); with each run's wall replaced by its CPU "
              f"time the efficiency would be {ideal:.2f}."]
    return lines


def memory_child(runs: int, stop: float) -> dict:
    """In this (fresh) process: ``runs`` sequential campaign runs, RSS along the way."""
    from ftcosim.campaign.campaign import load_campaign
    from ftcosim.campaign.folder import prepare as _prepare
    from ftcosim.campaign.metrics import RunTask, execute_run

    samples = {}
    with tempfile.TemporaryDirectory() as tmp:
        c = load_campaign(_campaign_file(Path(tmp), runs, stop))
        scenario, limits, _files = _prepare(c, Path(tmp) / "out")
        samples[0] = rss_mb()
        failed: list[str] = []
        for k, r in enumerate(c.runs, start=1):
            row = execute_run(RunTask(r.id, r.index, scenario, r.sets, c.metrics, limits))
            if row["status"] == "failed":
                failed.append(f"run {k} ({r.values}): {row['error']}")
            if k in (1, 10, runs // 4, runs // 2, 3 * runs // 4, runs):
                samples[k] = rss_mb()
    return {"samples": samples, "failed": failed}


def section_memory(runs: int, stop: float) -> list[str]:
    cmd = [sys.executable, __file__, "--memory-child", str(runs), "--stop", str(stop)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode != 0:
        return ["## 6. Memory growth", "", f"child failed: {proc.stderr[-500:]}"]
    out = json.loads(proc.stdout.splitlines()[-1])
    s = {int(k): v for k, v in out["samples"].items()}
    first = s[1]
    warm = s.get(10, first)
    growth, after_warm = s[runs] - first, s[runs] - warm
    lines = [f"## 6. Memory growth over {runs} sequential runs in one process "
             f"({stop:g} s each, paper loop, in-process executor)", "",
             "| after run | RSS [MB] |", "|---:|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in sorted(s.items())]
    verdict = "yes" if growth < MEMORY_GOAL_MB else "**no**"
    lines += ["", f"**Growth from run 1 to run {runs}: {growth:.1f} MB** (goal < "
              f"{MEMORY_GOAL_MB:g} MB: {verdict}); from run 10: {after_warm:.1f} MB, "
              f"{1024 * after_warm / max(1, runs - 10):.0f} kB per run. Failed runs: "
              f"{len(out['failed'])}."]
    lines += [f"- {text}" for text in out["failed"][:5]]
    return lines


def section_reproduce(stop: float) -> list[str]:
    from ftcosim.paper.reproduce import reproduce

    runs: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        reproduce(Path(tmp), jobs=2, stop=stop if stop != 20.0 else None, log=runs.append)
        wall = time.perf_counter() - t0
    each = [float(r.rsplit(" in ", 1)[1].split()[0]) for r in runs if ": completed in " in r]
    serial = sum(each)
    return [f"## 7. `ftcosim reproduce` (five {stop:g} s cases, 2 processes)", "",
            "| quantity | value |", "|---|---:|",
            f"| wall, FMUs already built, reports and figures included [s] | {wall:.2f} |",
            f"| sum of the five runs' wall times [s] | {serial:.2f} |",
            f"| speed-up from the two processes | {serial / wall:.2f} |",
            f"| goal | <= 15 s: {'met' if wall <= 15.0 else 'not met'} |"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=20.0,
                        help="horizon of the paper runs of sections 2-4 [s] (default 20)")
    parser.add_argument("--steps", type=int, default=2000, help="timed doSteps per FMU")
    parser.add_argument("--campaign-runs", type=int, default=12)
    parser.add_argument("--campaign-stop", type=float, default=2.0)
    parser.add_argument("--memory-runs", type=int, default=200)
    parser.add_argument("--memory-stop", type=float, default=0.2)
    parser.add_argument("--skip", nargs="+", choices=SECTIONS, default=[])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "benchmarks" / "RESULTS.md",
                        help="report (default: out/benchmarks/RESULTS.md; the committed "
                             "copy is benchmarks/RESULTS.md, written with --update)")
    parser.add_argument("--update", action="store_true",
                        help="write the tracked benchmarks/RESULTS.md (instead of --out)")
    parser.add_argument("--callgrind", action="store_true",
                        help="section 0: instructions per step by callgrind (about 1 min)")
    parser.add_argument("--before", metavar="REV",
                        help="section 0: also a before/after table against this git revision "
                             "(its ftcosim package, extracted read-only with git archive)")
    parser.add_argument("--memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.memory_child:
        print(json.dumps(memory_child(args.memory_child, args.stop)))
        return 0
    started = time.strftime("%Y-%m-%d %H:%M %Z")
    load = os.getloadavg()
    t_all = time.perf_counter()
    parts: list[list[str]] = []
    ours = math.nan
    for name in SECTIONS:
        if name in args.skip:
            continue
        print(f"running {name} ...", file=sys.stderr, flush=True)
        if name == "speed":
            sub, _data = speed.run_sections(list(speed.SECTIONS), None, 3, args.callgrind, 2)
            if args.before:
                import compare_before_after

                with tempfile.TemporaryDirectory() as tree:
                    compare_before_after._tree_of(args.before, Path(tree))
                    lines, _ = speed.section_before_after(
                        Path(tree), 3, True, 2, label=f"git {args.before} (its ftcosim package)")
                sub.insert(0, lines)
            parts.append(["## 0. Issue 10 (master speed): each goal met or NOT met", "",
                          "From `benchmarks/speed.py` (its own numbering below)."])
            parts += [[line.replace("## ", "### 0.", 1) if line.startswith("## ") else line
                       for line in p] for p in sub]
        elif name == "step":
            parts.append(section_step_cost(args.steps))
        elif name == "overhead":
            lines, ours = section_overhead(args.stop)
            parts.append(lines)
        elif name == "libcosim":
            if math.isnan(ours):
                ours = _plain_wall(args.stop)
            parts.append(section_libcosim(args.stop, ours))
        elif name == "monolithic":
            parts.append(section_monolithic(args.stop))
        elif name == "campaign":
            parts.append(section_campaign(args.campaign_runs, args.campaign_stop))
        elif name == "reproduce":
            parts.append(section_reproduce(args.stop))
        elif name == "me":
            parts.append(me_speed.section(args.stop, instructions=args.callgrind))
        else:
            parts.append(section_memory(args.memory_runs, args.memory_stop))
    head = ["# Benchmark results", "",
            f"Written by `benchmarks/run_all.py` on {started} in "
            f"{time.perf_counter() - t_all:.0f} s.", "",
            f"Machine: {step_cost.machine()}; load average at start "
            f"{', '.join(f'{x:.2f}' for x in load)} (other processes share the CPUs).", "",
            "Every figure below comes from this one invocation; compare ratios, not absolute "
            "times, across machines."]
    text = "\n\n".join("\n".join(p) for p in [head, *parts]) + "\n"
    if args.update:
        args.out = HERE / "RESULTS.md"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
