"""``ftcosim plot``: result files (CSV, ``.npy``, ``.npz``) as one PNG.

Columns are picked by full name (``plant.q[1]``), vector shorthand (``plant.q``: every
element) or bare variable name (``e1``: ``controller.e1[1]``, ``controller.e1[2]``).
Several files are overlaid, one colour each, with a legend; two files can show their
difference. Titles come from the run's JSON beside each file (scenario, FMUs), fault
windows are shaded where a recorded ``fault_active`` column is non-zero, and many panels
are laid out as a grid rather than one tall strip.
"""
from __future__ import annotations

import csv
import difflib
import json
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master import ScenarioError, read_result

__all__ = ["ResultFile", "load", "pick_columns", "plot_results", "result_units"]

_WHAT = "not a result CSV of ftcosim run"
#: Panels in one column before the figure becomes a grid of columns.
PANELS_PER_COLUMN = 10
MAX_GRID_COLUMNS = 4


@dataclass
class ResultFile:
    path: Path
    columns: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.columns)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
        with warnings.catch_warnings():  # no rows: said below, in our words
            warnings.filterwarnings("ignore", "loadtxt: input contained no data")
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path.name}: {_WHAT} (not UTF-8 text: byte "
                            f"0x{exc.object[exc.start]:02x} at offset {exc.start})") from None
    except (ValueError, csv.Error) as exc:  # numpy: a cell that is not a number, ragged rows
        raise ScenarioError(f"{path.name}: {_WHAT}: {exc}") from None
    if not header:
        raise ScenarioError(f"{path.name}: {_WHAT}: the file is empty")
    if data.size == 0:
        raise ScenarioError(f"{path.name}: no rows to plot (a header only)")
    if data.shape[1] != len(header):
        raise ScenarioError(f"{path.name}: {_WHAT}: {len(header)} names in the header, "
                            f"{data.shape[1]} values in a row")
    return {name: data[:, i] for i, name in enumerate(header)}


def _read_binary(path: Path) -> dict[str, np.ndarray]:
    try:
        data = read_result(path)
    except Exception as exc:  # noqa: BLE001 - numpy raises many kinds for a foreign file
        raise ScenarioError(f"{path.name}: not a result file of ftcosim run "
                            f"({type(exc).__name__}: {exc})") from None
    names = getattr(getattr(data, "dtype", None), "names", None)
    if not names or names[0] != "time":
        raise ScenarioError(f"{path.name}: not a result file of ftcosim run (no time column)")
    if len(data) == 0:
        raise ScenarioError(f"{path.name}: no rows to plot")
    return {n: np.asarray(data[n], dtype=float) for n in names}


def _meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return meta if isinstance(meta, dict) else {}


def load(path: str | Path) -> ResultFile:
    """A result file and the JSON beside it ({} when missing); ScenarioError otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: result file not found")
    binary = path.suffix.lower() in (".npy", ".npz")
    return ResultFile(path, _read_binary(path) if binary else _read_csv(path), _meta(path))


_ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def _elements(names: list[str], base: str) -> list[str]:
    found = [(int(m[2]), n) for n in names if (m := _ELEMENT.match(n)) and m[1] == base]
    return [n for _i, n in sorted(found)]


def _hints(names: list[str]) -> list[str]:
    """Every name a user may type: columns, vector names, bare variable names."""
    out = set(names)
    out |= {m[1] for n in names if (m := _ELEMENT.match(n))}
    out |= {n.partition(".")[2] for n in list(out) if "." in n}
    return sorted(out)


def pick_columns(names: list[str], wanted: list[str], label: str) -> list[str]:
    """The columns of ``names`` that ``wanted`` asks for, in order, each once."""
    picked: list[str] = []
    missing: list[str] = []
    for want in wanted:
        found = [want] if want in names else _elements(names, want)
        if not found and "." not in want:  # a bare variable name, of any component
            found = [n for n in names if n.partition(".")[2] == want
                     or _elements([n.partition(".")[2]], want)]
        if not found:
            missing.append(want)
        picked += [f for f in found if f not in picked]
    if missing:
        hints = []
        for m in missing:
            close = difflib.get_close_matches(m, _hints(names), n=1)
            hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
            hints.append(f"'{m}'{hint}")
        raise ScenarioError(f"{label}: no column {', '.join(hints)}")
    return picked


def result_units(path: Path, names: list[str]) -> tuple[dict[str, str], str | None]:
    """Units of result columns from the FMUs named in the run's JSON beside the file.

    Returns ({column: unit}, None) or ({}, the reason no unit could be read). A column whose
    FMU declares no unit maps to "-".
    """
    from fmpy import read_model_description

    meta_path = path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        fmus = {comp: Path(info["path"]) for comp, info in meta["fmus"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):  # not our JSON
        return {}, f"no units: {meta_path.name} (written beside the {path.suffix[1:].upper()} " \
                   "by ftcosim run) is missing or unreadable"
    models: dict[str, Any] = {}
    out: dict[str, str] = {}
    for column in names:
        comp, _, var = column.partition(".")
        if comp not in fmus:
            continue
        if comp not in models:
            try:
                models[comp] = read_model_description(str(fmus[comp]), validate=False)
            except Exception:  # noqa: BLE001 - a moved or broken FMU: no unit, still a plot
                models[comp] = None
        if models[comp] is not None:
            out[column] = _unit_of(models[comp], var) or "-"
    return out, None


def _unit_of(md: Any, name: str) -> str | None:
    for v in md.modelVariables:
        if v.name == name:
            unit = getattr(v, "unit", None)
            if unit is None and v.declaredType is not None:
                unit = getattr(v.declaredType, "unit", None)
            return unit
    return None


def describe(result: ResultFile) -> str:
    """What a result is, from its JSON: the scenario file and the FMUs of its components."""
    meta = result.meta
    scen = meta.get("scenario_file")
    text = Path(str(scen)).name if scen else result.path.name
    fmus = meta.get("fmus")
    if isinstance(fmus, dict) and fmus:
        text += "; FMUs " + ", ".join(
            f"{comp}={Path(str(info.get('path', '?'))).name}" if isinstance(info, dict)
            else comp for comp, info in fmus.items())
    return text


def _legend_labels(results: list[ResultFile]) -> list[str]:
    """Short distinct names: the file name, with as many parent folders as it takes."""
    for depth in range(1, 6):
        labels = ["/".join(r.path.resolve().parts[-depth:]) for r in results]
        # distinct without the suffix: paper.csv and paper.npz of two runs need folders
        if len({lab.rsplit(".", 1)[0] for lab in labels}) == len(labels):
            return labels
    return [str(r.path) for r in results]


def fault_windows(result: ResultFile) -> list[tuple[float, float, int]]:
    """(start, stop, window) of every stretch where a ``*.fault_active`` column is > 0."""
    column = next((n for n in result.names if n.endswith(".fault_active")), None)
    if column is None:
        return []
    t, k = result.columns["time"], result.columns[column]
    out = []
    j = 0
    n = len(t)
    while j < n:
        if k[j] > 0 and math.isfinite(k[j]):
            i = j
            while j + 1 < n and k[j + 1] == k[i]:
                j += 1
            stop = t[j + 1] if j + 1 < n else t[j]
            out.append((float(t[i]), float(stop), int(k[i])))
        j += 1
    return out


def _name_panel(ax: Any, label: str, wide: bool) -> None:
    """The column's name and unit: the y label, or in a grid (where long labels of
    neighbouring columns would overlap) a small title on the panel."""
    if wide:
        ax.set_title(label, fontsize=7, loc="left", pad=2)
    else:
        ax.set_ylabel(label, fontsize=8)


def _layout(n: int) -> tuple[int, int]:
    cols = min(MAX_GRID_COLUMNS, max(1, math.ceil(n / PANELS_PER_COLUMN)))
    return math.ceil(n / cols), cols


def _on(t_from: np.ndarray, y: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """``y`` on the time grid ``t_to`` (itself when the grids are the same)."""
    if len(t_from) == len(t_to) and np.array_equal(t_from, t_to):
        return y
    return np.interp(t_to, t_from, y, left=np.nan, right=np.nan)


def plot_results(results: list[ResultFile], wanted: list[str] | None, png: Path,
                 diff: bool = False) -> list[str]:
    """Draw ``wanted`` (default: every column of the first file but time) of every result
    into ``png``; returns warnings to show. ``diff``: two files, and a panel of the second
    minus the first (on the first's time grid) under each variable."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if diff and len(results) != 2:
        raise ScenarioError(f"--diff compares two result files ({len(results)} given)")
    first = results[0]
    names = pick_columns(first.names, wanted, first.path.name) if wanted else first.names[1:]
    for r in results[1:]:
        pick_columns(r.names, names, r.path.name)  # every file must have them: named if not
    said: list[str] = []
    units, why = result_units(first.path, names)
    if why:
        said.append(f"{first.path.name}: {why}")
    rows = [(name, False) for name in names]
    if diff:
        rows = [row for name in names for row in ((name, False), (name, True))]
    nrow, ncol = _layout(len(rows))
    wide = ncol > 1
    fig, axes = plt.subplots(nrow, ncol, sharex=True, squeeze=False,
                             figsize=(5.0 * ncol if wide else 8, max(2.0, 1.6 * nrow)))
    flat = list(axes.T.ravel())  # down the first column, then the next
    labels = _legend_labels(results)
    windows = next((w for w in map(fault_windows, results) if w), [])
    for ax, (name, is_diff) in zip(flat, rows):
        label = f"{name} [{units[name]}]" if name in units else name
        if is_diff:
            t = first.columns["time"]
            other = _on(results[1].columns["time"], results[1].columns[name], t)
            ax.plot(t, other - first.columns[name], lw=1, color="black")
            label = f"Δ {name}" + (f" [{units[name]}]" if name in units else "")
            _name_panel(ax, label, wide)
        else:
            for r, text in zip(results, labels):
                ax.plot(r.columns["time"], r.columns[name], lw=1,
                        label=text if len(results) > 1 else None)
            _name_panel(ax, label, wide)
        for k, (a, b, _w) in enumerate(windows):
            ax.axvspan(a, b, color="tab:red", alpha=0.08, lw=0,
                       label="fault windows (fault_active > 0)" if k == 0 and ax is flat[0]
                       else None)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in flat[len(rows):]:
        ax.set_visible(False)
    for c in range(ncol):
        bottom = min(len(rows) - c * nrow, nrow) - 1
        if bottom >= 0:
            axes[bottom, c].set_xlabel("time [s]", fontsize=8)
            axes[bottom, c].xaxis.set_tick_params(labelbottom=True)
    if len(results) > 1 or windows:
        flat[0].legend(fontsize=7, loc="best")
    if len(results) == 1:
        title = f"{first.path.name}: {describe(first)}"
    else:
        title = " vs ".join(labels) + "\n" + "\n".join(
            f"{lab}: {describe(r)}" for lab, r in zip(labels, results))
    if wide:  # every panel has its name on top: the title goes above them all
        fig.suptitle(title, fontsize=9, x=0.01, ha="left")
    else:
        flat[0].set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return said
