"""Co-simulation accuracy against the monolithic reference: writes docs/accuracy.md.

For each Table 2 case the four FMUs run in the master at several communication steps
(Gauss-Seidel, and Jacobi at 1 ms), the same closed loop runs as one ODE in
``ftcosim.paper.monolithic`` (solve_ivp, DOP853, rtol 1e-10), and the trajectories are
compared on each run's own grid t_k = k h. Run ``python -m ftcosim.paper.accuracy``.
The last section (extrapolation, adaptive steps) alone: ``--section step-control``.
"""
from __future__ import annotations

import argparse
import math
import multiprocessing
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ftcosim.master import read_csv
from ftcosim.paper.analysis import CASES, PAPER_TABLE2, case_metrics
from ftcosim.paper.casedata import U_M, case_data
from ftcosim.paper.reproduce import PLANT_MODELS, SCENARIOS_DIR

__all__ = ["STEPS", "main", "step_control_section"]

STEPS = (10e-3, 5e-3, 2e-3, 1e-3, 0.5e-3)
GRID = 0.5e-3  # the monolithic grid holds every co-simulation grid above
CHUNK = 0.05  # [s] dense-output chunk of the monolithic run at the step-control points
ROOT = SCENARIOS_DIR.parent


def _cosim(stem: str, h: float, algorithm: str, out: str, stop: float) -> str:
    from ftcosim.master import run

    folder = Path(out) / f"{stem}_{algorithm}_{h * 1e3:g}ms"
    result = run(SCENARIOS_DIR / f"{stem}.toml", out=folder, step=h, stop=stop,
                 algorithm=algorithm, sets=PLANT_MODELS["printed"])
    return str(result.csv_path)


def _mono(mode: str, stop: float, rtol: float = 1e-10) -> dict[str, np.ndarray]:
    from ftcosim.paper.monolithic import simulate

    n = int(round(stop / GRID))
    rec = simulate(mode, t_end=stop, paper_eq50=True, t_eval=np.arange(n + 1) * GRID,
                   rtol=rtol, atol=rtol * 1e-2)
    return {k: rec[k] for k in ("t", "q", "dq", "e1", "b1", "tau_sd")}


def _mono_at(mode: str, stop: float, times: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """The monolithic q at arbitrary ``times`` (sorted, in [0, stop]): DOP853 dense output.

    Integrated in chunks of CHUNK s (piecewise across the fault switching times, as
    ``monolithic.simulate``) so that the dense output of the 1036 states stays small.
    """
    from scipy.integrate import solve_ivp

    from ftcosim.paper.monolithic import Loop

    loop = Loop(mode, True)
    y = loop.initial(0.0)
    out = np.full((len(times), 2), np.nan)
    out[times == 0.0] = y[0:2]
    edges = loop.switch_times(0.0, stop)
    for a, b in zip(edges, edges[1:]):
        loop.select_window(0.5 * (a + b))
        n = max(1, math.ceil((b - a) / CHUNK - 1e-9))
        cuts = [a + (b - a) * i / n for i in range(n)] + [b]
        for ca, cb in zip(cuts, cuts[1:]):
            sol = solve_ivp(loop.rhs, (ca, cb), y, method="DOP853", rtol=rtol,
                            atol=rtol * 1e-2, dense_output=True)
            if sol.status != 0:
                raise RuntimeError(f"solve_ivp failed on [{ca}, {cb}]: {sol.message}")
            sel = np.nonzero((times > ca) & (times <= cb))[0]
            if len(sel):
                out[sel] = sol.sol(times[sel])[0:2].T
            y = sol.y[:, -1]
    if not np.all(np.isfinite(out)):
        raise FloatingPointError(f"{mode}: monolithic q not finite at some requested time")
    return out


def _errors(cs: dict[str, np.ndarray], mono: dict[str, np.ndarray], dq_cs: np.ndarray
            ) -> tuple[float, float]:
    idx = np.rint(cs["t"] / GRID).astype(int)
    dq = float(np.max(np.abs(np.column_stack([cs["q1"], cs["q2"]]) - mono["q"][idx])))
    ddq = float(np.max(np.abs(dq_cs - mono["dq"][idx])))
    return dq, ddq


def _read_dq(csv: str) -> np.ndarray:
    data = read_csv(csv)
    return np.column_stack([data["plant.dq[1]"], data["plant.dq[2]"]])


def _metrics(mode: str, d: dict[str, np.ndarray]):
    return case_metrics(mode, d["t"], (d["e11"], d["e12"]), (d["b11"], d["b12"]),
                        (d["tau_sd1"], d["tau_sd2"]), U_M)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "accuracy")
    parser.add_argument("--stop", type=float, default=20.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--section", choices=("all", "step-control"), default="all",
                        help="step-control: regenerate only the step-control section "
                             "(about 15 min), keeping the rest of accuracy.md")
    args = parser.parse_args(argv)
    if args.section == "step-control":
        return _only_step_control(args.out / "accuracy.md", args.work, args.stop)
    t_start = time.perf_counter()
    jobs = [(stem, h, "gauss-seidel") for stem, _m, _l in CASES for h in STEPS]
    jobs += [(stem, 1e-3, "jacobi") for stem, _m, _l in CASES]
    # Spawned, not forked: the parent may hold FMU libraries and their threads.
    with ProcessPoolExecutor(max_workers=args.jobs,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        monos = {mode: pool.submit(_mono, mode, args.stop) for _s, mode, _l in CASES}
        # The same monolithic run at a looser tolerance: how well-conditioned each case is.
        loose = {mode: pool.submit(_mono, mode, args.stop, 1e-8) for _s, mode, _l in CASES}
        csvs = {(s, h, a): pool.submit(_cosim, s, h, a, str(args.work), args.stop)
                for s, h, a in jobs}
        monos = {k: f.result() for k, f in monos.items()}
        loose = {k: f.result() for k, f in loose.items()}
        csvs = {k: f.result() for k, f in csvs.items()}
    wall = time.perf_counter() - t_start

    lines = [
        "# Co-simulation accuracy against the monolithic reference",
        "",
        "Generated by `python -m ftcosim.paper.accuracy` (do not edit by hand). "
        "The four FMUs run in",
        "the ftcosim master; the monolithic reference integrates the same model functions as",
        "one ODE with scipy `solve_ivp` (DOP853, rtol 1e-10, atol 1e-12, piecewise across the",
        "fault switching times). Plant: eq. 50 as printed, as in the paper scenarios;",
        f"t in [0, {args.stop:g}] s. Errors are the maximum over each run's own grid t_k = k h.",
        f"Machine: {platform.machine()}, Python {platform.python_version()}; "
        f"generation took {wall:.0f} s.",
        "",
        "## Trajectory error against the monolithic run (Gauss-Seidel)",
        "",
        "| case | h [ms] | max abs(dq) [rad] | max abs(d dq) [rad/s] | observed order (q) |",
        "|---|---|---|---|---|",
    ]
    plot: dict[str, list[float]] = {}
    table_rows = []
    for stem, mode, label in CASES:
        prev = None
        for h in STEPS:
            csv = csvs[(stem, h, "gauss-seidel")]
            cs = case_data(csv)
            eq, edq = _errors(cs, monos[mode], _read_dq(csv))
            order = "" if prev is None else f"{math.log(prev[1] / eq) / math.log(prev[0] / h):.2f}"
            lines.append(f"| {label} | {h * 1e3:g} | {eq:.3e} | {edq:.3e} | {order} |")
            plot.setdefault(label, []).append(eq)
            prev = (h, eq)
        cs1 = case_data(csvs[(stem, 1e-3, "gauss-seidel")])
        csj = case_data(csvs[(stem, 1e-3, "jacobi")])
        ej, _ = _errors(csj, monos[mode], _read_dq(csvs[(stem, 1e-3, "jacobi")]))
        mono = monos[mode]
        mono_d = {"t": mono["t"], "e11": mono["e1"][:, 0], "e12": mono["e1"][:, 1],
                  "b11": mono["b1"], "b12": mono["b1"], "tau_sd1": mono["tau_sd"][:, 0],
                  "tau_sd2": mono["tau_sd"][:, 1]}
        m_gs, m_j, m_mono = _metrics(mode, cs1), _metrics(mode, csj), _metrics(mode, mono_d)
        table_rows.append((label, mode, m_gs, m_j, m_mono, plot[label][3], ej))
    lines += [
        "",
        "## Table 2 entries: co-simulation (h = 1 ms) against the monolithic run",
        "",
        "| case | joint | monolithic | GS | GS rel. diff | Jacobi | Jacobi rel. diff | paper | "
        "max abs(dq) GS | max abs(dq) Jacobi |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, mode, m_gs, m_j, m_mono, eq_gs, eq_j in table_rows:
        for i in range(2):
            ref = m_mono.fault_max[i]
            lines.append(
                f"| {label} | {i + 1} | {ref:.5f} | {m_gs.fault_max[i]:.5f} | "
                f"{(m_gs.fault_max[i] - ref) / ref:+.2%} | {m_j.fault_max[i]:.5f} | "
                f"{(m_j.fault_max[i] - ref) / ref:+.2%} | {PAPER_TABLE2[mode][i]:.4f} | "
                f"{eq_gs:.2e} | {eq_j:.2e} |")
    lines += [
        "",
        "## How well-conditioned each case is",
        "",
        "The monolithic run itself at rtol 1e-8 against rtol 1e-10: a case whose trajectory",
        "moves by more than the co-simulation error under such a perturbation cannot be",
        "reproduced more closely by any co-simulation step.",
        "",
        "| case | max abs(dq), rtol 1e-8 vs 1e-10 [rad] | first t with abs(dq) > 1e-6 [s] |",
        "|---|---|---|",
    ]
    for _stem, mode, label in CASES:
        d = np.max(np.abs(loose[mode]["q"] - monos[mode]["q"]), axis=1)
        first = monos[mode]["t"][np.argmax(d > 1e-6)] if np.any(d > 1e-6) else math.nan
        lines.append(f"| {label} | {float(np.max(d)):.2e} | "
                     + ("-" if math.isnan(first) else f"{first:.3f}") + " |")
    lines += ["", NOTES, ""]
    args.out.mkdir(parents=True, exist_ok=True)
    _plot(plot, args.out / "accuracy.png")
    lines += ["![max abs(dq) against h](accuracy.png)", ""]
    lines += kept_me_section(args.out / "accuracy.md")
    lines += step_control_section(args.work, args.stop)
    (args.out / "accuracy.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


NOTES = """## Reading the tables

- **Gauss-Seidel at h = 1 ms meets the goal for four of the five cases**: every Table 2
  entry of Uncompensated, F-DSC, F-FDSC and PD is within 0.1 % of the monolithic value and
  max abs(dq) stays below 1e-3 rad. Why it is this close: in the master's order (reference,
  actuator, plant, controller) the plant integrates with the torque of v(t_k) and the
  controller then integrates its states over [t_k, t_k+1] with the measurement q(t_k+1) it
  has just received, so the only coupling error is the zero-order hold of the torque.
- **The error is not a clean power of h**: the loops have a fast mode (a few hundred rad/s,
  see docs/paper-notes.md), so h = 10 ms is unstable for the network modes (errors of
  radians and more), h = 5 ms is marginal, and from 2 ms on the error falls roughly with h
  (order about 1, the zero-order hold). Where the observed order exceeds 2 the coarser
  step was outside the asymptotic range.
- **MB does not converge to the monolithic run, and cannot**: its trajectory is
  ill-conditioned. At the first fault (t = 5 s) joint 2's actuator is driven from one
  saturation limit to the other within a few milliseconds (v reaches about 350 N.m, where
  p_SD is nearly 0 and the e3 loop has almost no gain), and the switching instants of that
  bang-bang phase amplify any perturbation: the monolithic run at two solver tolerances
  already differs by the amount in the table above, as much as the co-simulation does.
  MB's Table 2 entries therefore carry a spread of tens of percent (e11 from 0.0175 to
  0.025 across solvers and steps) that no step size removes.
- **Jacobi at 1 ms is much worse** for the backstepping modes: every component sees only
  t_k values, so the controller works with q one step late and the plant with a torque two
  exchanges old; the fast mode loses its damping (the same effect docs/paper-notes.md
  measured in a loop with that delay). PD, which has no fast inner loop, is insensitive.
"""


def _only_step_control(md: Path, work: Path, stop: float) -> int:
    """Replace (or append) the step-control section of ``md``; the rest stays as it is."""
    text = md.read_text(encoding="utf-8") if md.is_file() else ""
    head = text.split(SECTION_BEGIN)[0].rstrip("\n") + "\n\n"
    lines = step_control_section(work, stop)
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(head + "\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    return 0


def _plot(errors: dict[str, list[float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    hs = np.array(STEPS) * 1e3
    for label, errs in errors.items():
        ax.loglog(hs, errs, "o-", label=label)
    ax.loglog(hs, errors[next(iter(errors))][0] * (hs / hs[0]), "k:", label="order 1")
    ax.set_xlabel("communication step h [ms]")
    ax.set_ylabel("max |q_cosim - q_monolithic| [rad]")
    ax.set_title("Co-simulation (Gauss-Seidel) against the monolithic run")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)



# ---- step control (docs/accuracy.md, section "Step control") ------------------------------
SECTION_BEGIN = "<!-- step-control section: generated by python -m ftcosim.paper.accuracy -->"
#: The section benchmarks/me_accuracy.py writes (before the step-control one): kept as is.
ME_BEGIN = "<!-- model-exchange section: generated by python benchmarks/me_accuracy.py -->"
ME_END = "<!-- end of the model-exchange section -->"


def kept_me_section(md: Path) -> list[str]:
    """The lines of ``md``'s Model Exchange section (with its markers), if it has one."""
    text = md.read_text(encoding="utf-8") if md.is_file() else ""
    if ME_BEGIN not in text or ME_END not in text:
        return []
    body = text.split(ME_BEGIN, 1)[1].split(ME_END, 1)[0]
    return [ME_BEGIN, *body.strip("\n").split("\n"), ME_END, ""]
#: Fixed Jacobi steps [s] (each divides the 20 s run) and extrapolation orders.
JACOBI_STEPS = (1e-3, 0.8e-3, 0.5e-3, 0.25e-3)
#: Adaptive runs: (algorithm, extrapolation order, atol = rtol).
ADAPTIVE = (("jacobi", 1, 3e-1), ("jacobi", 1, 1e-1), ("jacobi", 1, 3e-2),
            ("gauss-seidel", 0, 1.0), ("gauss-seidel", 0, 3e-1), ("gauss-seidel", 0, 1e-1))
GOAL = 1e-3  # [rad] max abs(dq) the issue asks for


def _step_runs() -> list[tuple[str, str, int, float, str]]:
    """(label, algorithm, order, step or tolerance, control) of every run of a case."""
    runs = [("fixed GS", "gauss-seidel", 0, 1e-3, "fixed")]
    runs += [(f"fixed Jacobi, order {p}", "jacobi", p, h, "fixed")
             for p in (0, 1, 2) for h in JACOBI_STEPS]
    runs += [(f"adaptive {'Jacobi' if a == 'jacobi' else 'GS'}, order {p}", a, p, tol,
              "adaptive") for a, p, tol in ADAPTIVE]
    return runs


def _step_scenario(folder: Path, stem: str, algorithm: str, order: int, value: float,
                   control: str, stop: float, event_times: list[float]) -> Path:
    """A scenario extending scenarios/<stem>.toml with the run's [experiment] keys."""
    lines = [f'extends = "{(SCENARIOS_DIR / f"{stem}.toml").as_posix()}"', "[experiment]",
             f'algorithm = "{algorithm}"', f"stop = {stop!r}", f"extrapolation = {order}"]
    if control == "adaptive":
        lines += ["step = 1e-3", 'step_control = "adaptive"', f"atol = {value!r}",
                  f"rtol = {value!r}", f"event_times = {event_times!r}"]
    else:
        lines.append(f"step = {value!r}")
    lines += ["[record]", 'variables = ["plant.q"]']
    path = folder / f"{stem}_{algorithm}_{control}_{order}_{value:g}.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def step_control_section(work: Path, stop: float) -> list[str]:
    """Runs every case through _step_runs (one process, one run at a time: the wall times
    are comparable) and returns the section's Markdown lines."""
    from ftcosim.master import run
    from ftcosim.paper.monolithic import Loop

    folder = work / "step_control"
    folder.mkdir(parents=True, exist_ok=True)
    event_times = [t for t in Loop("ffdsc").switch_times(0.0, stop) if 0.0 < t < stop]
    t_start = time.perf_counter()
    rows: dict[str, list[dict[str, object]]] = {}
    for stem, mode, label in CASES:
        results = []
        for name, algorithm, order, value, control in _step_runs():
            path = _step_scenario(folder, stem, algorithm, order, value, control, stop,
                                  event_times)
            wall = time.perf_counter()
            try:
                res = run(path, sets=PLANT_MODELS["printed"])
                failed = None
            except Exception as exc:  # noqa: BLE001 - a diverging run is a row, not a stop
                res, failed = getattr(exc, "result", None), str(exc).split(";")[0]
            wall = time.perf_counter() - wall
            sc = res.meta.get("step_control", {}) if res is not None else {}
            n = len(res.data) - 1 if res is not None else 0
            results.append(dict(name=name, control=control, value=value, res=res,
                                failed=failed, wall=wall,
                                do_steps=sc.get("fmu_do_steps", 4 * n),
                                accepted=sc.get("accepted_steps", n),
                                rejected=sc.get("rejected_steps", 0),
                                mean=sc.get("mean_step_s", value)))
        times = np.unique(np.concatenate([r["res"].data["time"] for r in results
                                          if r["res"] is not None]))
        ref = _mono_at(mode, stop, times)
        for r in results:
            res = r.pop("res")
            if res is None or r["failed"]:
                r["err"] = math.inf
                continue
            d = res.data
            q = np.column_stack([d["plant.q[1]"], d["plant.q[2]"]])
            r["err"] = float(np.max(np.abs(q - ref[np.searchsorted(times, d["time"])])))
        rows[label] = results
    wall = time.perf_counter() - t_start
    return _step_lines(rows, stop, wall)


def _best(results: list[dict[str, object]], prefix: str) -> dict[str, object] | None:
    ok = [r for r in results if str(r["name"]).startswith(prefix) and r["err"] <= GOAL]
    return min(ok, key=lambda r: r["do_steps"]) if ok else None


def _step_lines(rows: dict[str, list[dict[str, object]]], stop: float,
                wall: float) -> list[str]:
    lines = [
        SECTION_BEGIN,
        "## Step control: extrapolation and adaptive steps on the paper loop",
        "",
        "Regenerate this section alone (about 15 min; the rest of the file is kept) with",
        "`python -m ftcosim.paper.accuracy --section step-control`. Each Table 2 case",
        f"(`scenarios/paper_<mode>.toml`, eq. 50 as printed, t in [0, {stop:g}] s) runs through "
        "the master",
        "with fixed Gauss-Seidel (h = 1 ms), fixed Jacobi with extrapolation orders 0, 1, 2 at",
        "four steps, and adaptive steps (docs/scenarios.md, \"Step control, extrapolation and",
        "rates\"): Jacobi with order 1 and GS with order 0, atol = rtol as given, min_step",
        "1/64 ms, max_step 16 ms, the fault switching times as `event_times`. The monolithic",
        "reference is computed once per case (DOP853, rtol 1e-10, dense output at every",
        "co-simulation time of every run); max abs(dq) is over every accepted point. FMU",
        "doSteps count every doStep call of the four FMUs, rejected steps included; the wall",
        "time is one run at a time in one process on a shared 2-core machine (indicative",
        "only; the adaptive and extrapolating runs use the master's reference loop, the fixed",
        f"order-0 runs its compiled loop). Generation took {wall:.0f} s.",
        "",
        "| case | master | h [ms] or atol = rtol | max abs(dq) [rad] | FMU doSteps | "
        "accepted / rejected | mean step [ms] | wall [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, results in rows.items():
        for r in results:
            value = f"{r['value'] * 1e3:g}" if r["control"] == "fixed" else f"{r['value']:g}"
            err = "failed" if r["failed"] else f"{r['err']:.2e}"
            mean = f"{r['mean'] * 1e3:.3f}" if r["mean"] else "-"
            lines.append(f"| {label} | {r['name']} | {value} | {err} | {r['do_steps']} | "
                         f"{r['accepted']} / {r['rejected']} | {mean} | {r['wall']:.2f} |")
    lines += ["", f"### Fewest FMU doSteps for max abs(dq) <= {GOAL:g} rad", "",
              "| case | fixed Jacobi (best) | adaptive Jacobi (best) | adaptive GS (best) | "
              "fixed GS 1 ms |", "|---|---|---|---|---|"]
    verdict = ""
    for label, results in rows.items():
        cells = []
        for prefix in ("fixed Jacobi", "adaptive Jacobi", "adaptive GS", "fixed GS"):
            b = _best(results, prefix)
            cells.append("none" if b is None else
                         f"{b['do_steps']} ({b['name'].split(', ')[-1]}, "
                         + (f"h = {b['value'] * 1e3:g} ms" if b["control"] == "fixed"
                            else f"tol {b['value']:g}") + f"; {b['err']:.1e})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
        if label == "F-FDSC":
            fj, aj, ags = (_best(results, p) for p in
                           ("fixed Jacobi", "adaptive Jacobi", "adaptive GS"))
            verdict = _verdict(fj, aj, ags)
    lines += ["", verdict, "", STEP_NOTES, ""]
    return lines


def _verdict(fj: dict[str, object] | None, aj: dict[str, object] | None,
             ags: dict[str, object] | None) -> str:
    if fj is None:
        return "**F-FDSC:** no fixed Jacobi run meets the goal."
    parts = [f"**F-FDSC, the issue's goal** (adaptive fewer FMU doSteps than the best fixed "
             f"Jacobi step with max abs(dq) <= {GOAL:g} rad, here {fj['do_steps']}):"]
    for name, best in (("adaptive Jacobi", aj), ("adaptive GS", ags)):
        if best is None:
            parts.append(f"{name}: no tolerance met the error goal;")
        else:
            met = "met" if best["do_steps"] < fj["do_steps"] else "not met"
            parts.append(f"{name} {met} ({best['do_steps']} doSteps, "
                         f"{best['do_steps'] / fj['do_steps']:.2f} of fixed Jacobi);")
    return " ".join(parts).rstrip(";") + "."


STEP_NOTES = """### Reading the step-control table

The numbers quoted here are those of the run above (regenerating may move them slightly).

- **Extrapolation is what makes fixed-step Jacobi usable.** With a hold (order 0) Jacobi
  needs h = 0.25 ms on F-FDSC and F-DSC for 1e-3 rad; with order 1 (the step-average of
  the line through the producer's last two points) it meets it at 0.8 ms on F-FDSC, 1 ms
  on F-DSC and 0.5 ms on Uncompensated. Order 2 is no better than order 1 on this loop
  (much worse on PD from 0.5 ms up): a parabola through three points amplifies the fast
  oscillation of the coupled torques.
- **Adaptive Jacobi (order 1)** needs fewer doSteps than the best fixed Jacobi step on
  Uncompensated (128132 against 160000) and F-DSC (70196 against 80000), but not on F-FDSC
  (118416 against 100000 at h = 0.8 ms) or PD (178304 against 160000). What holds it back:
  Jacobi's one-step delay excites an oscillation of the actuator torque (about 200 Hz,
  tenths of N.m, absent from the monolithic run and from Gauss-Seidel) that persists at
  steps well below the stability limit; the extrapolation-error estimate sees an
  unpredictable signal and keeps the mean step at 0.5 to 0.7 ms there, and every attempt to
  grow towards the stability limit costs a rejection (6 % of the steps on F-FDSC, 20 % on
  PD, a doStep of every FMU each). The fixed 0.8 ms step sits just below that limit
  (1 ms is off by 0.06 rad on F-FDSC), which a fixed-step user finds only by trying steps
  against a reference.
- **Adaptive Gauss-Seidel (order 0)** has one lagging connection to estimate (the
  controller's v into the actuator); at atol = rtol = 0.1 it meets 1e-3 rad on every case
  but MB with 0.17 (PD) to 0.66 (F-FDSC) of the best fixed Jacobi's doSteps and fewer than
  fixed Gauss-Seidel at 1 ms (65904 against 80000 on F-FDSC). atol = rtol = 1 is too loose
  (F-DSC off by 0.12 rad).
- **MB's rows measure little**: its trajectory is ill-conditioned (a perturbation of 1e-13
  moves e11 by 0.02 to 0.07 rad, see the README and the section above), so its errors
  against the monolithic run say nothing about the master; the adaptive runs take short
  steps (0.13 to 0.26 ms on average) through its bang-bang phases.
"""


if __name__ == "__main__":
    raise SystemExit(main())
