"""The tuning report: ``report.md``, ``convergence.png`` and ``sensitivity.png``."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ftcosim.tuning.evaluate import Evaluation, Evaluator, describe_infeasible
from ftcosim.tuning.spec import Tuning

__all__ = ["write_report", "CONVERGENCE", "SENSITIVITY"]

CONVERGENCE, SENSITIVITY = "convergence.png", "sensitivity.png"
_SEARCH = ("start", "search", "polish")


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.6g}"
    return str(x)


def _convergence(path: Path, t: Tuning, ev: Evaluator) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = [e for e in ev.history if e.phase in _SEARCH]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colours = {"start": "tab:green", "search": "tab:blue", "polish": "tab:orange"}
    best, line = math.inf, []
    for e in hist:
        if e.feasible:
            best = min(best, e.objective)
        line.append(best)
    for phase, colour in colours.items():
        xs = [e.number for e in hist if e.phase == phase and e.feasible]
        ys = [e.objective for e in hist if e.phase == phase and e.feasible]
        if xs:
            ax.scatter(xs, ys, s=12, color=colour, alpha=0.6, label=f"{phase} (feasible)")
    bad = [e for e in hist if not e.feasible]
    feasible = [e.objective for e in hist if e.feasible]
    if bad and feasible:
        top = max(feasible)
        ax.scatter([e.number for e in bad], [top] * len(bad), marker="x", color="tab:red",
                   s=18, label="infeasible (drawn at the top)")
    ax.step([e.number for e in hist], line, where="post", color="k", lw=1.5,
            label="best so far")
    if feasible and min(feasible) > 0 and max(feasible) / min(feasible) > 20:
        ax.set_yscale("log")
    what = "max relative error over the targets" if t.targets else \
        f"{t.over} of {t.metric} over the cases"
    ax.set_xlabel("evaluation (parameter point, in the optimiser's order)")
    ax.set_ylabel(f"objective: {what}")
    ax.set_title(f"{t.label}: convergence ({len(hist)} evaluations, {len(t.cases)} cases each)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sensitivity(path: Path, t: Tuning, ev: Evaluator, b: Evaluation) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(t.parameters)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    oat = [e for e in ev.history if e.phase == "sensitivity"]
    search = [e for e in ev.history if e.phase in _SEARCH and e.feasible]
    for k, p in enumerate(t.parameters):
        ax = axes[k // cols][k % cols]
        others = [q.name for q in t.parameters if q.name != p.name]
        line = sorted([e for e in oat if all(e.values[o] == b.values[o] for o in others)]
                      + [b], key=lambda e: _num(p, e.values[p.name]))
        xs = [_num(p, e.values[p.name]) for e in search]
        ax.scatter(xs, [e.objective for e in search], s=6, color="0.75",
                   label="every feasible evaluation")
        feas = [e for e in line if e.feasible]
        ax.plot([_num(p, e.values[p.name]) for e in feas], [e.objective for e in feas], "o-",
                color="tab:blue", ms=4, label="one at a time around the best")
        for e in line:
            if not e.feasible:
                ax.axvline(_num(p, e.values[p.name]), color="tab:red", lw=0.8, ls=":")
        ax.plot([_num(p, b.values[p.name])], [b.objective], "*", color="k", ms=11,
                label="best")
        # Linear x even for log-scale parameters: the profile spans a factor of about 1.2,
        # inside one decade, where a log axis would show no tick label at all.
        ax.ticklabel_format(axis="y", useOffset=False)
        if p.kind == "choice":
            ax.set_xticks(range(len(p.values)), [str(v) for v in p.values])
        if feas:  # zoom onto the profile: the scatter of the whole search would flatten it
            ys = [e.objective for e in feas]
            lo, hi = min(ys), max(ys)
            pad = 0.15 * (hi - lo) if hi > lo else 0.1 * abs(hi) + 1e-12
            ax.set_ylim(lo - pad, hi + pad)
            xl = [_num(p, e.values[p.name]) for e in line]
            if max(xl) > min(xl):
                padx = 0.2 * (max(xl) - min(xl))
                ax.set_xlim(min(xl) - padx, max(xl) + padx)
        ax.set_xlabel(p.name + (f" ({p.targets[0]})" if p.name != p.targets[0] else ""),
                      fontsize=8)
        ax.set_ylabel("objective", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=6, loc="best", framealpha=0.6)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle(f"{t.label}: objective around the best point, one parameter at a time "
                 f"(red dotted: infeasible)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _num(p: Any, v: Any) -> float:
    return float(p.values.index(v)) if p.kind == "choice" else float(v)


def _case_table(t: Tuning, cases: list[str], cols: list[str], evs: list[tuple[str, Evaluation]]
                ) -> list[str]:
    head = "| case | " + " | ".join(f"{c} ({label})" for c in cols for label, _ in evs) + " |"
    lines = [head, "|---|" + "---|" * (len(cols) * len(evs))]
    for i, name in enumerate(cases):
        cells = []
        for c in cols:
            for _label, e in evs:
                r = e.rows[i]
                cells.append("failed" if r["status"] == "failed" else _fmt(r[c]))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _targets_table(t: Tuning, ev: Evaluator, st: Evaluation | None,
                   b: Evaluation) -> list[str]:
    lines = ["| case | metric | target | start | start rel. error | best | best rel. error |",
             "|---|---|---|---|---|---|---|"]
    idx = {n: i for i, n in enumerate(t.cases)}
    for x in t.targets:
        def val(e: Evaluation | None, x: Any = x) -> tuple[str, str]:
            if e is None:
                return "-", "-"
            m = e.rows[idx[x.case]][x.metric]
            return f"{m:.4f}", f"{100 * abs(m / x.value - 1):.1f} %"
        s, sr = val(st)
        bb, br = val(b)
        lines.append(f"| {x.case} | {x.metric} | {x.value:g} | {s} | {sr} | {bb} | {br} |")
    return lines


def write_report(folder: Path, t: Tuning, ev: Evaluator, hv: Evaluator | None,
                 summary: Any) -> list[Path]:
    """Write the report into ``folder``; returns the files written."""
    b = ev.best()
    if b is None:
        return []
    st = next((e for e in ev.history if e.phase == "start"), None)
    paths = [folder / CONVERGENCE]
    _convergence(paths[0], t, ev)
    if any(e.phase == "sensitivity" for e in ev.history):
        paths.append(folder / SENSITIVITY)
        _sensitivity(paths[-1], t, ev, b)
    hist = [e for e in ev.history if e.phase in _SEARCH]
    calls = summary.calls or []
    runs = sum(c["runs"] for c in calls)
    wall = sum(c["wall_s"] for c in calls)
    cpu = sum(c["cpu_s"] for c in calls)
    slots = sum(c["wall_s"] * max(c["workers"], 1) for c in calls)
    ran = (f"{runs} runs simulated in {len(calls)} call{'s' if len(calls) != 1 else ''}: "
           f"{wall:.1f} s wall, {cpu:.1f} CPU-s in the runs, CPU use "
           f"{100 * cpu / slots:.0f} % of the workers" if calls and slots > 0 else
           "no run simulated")
    what = ("max relative error |ours / target - 1| over the targets" if t.targets and
            t.over == "max" else f"{t.over} over the targets of |ours / target - 1|"
            if t.targets else f"{t.over} of {t.metric} over the cases")
    lines = [f"# Tuning report: {t.label}", "", t.description, "",
             f"Cases: {len(t.cases)} ({', '.join(t.cases)}) from "
             f"`{t.source}`; base scenario `{Path(t.campaign.scenario).name}`"
             f"; experiment {t.campaign.experiment or 'of the scenario'}.",
             f"Objective: {what}. Constraints: "
             + ("; ".join(c.text() for c in t.constraints) or "none")
             + "; a failed run makes its point infeasible.",
             f"Optimiser: scipy differential_evolution (seed {t.seed}, popsize "
             f"{t.optimizer['popsize']}, deferred updating, one population per batch), "
             f"polish {t.optimizer['polish']} ({t.optimizer['polish_evaluations']} evaluations)."
             f" Budget: {t.evaluations} evaluations"
             + (f", {t.wall:g} s wall" if t.wall else "") + ".",
             "",
             f"Status: {summary.status}. Evaluations: {len(hist)} in the search "
             f"({sum(1 for e in hist if e.feasible)} feasible), "
             f"{sum(1 for e in ev.history if e.phase == 'sensitivity')} for the sensitivity"
             f"; runs in the table: {len(ev.cache)}; {ran}.",
             "", f"**Best objective: {_fmt(b.objective)}** (evaluation {b.number}, "
             f"{'feasible' if b.feasible else 'INFEASIBLE'})"
             + (f"; start point: {_fmt(st.objective)}" if st else "") + ".", "",
             "| parameter | targets | bounds | start | best |", "|---|---|---|---|---|"]
    for p in t.parameters:
        bounds = (f"{list(p.values)}" if p.kind == "choice" else
                  f"[{p.low:g}, {p.high:g}]{' log' if p.log else ''}")
        lines.append(f"| {p.name} | {', '.join(p.targets)} | {bounds} | "
                     f"{_fmt(st.values[p.name]) if st else '-'} | {_fmt(b.values[p.name])} |")
    lines += ["", f"Best point as a scenario: `{summary.folder.name}/best.toml` (extends the "
              "base scenario; a case's own settings go on with `--set`).", ""]
    if t.targets:
        lines += ["## Targets", ""] + _targets_table(t, ev, st, b) + [""]
    cols = list(dict.fromkeys(([t.metric] if t.metric else []) +
                              [c.metric for c in t.constraints] +
                              [x.metric for x in t.targets]))
    evs = ([("start", st)] if st else []) + [("best", b)]
    lines += ["## Objective and constraint metrics per case", ""] + \
        _case_table(t, t.cases, cols, evs) + [""]
    if hv is not None and hv.history:
        hb = {e.key: e for e in hv.history}
        hevs = ([("start", hb[st.key])] if st and st.key in hb else []) + \
            ([("best", hb[b.key])] if b.key in hb else [])
        lines += ["## Held-out cases (not in the tuning set)", "",
                  f"Cases of {t.holdout_source}: the start and the best point once each.",
                  ""] + _case_table(t, t.holdout_cases, cols, hevs) + [""]
        for label, e in hevs:
            state = "feasible" if e.feasible else \
                "INFEASIBLE: " + describe_infeasible(t, e, t.holdout_cases)
            lines.append(f"- {label}: objective over the held-out cases = "
                         f"{_fmt(e.objective)} ({state})")
        lines.append("")
    lines += ["## Figures", "", f"![convergence]({CONVERGENCE})", ""]
    if any(e.phase == "sensitivity" for e in ev.history):
        lines += [f"![sensitivity]({SENSITIVITY})", "",
                  f"One parameter at a time, k x 5 % of its range (k = 1..{t.sensitivity}, "
                  "both sides; one step for integers and choices) from the best point."]
    (folder / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [*paths, folder / "report.md"]
