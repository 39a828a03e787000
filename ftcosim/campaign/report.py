"""``ftcosim campaign-report DIR``: summary plots and the worst cases of a campaign.

Reads what :mod:`ftcosim.campaign.campaign` wrote (``campaign.json``, ``plan.json``,
``results.csv``) and writes into the same folder:

* ``distributions.png``: each kept metric's distribution per group (controller mode);
* ``heatmap.png``: one metric over two axes, one panel per group (grid axes: mean over the
  other axes; random variables: a scatter coloured by the metric);
* ``violations.png``: where the constraint |e1| < b1 was violated or the run failed;
* ``report.md``: counts per group, the worst runs with their parameters and the exact
  ``ftcosim run ... --set ...`` command that reproduces each, and every failed run.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from ftcosim.campaign.campaign import (
    MANIFEST,
    PLAN,
    CampaignError,
    read_results,
    reproduce_command,
)
from ftcosim.campaign.metrics import METRICS, STATUS_FAILED, STATUS_OK, STATUS_VIOLATED

__all__ = ["write_report", "load_report_data", "report_units"]

#: Metrics where small is bad (ranked ascending); all others rank descending.
_ASCENDING = {"margin_min"}

#: A metric's unit from the units of the signals it reads (``{error}``, ``{torque}``).
_METRIC_UNITS = {"e1_fault_max": "{error}", "e1_max_settled": "{error}", "e1_rms": "{error}",
                 "margin_min": "{error}", "sat_time": "s", "energy": "({torque})^2 s"}


def _fmu_unit(models: dict[str, Any], target: str) -> str | None:
    """Declared unit of ``comp.var`` (or of its first element ``var[1]``); "-" for a Real
    without one; None when unknown (no such FMU or variable, or not Real)."""
    comp, _, var = target.partition(".")
    md = models.get(comp)
    if md is None:
        return None
    for name in (var, f"{var}[1]"):
        for v in md.modelVariables:
            if v.name == name:
                if v.type not in ("Real", "Float64", "Float32"):
                    return None
                unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None)
                                                    if v.declaredType is not None else None)
                return unit or "-"
    return None


def report_units(manifest: dict[str, Any]) -> dict[str, str]:
    """Units of a campaign's variables and metrics, read from the base scenario's FMUs.

    Keys: variable names and metric names; a name whose unit is unknown is left out.
    """
    from fmpy import read_model_description

    from ftcosim.campaign.campaign import load_campaign
    from ftcosim.campaign.metrics import MetricSpec
    from ftcosim.master import load_scenario

    models: dict[str, Any] = {}
    try:
        scenario = load_scenario(manifest["scenario"])
        for name, comp in scenario.components.items():
            models[name] = read_model_description(str(comp.fmu), validate=False)
    except Exception:  # noqa: BLE001 - units are a courtesy: a moved FMU must not stop the report
        return {}
    spec = MetricSpec()
    try:
        spec = load_campaign(manifest["campaign"]).metrics
    except Exception:  # noqa: BLE001, S110 - the campaign file moved: the default signals
        pass
    out: dict[str, str] = {}
    for v in manifest["variables"]:
        unit = _fmu_unit(models, v["targets"][0]) if v["targets"] else None
        if unit is not None:
            out[v["name"]] = unit
    roles = {role: _fmu_unit(models, spec.signal(role, 1)) for role in ("error", "torque")}
    for metric, pattern in _METRIC_UNITS.items():
        needed = [r for r in roles if "{" + r + "}" in pattern]
        if all(roles[r] is not None for r in needed):
            out[metric] = pattern.format(**{r: roles[r] for r in needed})
    return out


def _label(name: str, units: dict[str, str]) -> str:
    """``name [unit]`` (a per-joint column ``m[1]`` takes the unit of ``m``)."""
    unit = units.get(name) or units.get(name.split("[", 1)[0])
    return f"{name} [{unit}]" if unit else name


def _num(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError included
        raise CampaignError(f"{path}: not a campaign file written by ftcosim campaign "
                            f"({getattr(exc, 'strerror', None) or exc})") from None


def load_report_data(folder: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]],
                                                  list[dict[str, str]]]:
    """(manifest, plan, result rows) of a campaign folder; CampaignError when incomplete."""
    folder = Path(folder)
    if not (folder / MANIFEST).is_file():
        raise CampaignError(f"{folder}: no {MANIFEST}; is this a folder written by "
                            "ftcosim campaign?")
    manifest, plan = (_read_json(folder / name) for name in (MANIFEST, PLAN))
    _columns, rows = read_results(folder)
    if not rows:
        raise CampaignError(f"{folder}: results.csv has no finished run yet")
    return manifest, plan, rows


def _default_by(manifest: dict[str, Any]) -> str | None:
    for v in manifest["variables"]:
        if any(t.endswith(".mode") for t in v["targets"]):
            return v["name"]
    return None


def _numeric_vars(manifest: dict[str, Any], rows: list[dict[str, str]],
                  exclude: set[str]) -> list[str]:
    out = []
    for v in manifest["variables"]:
        name = v["name"]
        if name in exclude:
            continue
        values = {r[name] for r in rows}
        if len(values) > 1 and all(not math.isnan(_num(x)) for x in values):
            out.append(name)
    # Grid axes first: they give proper heat maps.
    kinds = {v["name"]: v["kind"] for v in manifest["variables"]}
    return sorted(out, key=lambda n: kinds[n] != "grid")


def _groups(rows: list[dict[str, str]], by: str | None) -> dict[str, list[dict[str, str]]]:
    groups: dict[str, list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[r[by] if by else "all"].append(r)
    return dict(groups)


def _scale(ax: Any, values: list[float]) -> str:
    """Log (or symmetric log, for signed values) y scale when the values span more than
    two decades: a lost arm at 1000 rad beside runs at 0.01 rad flattens every box on a
    linear axis. Returns the scale's name for the label."""
    mags = sorted(abs(v) for v in values if v != 0.0)
    if len(mags) < 2 or mags[-1] / mags[0] <= 100:
        return ""
    if min(values) > 0:
        ax.set_yscale("log")
        return "log"
    # linear within the typical magnitude (the lower quartile), logarithmic beyond
    ax.set_yscale("symlog", linthresh=mags[len(mags) // 4])
    return "symlog"


def _plot_distributions(plt: Any, groups: dict[str, list[dict[str, str]]], keep: list[str],
                        path: Path, units: dict[str, str], title: str) -> None:
    import numpy as np

    fig, axes = plt.subplots(len(keep), 1, figsize=(8, 2.2 * len(keep)), squeeze=False)
    names = list(groups)
    jitter = np.random.default_rng(0)  # fixed: the same folder draws the same figure
    for ax, metric in zip(axes[:, 0], keep):
        data = [[x for x in (_num(r[metric]) for r in groups[g]) if math.isfinite(x)]
                for g in names]
        ax.boxplot([d if d else [math.nan] for d in data], showfliers=False, widths=0.5)
        # every run as a dot (a box of three runs says little): red x = constraint broken
        for k, g in enumerate(names, start=1):
            for r in groups[g]:
                v = _num(r[metric])
                if not math.isfinite(v):
                    continue
                dx = jitter.uniform(-0.12, 0.12)
                if r["status"] == STATUS_VIOLATED:
                    ax.plot(k + dx, v, "x", color="tab:red", ms=4, mew=1)
                else:
                    ax.plot(k + dx, v, "o", color="tab:blue", ms=3, alpha=0.6)
        ax.set_xticks(range(1, len(names) + 1), names)
        scale = _scale(ax, [v for d in data for v in d])
        ax.set_ylabel(_label(metric, units) + (f"\n({scale} scale)" if scale else ""),
                      fontsize=8)
        ax.grid(True, alpha=0.3)
        if metric == "margin_min":
            ax.axhline(0.0, color="red", lw=0.8)  # below: the output constraint was violated
    axes[0, 0].set_title(f"{title}\nmetric distributions per group (failed runs left out); "
                         "dots: runs, red x: output constraint broken", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _grid_cells(rows: list[dict[str, str]], x: str, y: str,
                value: Any) -> tuple[list[float], list[float], list[list[float]]]:
    xs = sorted({_num(r[x]) for r in rows})
    ys = sorted({_num(r[y]) for r in rows})
    cells: dict[tuple[float, float], list[float]] = defaultdict(list)
    for r in rows:
        v = value(r)
        if not math.isnan(v):
            cells[(_num(r[x]), _num(r[y]))].append(v)
    grid = [[sum(cells[(a, b)]) / len(cells[(a, b)]) if cells.get((a, b)) else math.nan
             for a in xs] for b in ys]
    return xs, ys, grid


def _panels(plt: Any, n: int) -> tuple[Any, list[Any]]:
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _plot_map(plt: Any, groups: dict[str, list[dict[str, str]]], x: str, y: str,
              grid_axes: bool, value: Any, label: str, title: str, path: Path,
              cmap: str = "viridis", vmin: float | None = None,
              vmax: float | None = None, units: dict[str, str] | None = None) -> None:
    import numpy as np
    from matplotlib.colors import LogNorm

    # A metric spanning decades (errors of 0.01 rad beside an arm that was lost, hundreds
    # of rad) shows only its outliers on a linear scale: use a log scale then.
    norm = None
    if vmin is not None and vmax is not None and vmin > 0 and vmax / vmin > 100:
        norm, vmin, vmax = LogNorm(vmin=vmin, vmax=vmax), None, None

    fig, axes = _panels(plt, len(groups))
    for ax, (g, rows) in zip(axes, groups.items()):
        # Grid axes are drawn by level index (ticks show the values), so uneven levels
        # still get one equal cell each.
        xs = ys = None
        if grid_axes:
            xs, ys, grid = _grid_cells(rows, x, y, value)
            im = ax.imshow(np.array(grid), origin="lower", aspect="auto", cmap=cmap, vmin=vmin,
                           vmax=vmax, norm=norm,
                           extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
            ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys], fontsize=7)
        else:
            im = ax.scatter(*_positions(rows, x, y, xs, ys), c=[value(r) for r in rows],
                            cmap=cmap, vmin=vmin, vmax=vmax, norm=norm, s=18)
        failed = [r for r in rows if r["status"] == STATUS_FAILED]
        if failed:
            ax.scatter(*_positions(failed, x, y, xs, ys), marker="x", color="red", s=30,
                       label="failed")
            # above the panel's right corner: a legend inside would hide cells
            ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0),
                      borderaxespad=0.2, frameon=False)
        ax.set_title(g, fontsize=9)
        ax.set_xlabel(_label(x, units or {}), fontsize=8)
        ax.set_ylabel(_label(y, units or {}), fontsize=8)
        fig.colorbar(im, ax=ax, label=label)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _positions(rows: list[dict[str, str]], x: str, y: str, xs: list[float] | None,
               ys: list[float] | None) -> tuple[list[float], list[float]]:
    """Plot coordinates: the values, or level indices on a grid (xs, ys = the levels)."""
    px = [_num(r[x]) for r in rows]
    py = [_num(r[y]) for r in rows]
    if xs is not None and ys is not None:
        px = [float(xs.index(v)) for v in px]
        py = [float(ys.index(v)) for v in py]
    return px, py


def _fmt(value: str) -> str:
    x = _num(value)
    return value if math.isnan(x) and value not in ("nan", "NaN") else f"{x:.4g}"


def _worst_table(folder: Path, manifest: dict[str, Any], plan: dict[str, dict[str, Any]],
                 rows: list[dict[str, str]], metric: str, n: int) -> list[str]:
    names = [v["name"] for v in manifest["variables"]]
    ranked = [r for r in rows if r["status"] != STATUS_FAILED and
              not math.isnan(_num(r.get(metric, "nan")))]
    ranked.sort(key=lambda r: _num(r[metric]), reverse=metric not in _ASCENDING)
    units = report_units(manifest)
    lines = [f"## Worst {min(n, len(ranked))} runs by {metric}", "",
             f"| rank | id | status | {_label(metric, units)} | "
             + " | ".join(_label(v, units) for v in names) + " | reproduce |",
             "|---|---|---|---|" + "---|" * len(names) + "---|"]
    for k, r in enumerate(ranked[:n], start=1):
        cmd = reproduce_command(manifest, plan[r["id"]]["sets"], folder)
        lines.append(f"| {k} | {r['id']} | {r['status']} | {_fmt(r[metric])} | "
                     + " | ".join(_fmt(r[v]) for v in names) + f" | `{cmd}` |")
    return lines


def _violated_table(folder: Path, manifest: dict[str, Any], plan: dict[str, dict[str, Any]],
                    rows: list[dict[str, str]], n: int) -> list[str]:
    """The runs that broke the output constraint |e1| < b1 (lost the arm, or came
    close), worst margin first, with how far and the command that reruns each."""
    broken = [r for r in rows if r["status"] == STATUS_VIOLATED]
    head = "## Runs that broke the output constraint |e1| < b1"
    if not broken:
        return [head, "", "None."]
    units = report_units(manifest)
    broken.sort(key=lambda r: _num(r.get("margin_min", "nan")))
    names = [v["name"] for v in manifest["variables"]]
    far = [m for m in ("margin_min", "e1_max_settled", "e1_fault_max") if m in rows[0]]
    lines = [head, "", f"{len(broken)} of {len(rows)} runs"
             + (f"; the {n} with the lowest margin_min:" if len(broken) > n else ":"), "",
             "| id | " + " | ".join(_label(m, units) for m in far) + " | "
             + " | ".join(_label(v, units) for v in names) + " | reproduce |",
             "|---|" + "---|" * (len(far) + len(names)) + "---|"]
    for r in broken[:n]:
        cmd = reproduce_command(manifest, plan[r["id"]]["sets"], folder)
        lines.append(f"| {r['id']} | " + " | ".join(_fmt(r[m]) for m in far) + " | "
                     + " | ".join(_fmt(r[v]) for v in names) + f" | `{cmd}` |")
    return lines


def _failed_table(folder: Path, manifest: dict[str, Any], plan: dict[str, dict[str, Any]],
                  rows: list[dict[str, str]]) -> list[str]:
    failed = [r for r in rows if r["status"] == STATUS_FAILED]
    if not failed:
        return ["## Failed runs", "", "None."]
    lines = ["## Failed runs", "", "| id | t_end | error | reproduce |", "|---|---|---|---|"]
    for r in failed:
        cmd = reproduce_command(manifest, plan[r["id"]]["sets"], folder)
        err = r["error"].replace("|", "\\|")
        lines.append(f"| {r['id']} | {_fmt(r['t_end'])} | {err} | `{cmd}` |")
    return lines


def _counts(groups: dict[str, list[dict[str, str]]], by: str | None) -> list[str]:
    lines = [f"| {by or 'group'} | runs | ok | violated | failed |", "|---|---|---|---|---|"]
    for g, rows in groups.items():
        c = {s: sum(r["status"] == s for r in rows) for s in (STATUS_OK, STATUS_VIOLATED,
                                                              STATUS_FAILED)}
        lines.append(f"| {g} | {len(rows)} | {c[STATUS_OK]} | {c[STATUS_VIOLATED]} | "
                     f"{c[STATUS_FAILED]} |")
    return lines


def write_report(folder: str | Path, *, x: str | None = None, y: str | None = None,
                 metric: str | None = None, by: str | None = None,
                 worst: int = 10) -> list[Path]:
    """Write the plots and report.md into ``folder``; returns the files written.

    Arguments left ``None`` take the campaign file's ``[report]`` values, else defaults.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    manifest, plan_list, rows = load_report_data(folder)
    plan = {p["id"]: p for p in plan_list}
    defaults = manifest.get("report", {})
    x, y, by = x or defaults.get("x"), y or defaults.get("y"), by or defaults.get("by")
    metric = metric or defaults.get("metric", "e1_fault_max")
    names = {v["name"] for v in manifest["variables"]}
    keep = [m for m in manifest["metrics"]["keep"] if m in rows[0]]
    problems = [f"--{k} {v}: no such axis; axes: {', '.join(sorted(names))}"
                for k, v in (("x", x), ("y", y), ("by", by)) if v and v not in names]
    if metric not in rows[0]:
        problems.append(f"--metric {metric}: not in results.csv; kept: {', '.join(keep)}")
    if problems:
        raise CampaignError(problems)
    by = by or _default_by(manifest)
    groups = _groups(rows, by)
    units = report_units(manifest)
    context = (f"{Path(manifest['campaign']).name}, base scenario "
               f"{Path(manifest['scenario']).name}")
    written = []
    if keep:
        path = folder / "distributions.png"
        _plot_distributions(plt, groups, keep, path, units, context)
        written.append(path)
    numeric = _numeric_vars(manifest, rows, {by} if by else set())
    x = x or (numeric[0] if numeric else None)
    y = y or next((n for n in numeric if n != x), None)
    if x and y:
        kinds = {v["name"]: v["kind"] for v in manifest["variables"]}
        grid_axes = kinds[x] == "grid" and kinds[y] == "grid"
        path = folder / "heatmap.png"
        # One colour scale for every panel, so that the groups (modes) compare at a glance.
        finite = [v for v in (_num(r[metric]) for r in rows) if math.isfinite(v)]
        _plot_map(plt, groups, x, y, grid_axes, lambda r: _num(r[metric]),
                  _label(metric, units),
                  f"{context}\n{metric} over {x} and {y}" + (" (mean over the other axes)"
                                                             if grid_axes else ""), path,
                  vmin=min(finite, default=None), vmax=max(finite, default=None),
                  units=units)
        written.append(path)
        path = folder / "violations.png"
        _plot_map(plt, groups, x, y, grid_axes,
                  lambda r: math.nan if r["status"] == STATUS_FAILED
                  else float(r["status"] == STATUS_VIOLATED),
                  "fraction of runs violated [-]", f"{context}\nconstraint |e1| < b1 "
                  "violated (1) or kept (0); x = failed", path, cmap="Reds", vmin=0.0,
                  vmax=1.0, units=units)
        written.append(path)
    lines = [f"# Campaign report: {Path(manifest['campaign']).name}", "",
             manifest.get("description", ""), "",
             f"{len(rows)} of {manifest['runs']} runs recorded; base scenario "
             f"`{manifest['scenario']}`; "
             + (f"seed {manifest['seed']}." if manifest.get("seed") is not None
                else "no random variables."), "",
             *_counts(groups, by), "",
             *_worst_table(folder, manifest, plan, rows, metric, worst), "",
             *_violated_table(folder, manifest, plan, rows, worst), "",
             *_failed_table(folder, manifest, plan, rows), "",
             "The commands run this folder's scenario.toml: the base scenario with the "
             "campaign's [experiment] and the signals its metrics need.", "",
             "Metrics: " + "; ".join(f"`{m}` [{units.get(m, '?')}] ({METRICS[m][1]} over "
                                     "joints)" for m in keep)
             + f". Saturation threshold {manifest['metrics']['saturation']} u_M. "
             "See docs/campaigns.md.", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    written.append(path)
    return written
