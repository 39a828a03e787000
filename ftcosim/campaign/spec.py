"""Campaign files: the schema, grid axes and random draws, expanded into runs.

A campaign file (TOML, see docs/campaigns.md) names a base scenario, fixed settings, grid
axes and random variables over any ``comp.var`` parameter, and the metrics to keep.
:func:`load_campaign` expands it up front into a list of :class:`Run` (random draws from
``numpy.random.default_rng(seed)`` happen here, never in workers), each with a
deterministic id ``<index>-<hash of its settings>``; :func:`derived_scenario` is the base
scenario with the campaign's experiment and record settings, the file every run runs.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.campaign.metrics import METRICS, MetricSpec, metric_columns
from ftcosim.campaign.table import CampaignError
from ftcosim.master import SchemaChecker

__all__ = ["Campaign", "CampaignError", "DISTRIBUTIONS", "LOCK", "MANIFEST", "PLAN", "Run",
           "SCENARIO", "TIMINGS", "Variable", "derived_scenario", "load_campaign",
           "toml_value"]

PLAN, MANIFEST, TIMINGS, SCENARIO = "plan.json", "campaign.json", "timings.csv", "scenario.toml"
LOCK = "campaign.lock"

#: Distribution -> required keys; all drawn with numpy's Generator of the same name.
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma"),
    "loguniform": ("low", "high"), "triangular": ("left", "mode", "right"),
    "integers": ("low", "high"), "choice": ("values",),
}
_DIST_OPTIONAL = {"choice": {"p"}}
_TOP_KEYS = {"description", "scenario", "seed", "samples", "out", "experiment", "set", "axes",
             "random", "metrics", "report", "campaign"}
#: ``[campaign]``: ``isolate = true`` runs every FMU of every run in a process of its own
#: (a crash or hang is a failed row, the campaign goes on, ``--workers 0`` included);
#: ``run_timeout = S`` ends a run after S s of wall time (docs/scenarios.md).
_CAMPAIGN_KEYS = {"isolate", "run_timeout"}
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
    isolate: bool = False
    """``[campaign] isolate``: every component with ``process = "separate"``."""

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


#: What TOML gives that a variable can take: a date, a time or a table cannot be set.
_SETTABLE = (bool, int, float, str)


def _settable(x: Any) -> bool:
    """A value a run can set: a number, boolean or string, or an array of them."""
    if isinstance(x, list):
        return all(isinstance(v, _SETTABLE) for v in x)
    return isinstance(x, _SETTABLE)


def _bad_values(p: SchemaChecker, where: str, values: list[Any]) -> bool:
    """Report the first value no variable can take (a TOML date, time or table)."""
    for v in values:
        if not _settable(v):
            p.add(f"{where}: {v!r} is not a value a variable can take (a number, boolean or "
                  "string, or an array of them)")
            return True
    return False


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
        if _bad_values(p, f"{where} values", values):
            return None
    else:
        values = _range_values(p, spec["range"], where)
    name = spec.get("name", targets[0] if targets else f"axis{i}")
    return Variable(str(name), targets, "grid", tuple(values), spec.get("plus"), dict(spec))


def _draw_choice(p: SchemaChecker, values: Any, probs: Any, where: str,
                 rng: np.random.Generator, n: int) -> list[Any]:
    if not isinstance(values, list) or not values:
        p.add(f"{where}: choice values must be a non-empty list")
        return []
    if _bad_values(p, f"{where} values", values):
        return []
    # Draw indices, not values: mixed-type lists (strings) stay as they are.
    idx = rng.choice(len(values), size=n, p=probs)
    return [values[int(k)] for k in idx]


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
        return _draw_choice(p, a[0], spec.get("p"), where, rng, n)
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


def _report(p: SchemaChecker, table: Any, names: Any) -> dict[str, Any]:
    """``[report]``: the axes or random variables to draw over and one metric."""
    report = p.keys(table, _REPORT_KEYS, "[report]")
    for key, value in report.items():
        if key == "metric" and value not in METRICS:
            p.add(f"[report] metric = {value!r} must be one of {', '.join(METRICS)}")
        elif key != "metric" and value not in names:
            p.add(f"[report] {key} = {value!r}: no such axis or random variable")
    return report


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
        else:
            _bad_values(p, f"[set] {key!r}", [fixed[key]])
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
    report = _report(p, doc.get("report", {}), names)
    guard = p.keys(doc.get("campaign", {}), _CAMPAIGN_KEYS, "[campaign]")
    isolate = guard.get("isolate", False)
    if not isinstance(isolate, bool):
        p.add(f"[campaign] isolate = {isolate!r} must be true or false")
        isolate = False
    experiment = dict(experiment)
    if "run_timeout" in guard:  # checked with the scenario's keys when the runs load
        experiment["run_timeout"] = guard["run_timeout"]
    runs = _expand(p, variables, dict(fixed), samples) if not p.problems else []
    if p.problems:
        raise CampaignError(p.problems)
    return Campaign(path.resolve(), str(doc.get("description", "")), scenario, seed, samples,
                    experiment, dict(fixed), variables, metrics, every,
                    (path.parent / out).resolve() if out else None, runs, dict(report),
                    isolate)


def toml_value(value: Any) -> str:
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
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return str(value)


def derived_scenario(c: Campaign) -> str:
    """The base scenario plus the campaign's experiment overrides and the signals it needs."""
    lines = [f"# Written by ftcosim campaign from {c.path.name}; rewritten on every start.",
             f"extends = {toml_value(str(c.scenario))}", ""]
    if c.experiment:
        lines.append("[experiment]")
        lines += [f"{k} = {toml_value(v)}" for k, v in c.experiment.items()]
        lines.append("")
    lines += ["[record]", f"variables = {toml_value(c.metrics.recorded())}",
              f"every = {c.every}", ""]
    if c.isolate:
        from ftcosim.master import load_scenario

        for name in load_scenario(c.scenario).components:
            lines += [f"[components.{toml_value(name)}]", 'process = "separate"', ""]
    return "\n".join(lines)
