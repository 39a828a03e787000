#!/usr/bin/env python3
"""The paper loop as one Model Exchange system (issue 21, item 4): Table 2 of every case
through CVode, and the co-simulation (fixed and adaptive steps) against it.

For each of the five cases of Table 2, ``scenarios/paper_<mode>.toml`` runs twice: as the
co-simulation it is (Gauss-Seidel, h = 1 ms) and as one ME system (``interface = "me"``:
the four native FMUs' ME interfaces solved together by CVode Adams, rtol 1e-8, atol 1e-10:
scenarios/paper_me.toml's settings); F-FDSC also with adaptive steps (Jacobi, order-1
extrapolation, atol = rtol = 0.1, the fault times as event times). Reported: Table 2 of
both, the co-simulation's deviation from the ME run, right-hand-side evaluations and wall
times (measured here, on 2 processes; a shared machine inflates walls, not ratios).

    python benchmarks/me_accuracy.py [--stop 20] [--jobs 2] [--update]

``--update`` writes the section "Model Exchange reference" of docs/accuracy.md (between
its markers; ``python -m ftcosim.paper.accuracy`` keeps it).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ftcosim.paper.accuracy import ME_BEGIN, ME_END, SECTION_BEGIN  # noqa: E402
from ftcosim.paper.analysis import CASES, FAULT_WINDOWS, case_metrics  # noqa: E402

ME_KEYS = ('interface = "me"\nme_solver = "cvode-adams"\nme_rtol = 1e-8\nme_atol = 1e-10\n')
FAULT_TIMES = sorted({t for window in FAULT_WINDOWS for t in window})
ADAPTIVE_KEYS = ('step_control = "adaptive"\nalgorithm = "jacobi"\nextrapolation = 1\n'
                 f'atol = 0.1\nrtol = 0.1\nevent_times = {FAULT_TIMES!r}\n')
COLUMNS = ["plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]", "controller.e1[1]",
           "controller.e1[2]", "controller.b1[1]", "controller.b1[2]", "actuator.tau_sd[1]",
           "actuator.tau_sd[2]"]


def run_mono(mode: str, stop: float) -> dict:
    """The monolithic reference (the same model functions as one ODE, DOP853, rtol 1e-10),
    on the 1 ms grid, in the columns of a run."""
    from ftcosim.paper.monolithic import simulate

    t = time.perf_counter()
    rec = simulate(mode, t_end=stop, paper_eq50=True,
                   t_eval=np.arange(int(round(stop / 1e-3)) + 1) * 1e-3, rtol=1e-10,
                   atol=1e-12)
    wall = time.perf_counter() - t
    data = {"time": rec["t"]}
    for i in (1, 2):
        data[f"plant.q[{i}]"], data[f"plant.dq[{i}]"] = rec["q"][:, i - 1], rec["dq"][:, i - 1]
        data[f"controller.e1[{i}]"] = rec["e1"][:, i - 1]
        data[f"controller.b1[{i}]"] = rec["b1"]
        data[f"actuator.tau_sd[{i}]"] = rec["tau_sd"][:, i - 1]
    return {"mode": mode, "kind": "mono", "wall": wall, "data": data}


def run_one(job: tuple[str, str, str, float, str]) -> dict:
    mode, kind, stem, stop, folder = job
    if kind == "mono":
        return run_mono(mode, stop)
    import ftcosim

    keys = {"cs": "", "me": ME_KEYS, "adaptive": ADAPTIVE_KEYS}[kind]
    path = Path(folder) / f"{stem}_{kind}.toml"
    path.write_text(f'extends = "{(ROOT / "scenarios" / f"{stem}.toml").as_posix()}"\n'
                    f"[experiment]\nstop = {stop!r}\n{keys}", encoding="utf-8")
    t = time.perf_counter()
    res = ftcosim.run(path)
    wall = time.perf_counter() - t
    data = {c: np.array(res[c]) for c in COLUMNS}
    data["time"] = np.array(res["time"])
    out = {"mode": mode, "kind": kind, "wall": wall, "data": data}
    me = res.meta.get("model_exchange")
    if me:
        out["solver"] = next(iter(me.values()))
    if "step_control" in res.meta:
        out["step_control"] = res.meta["step_control"]
    return out


def metrics(r: dict):
    d = r["data"]
    u_m = (20.0, 10.0)  # the actuator's u_M defaults (paper_base sets none)
    return case_metrics(r["mode"], d["time"], (d["controller.e1[1]"], d["controller.e1[2]"]),
                        (d["controller.b1[1]"], d["controller.b1[2]"]),
                        (d["actuator.tau_sd[1]"], d["actuator.tau_sd[2]"]), u_m)


def deviation(a: dict, b: dict, names: list[str]) -> float:
    """max |a - b| over the points both have (b on a finer or equal grid)."""
    ta, tb = a["data"]["time"], b["data"]["time"]
    idx = np.clip(np.searchsorted(tb, ta - 1e-12), 0, len(tb) - 1)
    ok = np.abs(tb[idx] - ta) < 1e-9
    return max(float(np.max(np.abs(a["data"][n][ok] - b["data"][n][idx[ok]]))) for n in names)


NOTES = """### Reading the Model Exchange tables

- **The ME run reproduces the monolithic Table 2**: every entry agrees to 1e-4 rad or
  better (the largest gap: PD joint 1, 0.25799 against 0.25791), MB included, whose
  co-simulation is 4x off on joint 1. Two references built independently (the FMUs' C
  models with CVode in the master; the Python model functions with scipy's DOP853) agree,
  so neither carries an error of its own making into Table 2.
- **Trajectories**: ME - monolithic max abs(dq) is 5e-8 rad (Uncompensated) and 3e-7 rad
  (F-FDSC), the solvers' tolerances; F-DSC (7e-4), PD (3e-4) and MB (3e-2, the
  ill-conditioned case above) differ by more while their Table 2 entries still agree to
  1e-4; why is not analysed yet.
- **The co-simulation's error is the same against either reference**: CS - ME equals the
  GS column of the monolithic table above (2.68e-4 and 2.13e-4 rad): the zero-order hold
  of the torque at h = 1 ms.
- **Cost**: the ME run makes 3 to 23 right-hand-side and 2.6 to 13 event-indicator
  evaluations per millisecond (Adams steps are bounded by the loop's fast mode); its wall
  is 7x to 60x the co-simulation's and 4x to 11x below the monolithic Python model's
  (PD excepted: 2.2x above). Adaptive co-simulation (tolerance 0.1) brings the error
  against the ME run from 2.1e-4 to 1.4e-4 rad with 1.6x the FMU doSteps.
"""


def report(runs: list[dict], stop: float, took: float) -> list[str]:
    by = {(r["mode"], r["kind"]): r for r in runs}
    lines = [ME_BEGIN, "## Model Exchange reference: the paper loop as one ME system", "",
             "Generated by `python benchmarks/me_accuracy.py --update`. The four native FMUs' "
             "Model Exchange interfaces solved as one ODE (1036 states, 12 event indicators) "
             "by SUNDIALS CVode (Adams, rtol 1e-8, atol 1e-10) inside the master "
             "(`scenarios/paper_me.toml` for F-FDSC, `interface = \"me\"` on each case); "
             f"the disturbance a function of time inside the ODE; t in [0, {stop:g}] s. "
             "A reference built from the FMUs themselves, with a third-party solver, "
             "beside the monolithic run above (which shares the Python model functions). "
             f"Generation took {took:.0f} s on 2 processes of a shared 2-core machine.", "",
             "### Table 2 through CVode", "",
             "max abs(e1_i) in the fault windows [rad] of the ME run, the monolithic run and "
             "the co-simulation (Gauss-Seidel, h = 1 ms); max abs(dq) [rad]: the largest "
             "deviation of q from the ME run on the 1 ms grid.", "",
             "| case | joint | ME | monolithic | CS | ME - monolithic, max abs(dq) | "
             "CS - ME, max abs(dq) | ME RHS / event-indicator evaluations | ME wall [s] | "
             "monolithic wall [s] | CS wall [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _stem, mode, label in CASES:
        me, cs, mono = by.get((mode, "me")), by.get((mode, "cs")), by.get((mode, "mono"))
        if me is None or cs is None or mono is None:
            continue
        m, c, r = metrics(me), metrics(cs), metrics(mono)
        q = ["plant.q[1]", "plant.q[2]"]
        dq_cs, dq_mono = deviation(cs, me, q), deviation(mono, me, q)
        s = me["solver"]
        for j in (0, 1):
            tail = (f"{dq_mono:.2e} | {dq_cs:.2e} | {s['rhs_evaluations']} / "
                    f"{s['root_evaluations']} | {me['wall']:.1f} | {mono['wall']:.1f} | "
                    f"{cs['wall']:.1f} |") if j == 0 else "| | | | | |"
            lines.append(f"| {label if j == 0 else ''} | {j + 1} | {m.fault_max[j]:.5f} | "
                         f"{r.fault_max[j]:.5f} | {c.fault_max[j]:.5f} | {tail}")
    ff = [(k, by.get(("ffdsc", k))) for k in ("cs", "adaptive")]
    me = by.get(("ffdsc", "me"))
    if me is not None:
        lines += ["", "### F-FDSC: co-simulation against the ME run", "",
                  "| run | max abs(dq) [rad] | max abs(d dq) [rad/s] | max abs(d e1) [rad] | "
                  "FMU doSteps / RHS evaluations | wall [s] |", "|---|---|---|---|---|---|"]
        s = me["solver"]
        lines.append(f"| ME, CVode Adams rtol 1e-8 | (reference) | | | "
                     f"{s['rhs_evaluations']} RHS + {s['root_evaluations']} indicator "
                     f"evaluations, {s['steps']} steps | {me['wall']:.1f} |")
        for kind, r in ff:
            if r is None:
                continue
            sc = r.get("step_control", {})
            steps = sc.get("fmu_do_steps", f"{len(r['data']['time']) - 1} x 4")
            label = ("co-simulation, fixed h = 1 ms (Gauss-Seidel)" if kind == "cs" else
                     "co-simulation, adaptive (Jacobi, order 1, tol 0.1; "
                     f"{sc.get('accepted_steps')} steps, {sc.get('rejected_steps')} rejected)")
            lines.append(
                f"| {label} | {deviation(r, me, ['plant.q[1]', 'plant.q[2]']):.2e} | "
                f"{deviation(r, me, ['plant.dq[1]', 'plant.dq[2]']):.2e} | "
                f"{deviation(r, me, ['controller.e1[1]', 'controller.e1[2]']):.2e} | "
                f"{steps} | {r['wall']:.1f} |")
    lines += ["", NOTES.rstrip("\n"), "", ME_END]
    return lines


def update_docs(lines: list[str]) -> None:
    md = ROOT / "docs" / "accuracy.md"
    text = md.read_text(encoding="utf-8")
    if ME_BEGIN in text:
        head, rest = text.split(ME_BEGIN, 1)
        tail = rest.split(ME_END, 1)[1].lstrip("\n") if ME_END in rest else ""
    elif SECTION_BEGIN in text:
        head, tail = text.split(SECTION_BEGIN, 1)
        tail = SECTION_BEGIN + tail
    else:
        head, tail = text.rstrip("\n") + "\n\n", ""
    md.write_text(head + "\n".join(lines) + "\n\n" + tail, encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--update", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ftcosim-me-accuracy-") as folder:
        jobs = [(mode, kind, stem, args.stop, folder) for stem, mode, _l in CASES
                for kind in ("me", "mono", "cs")] + [("ffdsc", "adaptive", "paper_ffdsc",
                                                       args.stop, folder)]
        with ProcessPoolExecutor(args.jobs) as pool:
            runs = list(pool.map(run_one, jobs))
    lines = report(runs, args.stop, time.perf_counter() - t0)
    print("\n".join(lines))
    if args.update:
        update_docs(lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
