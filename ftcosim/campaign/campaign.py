"""Campaigns: many co-simulations of one base scenario over grids and random draws.

A campaign file (TOML, see docs/campaigns.md) names a base scenario, fixed settings, grid
axes and random variables over any ``comp.var`` parameter, and the metrics to keep.
:func:`load_campaign` expands it up front into a list of :class:`Run` (random draws from
``numpy.random.default_rng(seed)`` happen here, never in workers), each with a
deterministic id ``<index>-<hash of its settings>``. :func:`run_campaign` executes the runs
not yet in the results table on an executor (:mod:`ftcosim.campaign.executors`) and appends each
finished row at once (flush + fsync), so an interrupted campaign resumes where it stopped.
One campaign at a time writes a folder (:class:`FolderLock`), and every check of the folder
happens before the first write into it, so a refused call leaves it as it was.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

try:
    import fcntl
except ImportError:  # Windows has no flock: campaigns run there, only without the folder lock
    fcntl = None  # type: ignore[assignment]

from ftcosim.campaign.metrics import (
    METRICS,
    STATUS_FAILED,
    STATUS_OK,
    STATUS_VIOLATED,
    MetricSpec,
    RunTask,
    execute_run,
    failed_row,
    metric_columns,
)
from ftcosim.campaign.table import RESULTS, CampaignError, Table, read_results
from ftcosim.master import SchemaChecker

__all__ = ["CampaignError", "Campaign", "Variable", "Run", "CampaignSummary", "FolderLock",
           "load_campaign", "run_campaign", "read_results", "reproduce_command",
           "DISTRIBUTIONS", "RESULTS", "PLAN", "MANIFEST", "LOCK"]

PLAN, MANIFEST, TIMINGS, SCENARIO = "plan.json", "campaign.json", "timings.csv", "scenario.toml"
LOCK = "campaign.lock"
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

#: Distribution -> required keys; all drawn with numpy's Generator of the same name.
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma"),
    "loguniform": ("low", "high"), "triangular": ("left", "mode", "right"),
    "integers": ("low", "high"), "choice": ("values",),
}
_DIST_OPTIONAL = {"choice": {"p"}}
_TOP_KEYS = {"description", "scenario", "seed", "samples", "out", "experiment", "set", "axes",
             "random", "metrics", "report"}
_REPORT_KEYS = {"x", "y", "by", "metric"}
_VAR_KEYS = {"name", "target", "targets", "plus", "description"}
_AXIS_KEYS = _VAR_KEYS | {"values", "range"}
_RANDOM_KEYS = _VAR_KEYS | {"dist", "clip"} | {k for v in DISTRIBUTIONS.values() for k in v} \
    | {"p"}
_METRIC_KEYS = {"keep", "joints", "error", "barrier", "torque", "limit", "fault_active",
                "windows", "settle_time", "saturation", "every"}
_FIXED_COLUMNS = ("id", "index")
_RESULT_COLUMNS = ("status", "error", "t_end")


@dataclass(frozen=True)
class Variable:
    """One grid axis or random variable: a named value set on one or more targets."""

    name: str
    targets: tuple[str, ...]
    kind: str  # "grid" or "random"
    values: tuple[Any, ...]  # grid values, or the draws (one per sample)
    plus: str | None = None  # targets get value + value of this variable
    spec: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    index: int
    id: str
    values: dict[str, Any]  # variable name -> its value
    sets: dict[str, Any]  # target -> value set in the scenario (fixed sets included)


@dataclass
class Campaign:
    path: Path
    description: str
    scenario: Path
    seed: int | None
    samples: int
    experiment: dict[str, Any]
    fixed: dict[str, Any]
    variables: list[Variable]
    metrics: MetricSpec
    every: int
    out: Path | None
    runs: list[Run]
    report: dict[str, str] = field(default_factory=dict)  # campaign-report defaults

    @property
    def label(self) -> str:
        return self.path.name

    @property
    def grid(self) -> list[Variable]:
        return [v for v in self.variables if v.kind == "grid"]

    def columns(self) -> list[str]:
        return [*_FIXED_COLUMNS, *(v.name for v in self.variables), *_RESULT_COLUMNS,
                *metric_columns(self.metrics)]


# -- loading and expansion -------------------------------------------------------------

def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _plain(x: Any) -> Any:
    """numpy scalars -> Python scalars, so that hashes, TOML and CSV see one type."""
    if isinstance(x, np.generic):
        return x.item()
    return x


def _targets(p: SchemaChecker, spec: dict[str, Any], where: str) -> tuple[str, ...]:
    raw = spec.get("targets", spec.get("target"))
    if "target" in spec and "targets" in spec:
        p.add(f"{where}: give 'target' or 'targets', not both")
    items = [raw] if isinstance(raw, str) else raw
    if not isinstance(items, list) or not items or not all(
            isinstance(t, str) and "." in t for t in items):
        p.add(f"{where}: 'target' must be \"comp.var\" (or 'targets' a list of them)")
        return ()
    return tuple(items)


def _range_values(p: SchemaChecker, spec: Any, where: str) -> list[float]:
    if not isinstance(spec, dict) or not {"start", "stop"} <= set(spec) or \
            len({"num", "step"} & set(spec)) != 1 or set(spec) - {"start", "stop", "num", "step"}:
        p.add(f"{where}: range must be {{ start, stop, num }} or {{ start, stop, step }} "
              "(stop included)")
        return []
    start, stop = spec["start"], spec["stop"]
    if not (_is_number(start) and _is_number(stop)):
        p.add(f"{where}: range start and stop must be numbers")
        return []
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            p.add(f"{where}: range num = {num!r} must be an integer >= 1")
            return []
        return [float(x) for x in np.linspace(start, stop, num)]
    step = spec["step"]
    if not _is_number(step) or step <= 0 or stop < start:
        p.add(f"{where}: range step must be > 0 with stop >= start")
        return []
    # Integer multiples of step (no accumulated rounding), rounded to 12 decimals so that
    # 0.1 * 3 is 0.3 as a user would type it; stop is kept when it lies on the grid.
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return [round(float(start + k * step), 12) for k in range(n)]


def _axis(p: SchemaChecker, spec: dict[str, Any], i: int) -> Variable | None:
    where = f"[[axes]] #{i}"
    spec = p.keys(spec, _AXIS_KEYS, where)
    targets = _targets(p, spec, where)
    if ("values" in spec) == ("range" in spec):
        p.add(f"{where}: give exactly one of 'values' or 'range'")
        return None
    if "values" in spec:
        values = spec["values"]
        if not isinstance(values, list) or not values:
            p.add(f"{where}: values must be a non-empty list")
            return None
    else:
        values = _range_values(p, spec["range"], where)
    name = spec.get("name", targets[0] if targets else f"axis{i}")
    return Variable(str(name), targets, "grid", tuple(values), spec.get("plus"), dict(spec))


def _draw(p: SchemaChecker, spec: dict[str, Any], where: str, rng: np.random.Generator,
          n: int) -> list[Any]:
    dist = spec.get("dist")
    if not isinstance(dist, str) or dist not in DISTRIBUTIONS:
        p.add(f"{where}: dist = {dist!r} unknown; allowed: {', '.join(DISTRIBUTIONS)}")
        return []
    needed = DISTRIBUTIONS[dist]
    missing = [k for k in needed if k not in spec]
    extra = [k for k in spec if k in _RANDOM_KEYS - _VAR_KEYS - {"dist", "clip"}
             and k not in needed and k not in _DIST_OPTIONAL.get(dist, set())]
    if missing or extra:
        p.add(f"{where}: a {dist} distribution takes {', '.join(needed)}"
              + (f"; missing {', '.join(missing)}" if missing else "")
              + (f"; not {', '.join(extra)}" if extra else ""))
        return []
    a = [spec[k] for k in needed]
    if dist == "choice":
        values = a[0]
        if not isinstance(values, list) or not values:
            p.add(f"{where}: choice values must be a non-empty list")
            return []
        # Draw indices, not values: mixed-type lists (strings) stay as they are.
        idx = rng.choice(len(values), size=n, p=spec.get("p"))
        return [values[int(k)] for k in idx]
    if not all(_is_number(x) for x in a):
        p.add(f"{where}: {', '.join(needed)} must be numbers")
        return []
    try:  # numpy refuses bad parameters (scale < 0, a range past float) with these
        if dist == "uniform":
            x = rng.uniform(a[0], a[1], n)
        elif dist == "normal":
            x = rng.normal(a[0], a[1], n)
        elif dist == "lognormal":
            x = rng.lognormal(a[0], a[1], n)
        elif dist == "loguniform":
            if a[0] <= 0 or a[1] <= 0:
                p.add(f"{where}: loguniform needs low > 0 and high > 0")
                return []
            x = np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))
        elif dist == "triangular":
            x = rng.triangular(a[0], a[1], a[2], n)
        else:  # integers, high inclusive like a grid range
            return [int(v) for v in rng.integers(a[0], a[1], n, endpoint=True)]
    except (ValueError, OverflowError) as exc:
        p.add(f"{where}: {dist}({', '.join(repr(v) for v in a)}): {exc}")
        return []
    clip = spec.get("clip")
    if clip is not None:
        if not (isinstance(clip, list) and len(clip) == 2 and all(_is_number(c) for c in clip)):
            p.add(f"{where}: clip must be [low, high]")
        else:
            x = np.clip(x, clip[0], clip[1])
    return [float(v) for v in x]


def _random(p: SchemaChecker, spec: dict[str, Any], i: int, rng: np.random.Generator,
            n: int) -> Variable | None:
    where = f"[[random]] #{i}"
    spec = p.keys(spec, _RANDOM_KEYS, where)
    targets = _targets(p, spec, where)
    draws = _draw(p, spec, where, rng, n)
    name = spec.get("name", targets[0] if targets else f"random{i}")
    return Variable(str(name), targets, "random", tuple(draws), spec.get("plus"), dict(spec))


def _metric_names(p: SchemaChecker, t: dict[str, Any], kw: dict[str, Any]) -> None:
    for key in ("error", "barrier", "torque", "fault_active"):
        if key in t:
            if not isinstance(t[key], str):
                p.add(f"[metrics] {key} must be a variable name such as \"controller.e1[{{i}}]\"")
            else:
                kw[key] = t[key]
    if "limit" in t:
        lim = t["limit"]
        if isinstance(lim, list) and all(_is_number(x) for x in lim):
            kw["limit"] = tuple(float(x) for x in lim)
        elif isinstance(lim, str):
            kw["limit"] = lim
        else:
            p.add("[metrics] limit must be a parameter name (\"actuator.u_M[{i}]\") or numbers")


def _metric_numbers(p: SchemaChecker, t: dict[str, Any], kw: dict[str, Any]) -> None:
    for key in ("settle_time", "saturation"):
        if key in t:
            if not _is_number(t[key]):
                p.add(f"[metrics] {key} must be a number")
            else:
                kw[key] = float(t[key])
    if "joints" in t:
        if not isinstance(t["joints"], int) or t["joints"] < 1:
            p.add("[metrics] joints must be an integer >= 1")
        else:
            kw["joints"] = t["joints"]
    if "windows" in t:
        w = t["windows"]
        if not (isinstance(w, list) and all(isinstance(x, list) and len(x) == 2 and all(
                _is_number(y) for y in x) for x in w)):
            p.add("[metrics] windows must be a list of [start, stop] pairs")
        else:
            kw["windows"] = tuple((float(a), float(b)) for a, b in w)


def _metric_spec(p: SchemaChecker, table: Any) -> tuple[MetricSpec, int]:
    t = p.keys(table, _METRIC_KEYS, "[metrics]")
    kw: dict[str, Any] = {}
    keep = t.get("keep", list(METRICS))
    if not isinstance(keep, list) or any(k not in METRICS for k in keep):
        p.add(f"[metrics] keep = {keep!r}: each must be one of {', '.join(METRICS)}")
        keep = list(METRICS)
    kw["keep"] = tuple(keep)
    _metric_names(p, t, kw)
    _metric_numbers(p, t, kw)
    every = t.get("every", 1)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        p.add("[metrics] every must be an integer >= 1")
        every = 1
    spec = MetricSpec(**kw)
    if isinstance(spec.limit, tuple) and len(spec.limit) != spec.joints:
        p.add(f"[metrics] limit has {len(spec.limit)} values for {spec.joints} joints")
    return spec, every


def _run_id(index: int, width: int, sets: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(sets, sort_keys=True).encode()).hexdigest()
    return f"{index:0{width}d}-{digest[:10]}"


def _expand(p: SchemaChecker, variables: list[Variable], fixed: dict[str, Any],
            samples: int) -> list[Run]:
    by_name = {v.name: v for v in variables}
    owner: dict[str, str] = {t: "[set]" for t in fixed}
    for v in variables:
        for target in v.targets:
            if target in owner:
                p.add(f"{target} is set by both {owner[target]} and variable '{v.name}'")
            owner[target] = f"variable '{v.name}'"
    for v in variables:
        if v.plus is not None and (not isinstance(v.plus, str) or v.plus not in by_name
                                   or v.plus == v.name):
            p.add(f"variable '{v.name}': plus = {v.plus!r} must name another axis or random "
                  f"variable ({', '.join(by_name)})")
    if p.problems:
        return []
    grid = [v for v in variables if v.kind == "grid"]
    rand = [v for v in variables if v.kind == "random"]
    points = list(itertools.product(*(range(len(v.values)) for v in grid)))
    total = len(points) * samples
    width = max(4, len(str(total - 1)))
    runs = []
    for index, (point, s) in enumerate(itertools.product(points, range(samples))):
        values = {v.name: _plain(v.values[k]) for v, k in zip(grid, point)}
        values.update({v.name: _plain(v.values[s]) for v in rand})
        sets = dict(fixed)
        for v in variables:
            value = values[v.name]
            if v.plus is not None:
                base = values[v.plus]
                if not (_is_number(value) and _is_number(base)):
                    p.add(f"variable '{v.name}': plus needs numbers, got {value!r} + {base!r}")
                    return []
                value = value + base
            for target in v.targets:
                sets[target] = value
        runs.append(Run(index, _run_id(index, width, sets), values, sets))
    return runs


def _header(p: SchemaChecker, doc: dict[str, Any], path: Path) -> tuple[Path, int | None, int]:
    """Base scenario, seed and number of random samples."""
    scen = doc.get("scenario")
    if not isinstance(scen, str):
        p.add("scenario must name the base scenario file (relative to this file)")
        scen = ""
    scenario = (path.parent / scen).resolve()
    if scen and not scenario.is_file():
        p.add(f"scenario file not found: {scenario}")
    seed = doc.get("seed")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or seed < 0):
        p.add(f"seed = {seed!r} must be an integer >= 0")
        seed = None
    randoms = doc.get("random", [])
    if randoms and seed is None:
        p.add("random variables need a seed (seed = 12345), so that reruns draw the same values")
    samples = doc.get("samples", 1 if not randoms else None)
    if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
        p.add(f"samples = {samples!r} must be an integer >= 1 (the number of random draws)")
        samples = 1
    return scenario, seed, samples


def load_campaign(path: str | Path) -> Campaign:
    """Read, check and expand a campaign file; CampaignError lists every problem."""
    path = Path(path)
    p = SchemaChecker(path.name)
    if not path.is_file():
        raise CampaignError(f"{path}: campaign file not found")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise CampaignError(f"{path.name}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} "
                            f"at offset {exc.start}); campaign files are UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path.name}: invalid TOML: {exc}") from None
    p.keys(doc, _TOP_KEYS, "the top level")
    scenario, seed, samples = _header(p, doc, path)
    randoms = doc.get("random", [])
    experiment = p.keys(doc.get("experiment", {}), {"stop", "step", "algorithm"}, "[experiment]")
    fixed = doc.get("set", {})
    if not isinstance(fixed, dict):
        p.add("[set] must be a table of \"comp.var\" = value")
        fixed = {}
    for key in fixed:
        if "." not in key:
            p.add(f"[set] {key!r} must be \"comp.var\"")
    axes = doc.get("axes", [])
    if not isinstance(axes, list) or not isinstance(randoms, list):
        p.add("axes and random must be arrays of tables ([[axes]], [[random]])")
        axes, randoms = [], []
    rng = np.random.default_rng(seed if seed is not None else 0)
    variables = [v for v in (_axis(p, a, i) for i, a in enumerate(axes, start=1)) if v]
    # Drawn in declaration order, one variable at a time: a variable added at the end does
    # not change the draws of those before it.
    variables += [v for v in (_random(p, r, i, rng, samples)
                              for i, r in enumerate(randoms, start=1)) if v]
    names = [v.name for v in variables]
    metrics, every = _metric_spec(p, doc.get("metrics", {}))
    reserved = {*_FIXED_COLUMNS, *_RESULT_COLUMNS, *metric_columns(metrics)}
    for name in sorted({n for n in names if names.count(n) > 1 or n in reserved}):
        p.add(f"variable name '{name}' is used twice or is a column of the table; give each "
              "a unique name")
    out = doc.get("out")
    if out is not None and not isinstance(out, str):
        p.add("out must be a folder path (relative to this file)")
        out = None
    report = p.keys(doc.get("report", {}), _REPORT_KEYS, "[report]")
    for key, value in report.items():
        if key != "metric" and value not in names:
            p.add(f"[report] {key} = {value!r}: no such axis or random variable")
    runs = _expand(p, variables, dict(fixed), samples) if not p.problems else []
    if p.problems:
        raise CampaignError(p.problems)
    return Campaign(path.resolve(), str(doc.get("description", "")), scenario, seed, samples,
                    dict(experiment), dict(fixed), variables, metrics, every,
                    (path.parent / out).resolve() if out else None, runs, dict(report))


# -- running ------------------------------------------------------------------------------

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def _derived_scenario(c: Campaign) -> str:
    """The base scenario plus the campaign's experiment overrides and the signals it needs."""
    lines = [f"# Written by ftcosim campaign from {c.path.name}; rewritten on every start.",
             f"extends = {_toml_value(str(c.scenario))}", ""]
    if c.experiment:
        lines.append("[experiment]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in c.experiment.items()]
        lines.append("")
    lines += ["[record]", f"variables = {_toml_value(c.metrics.recorded())}",
              f"every = {c.every}", ""]
    return "\n".join(lines)


def _model_defaults(wiring: Any, spec: MetricSpec) -> tuple[float, ...]:
    if not isinstance(spec.limit, str) or not spec.needs("limit"):
        return ()
    out = []
    for i in range(1, spec.joints + 1):
        comp, _, var = spec.signal("limit", i).partition(".")
        md = wiring.models.get(comp)
        sv = next((v for v in md.modelVariables if v.name == var), None) if md else None
        if sv is None or sv.start is None:
            raise CampaignError(f"[metrics] limit {comp}.{var}: no such parameter with a start "
                                "value; give limit = [numbers] instead")
        out.append(float(sv.start))
    return tuple(out)


def _fingerprint(c: Campaign, scenario: Path, wiring: Any) -> str:
    """Everything but the runs' own settings that decides the numbers in the table."""
    from ftcosim.master import load_scenario

    # The derived scenario without any run's settings (the check ran with run 0's).
    doc = {"scenario": load_scenario(scenario).resolved, "fixed": c.fixed,
           "metrics": vars(c.metrics),
           "fmus": sorted((n, md.guid) for n, md in wiring.models.items())}
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class CampaignSummary:
    out: Path
    total: int
    skipped: int  # already in the table when this call started
    counts: dict[str, int]
    wall_s: float
    executor: str
    workers: int
    ran: int = 0  # runs finished by this call
    left: int = 0  # runs still to do after this call (not attempted: --limit)

    @property
    def failed(self) -> int:
        return self.counts.get(STATUS_FAILED, 0)

    def line(self, label: str) -> str:
        parts = [f"{self.counts.get(s, 0)} {s}" for s in (STATUS_OK, STATUS_VIOLATED,
                                                            STATUS_FAILED)]
        later = f", {self.left} not attempted (rerun to continue)" if self.left else ""
        return (f"{label}: {self.total} runs ({self.skipped} already done), {self.ran} ran "
                f"now{later}; {', '.join(parts)}; {self.wall_s:.1f} s on {self.executor} "
                f"({self.workers} workers); results in {self.out / RESULTS}")


class _Progress:
    """Progress with ETA on stderr, by count and by time.

    On a terminal a bar, redrawn at every finished run and every ``interval`` seconds; in a
    log or pipe (batch jobs) a line every 5 % of the runs and, between them, one every
    ``interval`` seconds (a timer thread: runs may take longer than that), so a campaign
    is never silent for long. The ETA counts only this invocation's runs (a resumed
    campaign starts part-done). With ``campaign`` (the campaign's size, when this call does
    only ``total`` of its runs: ``--limit``) the counts are this call's and say so, so that
    the first line does not promise the whole campaign.
    """

    def __init__(self, total: int, done: int, stream: Any = None, interval: float = 5.0,
                 tty: bool | None = None, campaign: int | None = None):
        import threading

        self.stream = stream or sys.stderr
        self.tty = (hasattr(self.stream, "isatty") and self.stream.isatty()) if tty is None \
            else tty
        self.total, self.start_done, self.t0 = total, done, time.perf_counter()
        self.campaign = campaign
        self.done, self.failed = done, 0
        self.every = max(1, total // 20)
        self.interval = interval
        self.last = -math.inf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._show()
        self._timer = threading.Thread(target=self._beat, name="campaign-progress",
                                       daemon=True)
        self._timer.start()

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.interval)):
            if time.perf_counter() - self.last >= self.interval:
                self._show()

    def text(self) -> str:
        elapsed = time.perf_counter() - self.t0
        new = self.done - self.start_done
        eta = elapsed / new * (self.total - self.done) if new else math.nan
        eta_txt = "--:--" if math.isnan(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        scope = "" if self.campaign is None else f" this call ({self.campaign} in the campaign)"
        return (f"{self.done}/{self.total} runs{scope}, {self.failed} failed, "
                f"{int(elapsed) // 60:02d}:{int(elapsed) % 60:02d} elapsed, eta {eta_txt}")

    def _show(self) -> None:
        with self._lock:
            frac = self.done / self.total if self.total else 1.0
            if self.tty:
                self.stream.write(f"\r[{'#' * int(30 * frac):<30}] {self.text()} ")
            else:
                self.stream.write(f"ftcosim campaign: {self.text()}\n")
            self.stream.flush()
            self.last = time.perf_counter()

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = done, failed
        by_count = (done - self.start_done) % self.every == 0 or done == self.total
        if self.tty or by_count:
            self._show()

    def close(self) -> None:
        self._stop.set()
        self._timer.join(timeout=2.0)
        if self.tty:
            with self._lock:
                self.stream.write("\n")
                self.stream.flush()


class FolderLock:
    """An exclusive advisory lock on ``folder/campaign.lock`` while one campaign writes it.

    ``flock`` without waiting: a second campaign on the folder is refused at once, with the
    holder's pid (written into the file). The kernel drops the lock when its process dies,
    so the file a killed campaign leaves behind blocks nobody. The holder removes the file
    before it lets go, and an acquirer keeps a lock only if the file it locked is still the
    one at that path: otherwise a campaign that opened the file just before its removal
    and one that created the next file could both believe they hold the folder.
    """

    def __init__(self, folder: Path):
        self.folder = folder
        self.path = folder / LOCK
        self.fd: int | None = None

    def _holder(self, fd: int) -> str:
        try:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        except OSError:
            text = ""
        return f"pid {text}" if text.isdigit() else "pid unknown"

    def acquire(self) -> None:
        """Take the lock or raise CampaignError; creates nothing else in the folder."""
        if fcntl is None:
            return
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise CampaignError(f"{self.path}: cannot create the campaign's lock file: "
                                    f"{exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                raise CampaignError(f"{self.folder}: another campaign ({holder}) is writing "
                                    "this folder; wait for it to end or use another --out "
                                    "folder") from None
            except OSError as exc:
                # A file system without flock (some network mounts): run unguarded rather
                # than not at all.
                os.close(fd)
                logging.getLogger("ftcosim").warning(
                    "%s: cannot lock (%s); nothing stops a second campaign on this folder",
                    self.path, exc.strerror)
                return
            if self._is_ours(fd):
                break
            os.close(fd)  # locked a file that was just removed: try the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self.fd = fd

    def _is_ours(self, fd: int) -> bool:
        try:
            here, ours = os.stat(self.path), os.fstat(fd)
        except FileNotFoundError:
            return False
        return (here.st_dev, here.st_ino) == (ours.st_dev, ours.st_ino)

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if self._is_ours(self.fd):
                os.unlink(self.path)  # while still locked: see the class docstring
        finally:
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@dataclass
class _Checked:
    """What the checks of :func:`_check` found, for :func:`_commit` to write."""

    scenario: str  # the derived scenario's text
    fingerprint: str
    defaults: tuple[float, ...]  # limit defaults from the model descriptions
    fmus: list[str]


def _manifest_fingerprint(manifest: Path) -> Any:
    try:
        return json.loads(manifest.read_text(encoding="utf-8")).get("fingerprint")
    except (OSError, ValueError, AttributeError) as exc:
        raise CampaignError(f"{manifest}: unreadable ({exc}); use another --out folder or "
                            "delete it") from None


def _check(c: Campaign, out: Path, work: Path) -> _Checked:
    """Check the derived scenario (written into ``work``) with run 0's settings, guard
    against mixing campaigns in ``out``; writes nothing into ``out``."""
    from ftcosim.master import check_scenario

    text = _derived_scenario(c)
    # Same name as in the folder, so that messages read the same; its only path (extends)
    # is absolute, so the folder it is checked from cannot change the result.
    trial = work / SCENARIO
    trial.write_text(text, encoding="utf-8")
    wiring = check_scenario(trial, sets=c.runs[0].sets if c.runs else None)
    fingerprint = _fingerprint(c, trial, wiring)
    manifest = out / MANIFEST
    if manifest.is_file() and (out / RESULTS).is_file():
        if _manifest_fingerprint(manifest) != fingerprint:
            raise CampaignError(f"{out} holds results of another campaign definition (base "
                                "scenario, FMUs, fixed settings or metrics changed); use "
                                "another --out folder or delete it")
    return _Checked(text, fingerprint, _model_defaults(wiring, c.metrics),
                    [str(comp.fmu) for comp in wiring.scenario.components.values()])


def _write_atomic(path: Path, text: str) -> None:
    """A kill mid-write must not leave a cut manifest: the next start could not read it."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _commit(c: Campaign, out: Path, checked: _Checked) -> str:
    """Write the derived scenario, ``campaign.json`` and ``plan.json``; the scenario's path."""
    from ftcosim._version import __version__

    scenario = out / SCENARIO
    _write_atomic(scenario, checked.scenario)
    info = {"campaign": str(c.path), "description": c.description, "scenario": str(c.scenario),
            "experiment": c.experiment, "fixed": c.fixed, "seed": c.seed, "samples": c.samples,
            "runs": len(c.runs), "fingerprint": checked.fingerprint, "ftcosim": __version__,
            "variables": [{"name": v.name, "kind": v.kind, "targets": list(v.targets),
                           "plus": v.plus, "levels": len(v.values) if v.kind == "grid" else None}
                          for v in c.variables],
            "metrics": {"keep": list(c.metrics.keep), "saturation": c.metrics.saturation,
                        "settle_time": c.metrics.settle_time}, "report": c.report}
    _write_atomic(out / MANIFEST, json.dumps(info, indent=2) + "\n")
    plan = [{"index": r.index, "id": r.id, "values": r.values, "sets": r.sets} for r in c.runs]
    _write_atomic(out / PLAN, json.dumps(plan, indent=1) + "\n")
    return str(scenario)


def _prepare(c: Campaign, out: Path) -> tuple[str, tuple[float, ...], list[str]]:
    """Check and write the folder without the lock (benchmarks that execute runs by hand).

    Returns the derived scenario's path, the limit defaults and the files workers must see.
    """
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ftcosim-campaign-") as work:
        checked = _check(c, out, Path(work))
    scenario = _commit(c, out, checked)
    return scenario, checked.defaults, [scenario, str(c.scenario), *checked.fmus]


def _default_out(c: Campaign) -> Path:
    return c.out or Path("out") / "campaigns" / c.path.stem


def _check_limit(limit: Any) -> None:
    if limit is not None and (not isinstance(limit, int) or isinstance(limit, bool)
                              or limit < 1):
        raise CampaignError(f"limit = {limit!r}: must be an integer >= 1 (the number of new "
                            "runs to do now), or None for all")


def _open_folder(folder: Path) -> tuple[FolderLock, bool]:
    """Create the folder if needed and lock it; (lock, whether the folder was created)."""
    if folder.exists() and not folder.is_dir():
        raise CampaignError(f"{folder}: --out must be a folder; this is a file")
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CampaignError(f"{folder}: cannot create the results folder: "
                            f"{exc.strerror}") from None
    lock = FolderLock(folder)
    try:
        lock.acquire()
    except BaseException:
        if created:
            _remove_if_empty(folder)
        raise
    return lock, created


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()  # only an empty folder: a refused call leaves no trace
    except OSError:
        pass


def run_campaign(campaign: str | Path | Campaign, *, out: str | Path | None = None,
                 workers: int | None = None, scheduler: str | None = None,
                 retry_failed: bool = False, limit: int | None = None,
                 progress: bool = True, executor: Any = None) -> CampaignSummary:
    """Run every run of ``campaign`` not yet in ``out/results.csv``; returns a summary.

    ``workers``: local pool size (default: CPUs; 0 = in this process); ``scheduler``: a
    Dask scheduler address instead. ``retry_failed`` reruns runs recorded as failed;
    ``limit`` (>= 1) stops after that many new runs (for trying a file out). ``executor``:
    an :class:`ftcosim.campaign.executors.Executor` to use instead (tests, benchmarks).

    The folder is locked for the whole call (a second campaign on it raises CampaignError
    at once), and every check of the folder happens before anything is written into it:
    a CampaignError leaves the folder as it was.
    """
    from ftcosim.campaign.executors import make_executor

    _check_limit(limit)
    c = campaign if isinstance(campaign, Campaign) else load_campaign(campaign)
    folder = Path(out) if out is not None else _default_out(c)
    lock, created = _open_folder(folder)
    committed = False
    ex: Any = None
    try:
        table = Table(folder / RESULTS, c.columns())
        with tempfile.TemporaryDirectory(prefix="ftcosim-campaign-") as work:
            checked = _check(c, folder, Path(work))
        done = table.rows()
        unknown = set(done) - {r.id for r in c.runs}
        if unknown:
            raise CampaignError(f"{table.path}: {len(unknown)} rows with ids this campaign "
                                "does not produce (its axes changed?); use another --out folder")
        ex = executor or make_executor(workers, scheduler)
        scenario = _commit(c, folder, checked)
        committed = True
        summary = _execute(c, folder, table, ex, scenario, checked, retry_failed, limit,
                           progress)
    finally:
        try:
            if ex is not None:
                ex.close()
        finally:
            lock.release()
            if created and not committed:
                _remove_if_empty(folder)
    return summary


def _execute(c: Campaign, folder: Path, table: Table, ex: Any, scenario: str,
             checked: _Checked, retry_failed: bool, limit: int | None,
             progress: bool) -> CampaignSummary:
    """The runs of one call on ``ex``, each row appended to the table as it arrives."""
    from ftcosim.campaign.executors import DaskExecutor

    done = table.open()
    try:
        if retry_failed:
            done = {k: r for k, r in done.items() if r["status"] != STATUS_FAILED}
        remaining = [r for r in c.runs if r.id not in done]
        todo = remaining[:limit] if limit is not None else remaining
        counts = {s: 0 for s in (STATUS_OK, STATUS_VIOLATED, STATUS_FAILED)}
        for r in done.values():
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        tasks = [RunTask(r.id, r.index, scenario, r.sets, c.metrics, checked.defaults)
                 for r in todo]
        by_id = {r.id: r for r in c.runs}
        partial = len(todo) < len(remaining)
        # With runs left for later, count this call's runs: "0/225" would promise them all.
        bar = None if not progress else (
            _Progress(len(todo), 0, campaign=len(c.runs)) if partial
            else _Progress(len(c.runs), len(done)))
        offset = len(done) if partial else 0
        wall = time.perf_counter()
        ran = 0
        timings = open(folder / TIMINGS, "a", encoding="utf-8")
        try:
            if isinstance(ex, DaskExecutor):
                ex.check_workers([scenario, str(c.scenario), *checked.fmus])
            for task, row in ex.run(execute_run, tasks, failed_row):
                run = by_id[task.run_id]
                wall_s, cpu_s = row.pop("_wall_s", math.nan), row.pop("_cpu_s", math.nan)
                row.update(id=run.id, index=run.index, **run.values)
                table.append(row)
                timings.write(f"{run.id},{wall_s!r},{cpu_s!r}\n")
                timings.flush()
                counts[row["status"]] = counts.get(row["status"], 0) + 1
                ran += 1
                if bar:
                    bar.update(len(done) + ran - offset, counts[STATUS_FAILED])
        finally:
            timings.close()
            if bar:
                bar.close()
        wall = time.perf_counter() - wall
    finally:
        table.close()
    _columns, rows = read_results(folder)
    if len(rows) == len(c.runs):
        table.compact([r.id for r in c.runs])
    return CampaignSummary(folder, len(c.runs), len(done), counts, wall, ex.name, ex.workers,
                           ran=ran, left=len(remaining) - ran)


# -- reproducing one run -------------------------------------------------------------------

def _cli_value(value: Any) -> str:
    from ftcosim.master import parse_value

    if isinstance(value, str) and parse_value(value) == value:
        return value  # --set reads a bare word as a string: ffdsc, not "ffdsc"
    return _toml_value(value)  # quoted when a bare word would read as something else


def reproduce_command(manifest: dict[str, Any], sets: dict[str, Any],
                      folder: str | Path | None = None, cwd: Path | None = None) -> str:
    """The ``ftcosim run ... --set ...`` command line that repeats one run exactly.

    With the campaign's ``folder``, the command runs its ``scenario.toml`` (the base scenario
    plus the campaign's experiment and record settings), so the metrics of the rerun's CSV
    equal the table's to the last bit; without it, the base scenario with ``--stop`` etc.
    (the same simulation, recorded as the base scenario records).
    """
    derived = Path(folder) / SCENARIO if folder is not None else None
    use_derived = derived is not None and derived.is_file()
    scenario = derived.resolve() if use_derived else Path(manifest["scenario"])
    try:
        scenario = scenario.relative_to((cwd or Path.cwd()).resolve())
    except ValueError:
        pass
    args = ["ftcosim", "run", str(scenario)]
    for key in () if use_derived else ("stop", "step", "algorithm"):
        if key in manifest.get("experiment", {}):
            args += [f"--{key}", _cli_value(manifest["experiment"][key])]
    for target, value in sets.items():
        args += ["--set", f"{target}={_cli_value(value)}"]
    return " ".join(shlex.quote(a) for a in args)
