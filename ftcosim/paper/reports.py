"""The Markdown reports of a reproduction: Table 2 with its notes, the constraint checks."""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ftcosim.paper.analysis import (
    CASES,
    FAULT_WINDOWS,
    RECOVERY_BAND,
    CaseMetrics,
    table2_markdown,
    table2_rows,
)
from ftcosim.paper.casedata import CaseRun

__all__ = ["constraints_markdown", "horizon_warning", "table2_report"]


def constraints_markdown(metrics: Mapping[str, CaseMetrics], plant_model: str) -> str:
    """max |e1_i| / b1_i (output constraint) and max |tau_SD_i| / u_M_i (input) per case."""
    lines = [
        "# Constraint checks",
        "",
        f"Plant model: {plant_model}. The output constraint of the barrier Lyapunov function",
        "holds when max |e1_i| / b1_i stays below 1 over the whole run; the smooth saturation",
        "of eq. 11 keeps max |tau_SD_i| / u_M_i below 1 by construction (a value near 1 means",
        "the actuator is saturated).",
        "",
        "| case | max abs(e11)/b11 | max abs(e12)/b12 | output constraint | "
        "max abs(tau_SD1)/u_M1 | max abs(tau_SD2)/u_M2 |",
        "|---|---|---|---|---|---|",
    ]
    for _stem, mode, label in CASES:
        if mode not in metrics:
            continue
        m = metrics[mode]
        ok = "holds" if max(m.barrier_ratio) < 1.0 else "VIOLATED"
        lines.append(f"| {label} | {m.barrier_ratio[0]:.3f} | {m.barrier_ratio[1]:.3f} | {ok} | "
                     f"{m.saturation_ratio[0]:.3f} | {m.saturation_ratio[1]:.3f} |")
    return "\n".join(lines) + "\n"


def horizon_warning(stop: float | None) -> str | None:
    """What a shorter horizon leaves out of Table 2, or None for a run to t >= 18 s."""
    if stop is None or stop >= FAULT_WINDOWS[-1][1]:
        return None
    missed = []
    for a, b in FAULT_WINDOWS:
        if stop <= a:
            missed.append(f"[{a:g}, {b:g}) is never reached")
        elif stop < b:
            missed.append(f"[{a:g}, {b:g}) is cut at {stop:g} s")
    return (f"--stop {stop:g}: the fault window {' and '.join(missed)}, so Table 2's entries "
            f"cover t in [0, {stop:g}] s only; they are not compared with the paper's values "
            "(which cover both windows): no ratio is given")


_WINDOWS_TEXT = ", ".join(f"[{a:g}, {b:g})" for a, b in FAULT_WINDOWS)
_TABLE2_NOTES = f"""Columns. "e1i max, faults": Table 2's quantity, max |e1_i| over the samples
t_on <= t <= t_off of the fault windows of eq. 52 ({_WINDOWS_TEXT} s: the fault acts from
t_on up to, not at, t_off; the sample at t_off, the error the fault left, counts); "paper": the
paper's Table 2; "ratio": ours / the paper's. "window": the same maximum per fault window.
"recovery [s]": seconds from the window's onset until |e1_i| is back inside the band
|e1_i| < {RECOVERY_BAND:g} rad for good (it stays inside until the window closes); 0.000:
|e1_i| never left the band in that window; "-": still outside the band when the window
closes, or no sample in the window (likewise "-" for a maximum). "t > 1 s": max |e1_i|
after the initial transient; RMS: over the whole run.
"""


def _main_table(metrics: Mapping[str, CaseMetrics], ratios: bool) -> str:
    """The first table of :func:`table2_markdown`, its ratios replaced by "-" if not
    ``ratios``."""
    lines = [
        "| case | e11 max, faults [rad] | paper | ratio | e12 max, faults [rad] | paper | ratio |",
        "|---|---|---|---|---|---|---|",
    ]

    def fmt(x: float) -> str:
        return "-" if math.isnan(x) else f"{x:.4f}"

    for r in table2_rows(metrics):
        r1 = f"{r['e11_ratio']:.2f}" if ratios else "-"
        r2 = f"{r['e12_ratio']:.2f}" if ratios else "-"
        lines.append(f"| {r['case']} | {fmt(r['e11_max_fault'])} | {r['e11_paper']:.4f} | {r1} "
                     f"| {fmt(r['e12_max_fault'])} | {r['e12_paper']:.4f} | {r2} |")
    return "\n".join(lines) + "\n"


def table2_report(metrics: Mapping[str, CaseMetrics], stop: float | None = None) -> str:
    """Table 2 as Markdown, with the column notes; no ratio for a short horizon."""
    full = table2_markdown(metrics)
    if horizon_warning(stop) is not None:
        rest = full.split("\n\n", 1)[1] if "\n\n" in full else ""
        full = _main_table(metrics, ratios=False) + "\n" + rest
        full += f"\nNo ratio: {horizon_warning(stop)}.\n"
    return full + "\n" + _TABLE2_NOTES


def _violations(metrics: Mapping[str, CaseMetrics], runs: list[CaseRun]) -> list[str]:
    """One line per case whose output constraint |e1| < b1 broke."""
    out = []
    for r in runs:
        m = metrics.get(r.mode)
        if m is None or max(m.barrier_ratio) < 1.0 or r.data is None:
            continue
        worst = max(float(np.max(np.abs(r.data[k]))) for k in ("e11", "e12"))
        why = ("PD's command uses no barrier term" if r.mode == "pd"
               else "see constraints.md and feasibility.md")
        out.append(f"{r.stem}: the output constraint |e1| < b1 broke (max |e1|/b1 = "
                   f"{max(m.barrier_ratio):.3g}, max |e1| = {worst:.3g} rad; {why})")
    return out
