"""Metrics of a closed-loop run: the paper's Table 2 and what a reader needs beside it.

Everything here works on plain arrays (time and one array per signal), so the same
functions serve co-simulation results, the monolithic reference and campaigns.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CASES",
    "PAPER_TABLE2",
    "FAULT_WINDOWS",
    "CaseMetrics",
    "case_metrics",
    "recovery_time",
    "window_max",
    "table2_rows",
    "table2_markdown",
    "table2_csv",
    "GROUPS",
    "MAX_POINTS",
    "thin",
]

#: The five cases of Table 2: (scenario stem, controller mode, label in the paper).
CASES: tuple[tuple[str, str, str], ...] = (
    ("paper_uncompensated", "uncompensated", "Uncompensated"),
    ("paper_mb", "mb", "MB"),
    ("paper_fdsc", "fdsc", "F-DSC"),
    ("paper_ffdsc", "ffdsc", "F-FDSC"),
    ("paper_pd", "pd", "PD"),
)

#: Table 2 of the paper: max |e1_i| [rad] "during the period of actuator failure".
PAPER_TABLE2: dict[str, tuple[float, float]] = {
    "uncompensated": (0.0936, 0.0738),
    "mb": (0.0282, 0.0245),
    "fdsc": (0.0498, 0.0366),
    "ffdsc": (0.0460, 0.0360),
    "pd": (0.0635, 0.0872),
}

#: Fault windows of eq. 52 [s].
FAULT_WINDOWS: tuple[tuple[float, float], ...] = ((5.0, 10.0), (13.0, 18.0))

#: |e1| below which the tracking counts as recovered [rad].
RECOVERY_BAND = 0.01


def window_max(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    """max |x| over samples with t0 <= t <= t1 (NaN when no sample falls inside)."""
    mask = (t >= t0) & (t <= t1)
    return float(np.max(np.abs(x[mask]))) if mask.any() else math.nan


def recovery_time(t: np.ndarray, e: np.ndarray, t_on: float, t_off: float,
                  band: float = RECOVERY_BAND) -> float:
    """Settling time after the fault onset ``t_on``: seconds until |e| re-enters
    ``band`` for good (it stays inside until ``t_off``).

    0 when |e| never leaves the band in the window; NaN when it is still outside at the
    end of the window, or when the run has no sample in the window.
    """
    mask = (t >= t_on) & (t < t_off)
    if not mask.any():
        return math.nan
    tw, ew = t[mask], np.abs(e[mask])
    outside = np.nonzero(ew >= band)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == len(tw) - 1:
        return math.nan
    return float(tw[last + 1] - t_on)


@dataclass(frozen=True)
class CaseMetrics:
    """Metrics of one run, per joint (tuples of two)."""

    mode: str
    fault_max: tuple[float, float]  # Table 2: max over both fault windows
    window_max: tuple[tuple[float, float], ...]  # per window
    max_after_1s: tuple[float, float]
    rms: tuple[float, float]
    recovery: tuple[tuple[float, float], ...]  # per window
    barrier_ratio: tuple[float, float]  # max |e1| / b1 over the run
    saturation_ratio: tuple[float, float]  # max |tau_sd| / u_M over the run


def case_metrics(mode: str, t: np.ndarray, e1: Sequence[np.ndarray], b1: Sequence[np.ndarray],
                 tau_sd: Sequence[np.ndarray], u_m: Sequence[float],
                 windows: Sequence[tuple[float, float]] = FAULT_WINDOWS) -> CaseMetrics:
    """All metrics of one run from its time vector and per-joint signals."""
    t = np.asarray(t, dtype=float)
    joints = range(len(e1))
    per_window = tuple(tuple(window_max(t, e1[i], a, b) for i in joints) for a, b in windows)
    fault_max = tuple(max(w[i] for w in per_window) for i in joints)
    return CaseMetrics(
        mode=mode,
        fault_max=fault_max,
        window_max=per_window,
        max_after_1s=tuple(window_max(t, e1[i], 1.0, math.inf) for i in joints),
        rms=tuple(float(np.sqrt(np.mean(np.square(e1[i])))) for i in joints),
        recovery=tuple(tuple(recovery_time(t, e1[i], a, b) for i in joints) for a, b in windows),
        barrier_ratio=tuple(float(np.max(np.abs(e1[i]) / b1[i])) for i in joints),
        saturation_ratio=tuple(float(np.max(np.abs(tau_sd[i])) / u_m[i]) for i in joints),
    )


def _fmt(x: float, digits: int = 4) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def table2_rows(metrics: Mapping[str, CaseMetrics]) -> list[dict[str, str | float]]:
    """One row per case: ours beside the paper's, plus the extra metrics."""
    rows = []
    for _stem, mode, label in CASES:
        if mode not in metrics:
            continue
        m, paper = metrics[mode], PAPER_TABLE2[mode]
        row: dict[str, str | float] = {"case": label, "mode": mode}
        for i in range(2):
            j = i + 1
            row[f"e1{j}_max_fault"] = m.fault_max[i]
            row[f"e1{j}_paper"] = paper[i]
            row[f"e1{j}_ratio"] = m.fault_max[i] / paper[i]
            for w, (a, b) in enumerate(FAULT_WINDOWS):
                row[f"e1{j}_max_[{a:g},{b:g}]"] = m.window_max[w][i]
            row[f"e1{j}_max_t>1"] = m.max_after_1s[i]
            row[f"e1{j}_rms"] = m.rms[i]
            for w, (a, _b) in enumerate(FAULT_WINDOWS):
                row[f"e1{j}_recovery_after_{a:g}s"] = m.recovery[w][i]
        rows.append(row)
    return rows


def table2_markdown(metrics: Mapping[str, CaseMetrics]) -> str:
    """Table 2 as Markdown: ours beside the paper's, then the supporting metrics."""
    lines = [
        "| case | e11 max, faults [rad] | paper | ratio | e12 max, faults [rad] | paper | ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = table2_rows(metrics)
    for r in rows:
        lines.append(
            f"| {r['case']} | {_fmt(r['e11_max_fault'])} | {r['e11_paper']:.4f} | "
            f"{r['e11_ratio']:.2f} | {_fmt(r['e12_max_fault'])} | {r['e12_paper']:.4f} | "
            f"{r['e12_ratio']:.2f} |")
    lines += [
        "",
        "| case | window | e11 max | e12 max | e11 recovery [s] | e12 recovery [s] |",
        "|---|---|---|---|---|---|",
    ]
    for _stem, mode, label in CASES:
        if mode not in metrics:
            continue
        m = metrics[mode]
        for w, (a, b) in enumerate(FAULT_WINDOWS):
            lines.append(
                f"| {label} | [{a:g}, {b:g}) | {_fmt(m.window_max[w][0])} | "
                f"{_fmt(m.window_max[w][1])} | {_fmt(m.recovery[w][0], 3)} | "
                f"{_fmt(m.recovery[w][1], 3)} |")
    lines += [
        "",
        "| case | e11 max, t > 1 s | e12 max, t > 1 s | e11 RMS | e12 RMS |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['case']} | {_fmt(r['e11_max_t>1'])} | {_fmt(r['e12_max_t>1'])} | "
                     f"{_fmt(r['e11_rms'])} | {_fmt(r['e12_rms'])} |")
    return "\n".join(lines) + "\n"


def table2_csv(metrics: Mapping[str, CaseMetrics]) -> str:
    """Table 2 and the supporting metrics as CSV with a quoted header."""
    rows = table2_rows(metrics)
    if not rows:
        return ""
    keys = list(rows[0])
    out = [",".join(f'"{k}"' for k in keys)]
    for r in rows:
        out.append(",".join(f'"{r[k]}"' if isinstance(r[k], str) else repr(float(r[k]))
                            for k in keys))
    return "\n".join(out) + "\n"


#: The figure groups of ``ftcosim.paper.figures.paper_figures`` (kept here, with
#: :func:`thin`, so that running cases never imports matplotlib).
GROUPS = ("mb", "nn", "compare")

#: Samples per line at most. A 20 s run at 1 ms (20001 samples) is drawn whole: keeping
#: every n-th sample aliases the MB mode's 1 ms chatter of v and tau_SD into smooth lines
#: (measured: Fig. 5 showed no chatter before t = 5 s with n = 5), and drawing all of them
#: costs no measurable time. Longer runs keep every n-th.
MAX_POINTS = 25000


def thin(data: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every n-th sample, n the smallest that keeps at most MAX_POINTS."""
    step = max(1, -(-len(data["t"]) // MAX_POINTS))
    return {k: np.asarray(v)[::step] for k, v in data.items()}
