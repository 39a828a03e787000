"""The tuning file: parameters with bounds, objective, constraints, optimiser, budget.

:func:`load_tuning` reads and checks a ``TUNE.toml`` (docs/tuning.md) without running a
simulation: every problem it can know before a run (inverted bounds, bounds outside an
FMU's min/max, a parameter no component has, an unknown metric, a budget of 0, ...) is
reported at once, one line each, as a :class:`TuningError`.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.campaign.campaign import Campaign, Run, load_campaign
from ftcosim.campaign.metrics import METRICS, metric_columns
from ftcosim.campaign.table import CampaignError
from ftcosim.master import SchemaChecker

__all__ = ["TuningError", "Parameter", "Target", "Constraint", "Tuning", "load_tuning",
           "AGGREGATES", "OPTIMIZERS", "POLISHERS"]


class TuningError(CampaignError):
    """A tuning file, or the folder it writes, is invalid (exit code 2)."""


_TOP = {"description", "campaign", "scenario", "cases", "out", "seed", "parameters",
        "objective", "constraints", "optimizer", "budget", "holdout", "report", "experiment"}
_CASE = {"name", "set", "description"}
_PARAM = {"name", "target", "targets", "low", "high", "scale", "type", "values", "start",
          "description"}
_OBJECTIVE = {"metric", "over", "targets", "weights"}
_TARGET = {"case", "metric", "value", "weight"}
_CONSTRAINT = {"metric", "min", "max", "cases"}
_OPTIMIZER = {"method", "popsize", "mutation", "recombination", "tol", "polish",
              "polish_evaluations", "init"}
_BUDGET = {"evaluations", "wall"}
_REPORT = {"sensitivity"}
OPTIMIZERS = ("differential_evolution",)
POLISHERS = ("none", "nelder-mead", "powell")
#: How an objective aggregates over cases (or targets): p<N> is the N-th percentile.
AGGREGATES = ("max", "mean", "sum", "min")
_PERCENTILE = re.compile(r"^p(\d{1,2}(\.\d+)?|100)$")


@dataclass(frozen=True)
class Parameter:
    """One tuned quantity, set on one or more ``comp.var`` targets."""

    name: str
    targets: tuple[str, ...]
    kind: str  # real | integer | choice
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    values: tuple[Any, ...] = ()
    start: Any = None

    def bounds(self) -> tuple[float, float]:
        """The optimiser's coordinate range (log10 for log scale, an index for choice)."""
        if self.kind == "choice":
            return 0.0, float(len(self.values))
        if self.kind == "integer":
            return self.low - 0.5, self.high + 0.5
        if self.log:
            return math.log10(self.low), math.log10(self.high)
        return self.low, self.high

    def decode(self, u: float) -> Any:
        """The parameter value of an optimiser coordinate (clipped into the bounds)."""
        lo, hi = self.bounds()
        u = min(max(float(u), lo), hi)
        if self.kind == "choice":
            return self.values[min(int(math.floor(u)), len(self.values) - 1)]
        if self.kind == "integer":
            return int(min(max(round(u), self.low), self.high))
        x = 10.0 ** u if self.log else u
        # 10 significant digits: readable in the table and the scenario file, and still
        # far finer than any simulation responds to.
        return min(max(float(f"{x:.10g}"), self.low), self.high)

    def encode(self, value: Any) -> float:
        if self.kind == "choice":
            return self.values.index(value) + 0.5
        if self.kind == "integer":
            return float(value)
        return math.log10(value) if self.log else float(value)


@dataclass(frozen=True)
class Target:
    """A calibration term: metric of one case against a reference value."""

    case: str
    metric: str
    value: float
    weight: float = 1.0


@dataclass(frozen=True)
class Constraint:
    metric: str
    min: float | None = None  # metric > min
    max: float | None = None  # metric <= max
    cases: tuple[str, ...] = ()  # empty: every case

    def violation(self, value: float) -> float:
        """0 when kept, else how far it is broken (inf for NaN)."""
        if math.isnan(value):
            return math.inf
        v = 0.0
        if self.min is not None and not value > self.min:
            v += self.min - value + 1e-12
        if self.max is not None and value > self.max:
            v += value - self.max
        return v

    def text(self) -> str:
        parts = []
        if self.min is not None:
            parts.append(f"{self.metric} > {self.min:g}")
        if self.max is not None:
            parts.append(f"{self.metric} <= {self.max:g}")
        return " and ".join(parts) + (f" (cases {', '.join(self.cases)})" if self.cases else "")


@dataclass
class Tuning:
    path: Path
    description: str
    campaign: Campaign  # the cases (a campaign's runs; one run for a plain scenario)
    cases: list[str]  # case names, in run order
    parameters: list[Parameter]
    metric: str | None  # aggregated objective: metric column ...
    over: str  # ... aggregated over cases (or targets) by this
    targets: list[Target]
    weights: dict[str, float]
    constraints: list[Constraint]
    seed: int
    optimizer: dict[str, Any]
    evaluations: int
    wall: float | None
    out: Path | None
    holdout: Campaign | None = None
    holdout_cases: list[str] = field(default_factory=list)
    sensitivity: int = 2  # one-at-a-time points each side of the optimum
    source: str = ""  # the file's campaign or scenario entry, as written
    fmus: tuple[tuple[str, str], ...] = ()  # (component, GUID), set once checked
    holdout_source: str = ""

    @property
    def label(self) -> str:
        return self.path.name

    def fingerprint(self) -> str:
        """Everything that decides the optimiser's sequence (the budget does not)."""
        doc = {"parameters": [vars(p) for p in self.parameters], "metric": self.metric,
               "over": self.over, "targets": [vars(t) for t in self.targets],
               "weights": self.weights, "constraints": [vars(c) for c in self.constraints],
               "seed": self.seed, "optimizer": self.optimizer,
               # Relative paths: a folder moved with its checkout still resumes; the FMUs
               # count by GUID, so rebuilt FMUs of another interface refuse the old rows.
               "campaign": self.source,
               "scenario": _relative(self.campaign.scenario, self.path.parent),
               "fmus": list(self.fmus),
               "fixed": self.campaign.fixed, "experiment": self.campaign.experiment,
               "runs": [r.sets for r in self.campaign.runs], "sensitivity": self.sensitivity}
        text = json.dumps(doc, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _relative(path: Path, start: Path) -> str:
    try:
        return os.path.relpath(path, start)
    except ValueError:  # another drive (Windows)
        return str(path)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def case_names(c: Campaign, single: str = "") -> list[str]:
    """A readable, unique name per run: its axis values joined (``ffdsc``, ``stuck-0.4``);
    ``single`` names the one run of a plain scenario (its file's stem)."""
    names = []
    for r in c.runs:
        name = "-".join(str(v) for v in r.values.values()) or single or f"case{r.index}"
        names.append(name if name not in names else f"{name}#{r.index}")
    return names


def _parameter(p: SchemaChecker, spec: Any, i: int) -> Parameter | None:
    where = f"[[parameters]] #{i}"
    if not isinstance(spec, dict):
        p.add(f"{where} must be a table")
        return None
    spec = p.keys(spec, _PARAM, where)
    raw = spec.get("targets", spec.get("target"))
    targets = [raw] if isinstance(raw, str) else raw
    if not isinstance(targets, list) or not targets or not all(
            isinstance(t, str) and "." in t for t in targets):
        p.add(f"{where}: 'target' must be \"comp.var\" (or 'targets' a list of them)")
        return None
    name = str(spec.get("name", targets[0]))
    where = f"parameter '{name}'"
    kind = spec.get("type", "choice" if "values" in spec else "real")
    if kind not in ("real", "integer", "choice"):
        p.add(f"{where}: type = {kind!r} must be real, integer or choice")
        return None
    if kind == "choice":
        values = spec.get("values")
        if not isinstance(values, list) or len(values) < 2:
            p.add(f"{where}: a choice needs values = [at least two]")
            return None
        start = spec.get("start")
        if start is not None and start not in values:
            p.add(f"{where}: start = {start!r} is not one of its values")
            start = None
        return Parameter(name, tuple(targets), kind, values=tuple(values), start=start)
    low, high = spec.get("low"), spec.get("high")
    if not (_is_number(low) and _is_number(high)) or not (math.isfinite(low)
                                                          and math.isfinite(high)):
        p.add(f"{where}: low and high must be finite numbers")
        return None
    if low >= high:
        p.add(f"{where}: bounds inverted or empty: low = {low!r} >= high = {high!r}")
        return None
    scale = spec.get("scale", "linear")
    if scale not in ("linear", "log"):
        p.add(f"{where}: scale = {scale!r} must be linear or log")
        return None
    if scale == "log" and low <= 0:
        p.add(f"{where}: a log scale needs low > 0 (low = {low!r})")
        return None
    if kind == "integer" and not (float(low).is_integer() and float(high).is_integer()):
        p.add(f"{where}: an integer parameter needs integer bounds")
        return None
    start = spec.get("start")
    if start is not None and (not _is_number(start) or not low <= start <= high):
        p.add(f"{where}: start = {start!r} must be a number in [{low!r}, {high!r}]")
        start = None
    return Parameter(name, tuple(targets), kind, float(low), float(high), scale == "log",
                     start=start)


def _objective(p: SchemaChecker, doc: dict[str, Any]) -> tuple[str | None, str, list[Target],
                                                                 dict[str, float]]:
    t = p.keys(doc.get("objective", {}), _OBJECTIVE, "[objective]")
    over = t.get("over", "max")
    if not isinstance(over, str) or (over not in AGGREGATES and not _PERCENTILE.match(over)):
        p.add(f"[objective] over = {over!r} must be one of {', '.join(AGGREGATES)} or a "
              "percentile p<N> (p90)")
        over = "max"
    targets = []
    for i, spec in enumerate(t.get("targets", []), start=1):
        spec = p.keys(spec, _TARGET, f"[[objective.targets]] #{i}")
        value = spec.get("value")
        if not isinstance(spec.get("case"), str) or not isinstance(spec.get("metric"), str) \
                or not _is_number(value) or value == 0:
            p.add(f"[[objective.targets]] #{i}: needs case (a case name), metric and a "
                  "non-zero value")
            continue
        targets.append(Target(spec["case"], spec["metric"], float(value),
                              float(spec.get("weight", 1.0))))
    metric = t.get("metric")
    if targets and metric is not None:
        p.add("[objective] give metric (aggregated over cases) or targets, not both")
    if not targets and not isinstance(metric, str):
        p.add("[objective] needs metric = \"<a campaign metric>\" or [[objective.targets]]")
        metric = None
    weights = t.get("weights", {})
    if not isinstance(weights, dict) or not all(_is_number(w) and w >= 0
                                                for w in weights.values()):
        p.add("[objective] weights must be a table of case name = weight >= 0")
        weights = {}
    return metric, over, targets, {k: float(v) for k, v in weights.items()}


def _constraints(p: SchemaChecker, doc: dict[str, Any]) -> list[Constraint]:
    out = []
    for i, spec in enumerate(doc.get("constraints", []), start=1):
        where = f"[[constraints]] #{i}"
        spec = p.keys(spec, _CONSTRAINT, where)
        lo, hi = spec.get("min"), spec.get("max")
        if not isinstance(spec.get("metric"), str) or (lo is None and hi is None) or not all(
                x is None or _is_number(x) for x in (lo, hi)):
            p.add(f"{where}: needs metric and min (metric > min) and/or max (metric <= max)")
            continue
        cases = spec.get("cases", [])
        if not isinstance(cases, list):
            p.add(f"{where}: cases must be a list of case names")
            cases = []
        out.append(Constraint(spec["metric"], None if lo is None else float(lo),
                              None if hi is None else float(hi), tuple(cases)))
    return out


def _optimizer(p: SchemaChecker, doc: dict[str, Any]) -> dict[str, Any]:
    t = p.keys(doc.get("optimizer", {}), _OPTIMIZER, "[optimizer]")
    opt = {"method": "differential_evolution", "popsize": 5, "mutation": [0.5, 1.0],
           "recombination": 0.7, "tol": 0.01, "polish": "nelder-mead",
           "polish_evaluations": 20, "init": "latinhypercube", **t}
    if opt["method"] not in OPTIMIZERS:
        p.add(f"[optimizer] method = {opt['method']!r} unknown; allowed: {', '.join(OPTIMIZERS)}")
    if opt["polish"] not in POLISHERS:
        p.add(f"[optimizer] polish = {opt['polish']!r} unknown; allowed: {', '.join(POLISHERS)}")
    for key in ("popsize", "polish_evaluations"):
        v = opt[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < (1 if key == "popsize" else 0):
            p.add(f"[optimizer] {key} = {v!r} must be an integer >= "
                  f"{1 if key == 'popsize' else 0}")
    if opt["init"] not in ("latinhypercube", "sobol", "halton", "random"):
        p.add(f"[optimizer] init = {opt['init']!r} must be latinhypercube, sobol, halton "
              "or random")
    return opt


def _budget(p: SchemaChecker, doc: dict[str, Any]) -> tuple[int, float | None]:
    t = p.keys(doc.get("budget", {}), _BUDGET, "[budget]")
    ev = t.get("evaluations")
    if not isinstance(ev, int) or isinstance(ev, bool) or ev < 1:
        p.add(f"[budget] evaluations = {ev!r} must be an integer >= 1 (parameter points the "
              "optimiser may try)")
        ev = 1
    wall = t.get("wall")
    if wall is not None and (not _is_number(wall) or wall <= 0):
        p.add(f"[budget] wall = {wall!r} must be a number of seconds > 0")
        wall = None
    return ev, (float(wall) if wall is not None else None)


def _scenario_campaign(path: Path, scenario: str, experiment: dict[str, Any],
                       work: Path) -> Campaign:
    """A one-case campaign of a plain scenario, written next to nothing: a temp file."""
    lines = [f"scenario = {json.dumps(str((path.parent / scenario).resolve()))}"]
    if experiment:
        lines.append("[experiment]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in experiment.items()]
    f = work / f"{path.stem}.cases.toml"
    f.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return load_campaign(f)


def _inline_cases(p: SchemaChecker, c: Campaign, specs: Any, where: str) -> Campaign:
    """The scenario's one run replaced by the file's ``[[cases]]``: a name and settings each
    (cases a grid cannot express: a stuck fault here, a float fault there)."""
    if not isinstance(specs, list) or not specs:
        p.add(f"{where} must be a non-empty array of tables ([[{where}]])")
        return c
    runs, names = [], []
    for i, spec in enumerate(specs, start=1):
        spec = p.keys(spec, _CASE, f"[[{where}]] #{i}")
        name, sets = spec.get("name"), spec.get("set", {})
        if not isinstance(name, str) or not name or name in names:
            p.add(f"[[{where}]] #{i}: needs a unique name")
            continue
        if not isinstance(sets, dict) or not all(isinstance(k, str) and "." in k
                                                 for k in sets):
            p.add(f"[[{where}]] '{name}': set must be a table of \"comp.var\" = value")
            continue
        names.append(name)
        digest = hashlib.sha256(json.dumps(sets, sort_keys=True).encode()).hexdigest()[:10]
        runs.append(Run(i - 1, f"{i - 1:03d}-{digest}", {"case": name}, dict(sets)))
    c.runs = runs
    return c


def _load_cases(p: SchemaChecker, doc: dict[str, Any], path: Path, key: str,
                work: Path) -> Campaign | None:
    try:
        if key == "scenario" or (key == "holdout" and isinstance(doc[key], list)):
            c = _scenario_campaign(path, doc["scenario"], doc.get("experiment", {}), work)
            if key == "holdout":
                return _inline_cases(p, c, doc[key], "holdout")
            if "cases" in doc:
                return _inline_cases(p, c, doc["cases"], "cases")
            return c
        if key == "holdout" and "scenario" not in doc and not isinstance(doc[key], str):
            p.add("holdout must be a campaign file (or, with 'scenario', [[holdout]] cases)")
            return None
        c = load_campaign(path.parent / doc[key])
    except CampaignError as exc:
        for problem in exc.problems:
            p.add(f"{key} {doc[key]}: {problem}")
        return None
    if doc.get("experiment"):
        c.experiment.update(doc["experiment"])
    return c


def _known_metric(name: str, columns: list[str]) -> bool:
    return name in columns


def _check_metrics(p: SchemaChecker, t: Tuning) -> None:
    columns = metric_columns(t.campaign.metrics)
    hint = f"known: {', '.join(columns)}"
    names = ([t.metric] if t.metric else []) + [x.metric for x in t.targets] + \
        [c.metric for c in t.constraints]
    for name in dict.fromkeys(names):
        if not _known_metric(name, columns):
            base = name.split("[")[0]
            why = "not kept by the campaign's [metrics] keep" if base in METRICS else \
                "unknown metric"
            p.add(f"objective/constraint metric '{name}': {why}; {hint}")
    for x in t.targets:
        if x.case not in t.cases:
            p.add(f"[[objective.targets]] case '{x.case}': no such case; cases: "
                  f"{', '.join(t.cases)}")
    for c in t.constraints:
        for name in c.cases:
            if name not in t.cases:
                p.add(f"[[constraints]] case '{name}': no such case; cases: {', '.join(t.cases)}")
    for name in t.weights:
        if name not in t.cases:
            p.add(f"[objective] weights: no case '{name}'; cases: {', '.join(t.cases)}")


def load_tuning(path: str | Path, work: Path) -> Tuning:
    """Read and check a tuning file (no simulation); ``work``: a scratch folder."""
    path = Path(path)
    p = SchemaChecker(path.name)
    if not path.is_file():
        raise TuningError(f"{path}: tuning file not found")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TuningError(f"{path.name}: invalid TOML: {exc}") from None
    p.keys(doc, _TOP, "the top level")
    if ("campaign" in doc) == ("scenario" in doc):
        raise TuningError(f"{path.name}: give exactly one of 'campaign' (the cases to be "
                          "robust against) or 'scenario' (one case)")
    key = "campaign" if "campaign" in doc else "scenario"
    if "cases" in doc and key != "scenario":
        p.add("[[cases]] go with 'scenario'; a campaign brings its own runs")
    c = _load_cases(p, doc, path, key, work)
    params = [x for x in (_parameter(p, s, i) for i, s in
                          enumerate(doc.get("parameters", []), start=1)) if x]
    if not params and not p.problems:
        p.add("no [[parameters]] to tune")
    names = [x.name for x in params]
    for n in sorted({n for n in names if names.count(n) > 1}):
        p.add(f"parameter name '{n}' is used twice")
    metric, over, targets, weights = _objective(p, doc)
    constraints = _constraints(p, doc)
    optimizer = _optimizer(p, doc)
    evaluations, wall = _budget(p, doc)
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        p.add(f"seed = {seed!r} must be an integer >= 0")
        seed = 0
    report = p.keys(doc.get("report", {}), _REPORT, "[report]")
    sens = report.get("sensitivity", 2)
    if not isinstance(sens, int) or isinstance(sens, bool) or sens < 0:
        p.add(f"[report] sensitivity = {sens!r} must be an integer >= 0")
        sens = 2
    holdout = None
    if "holdout" in doc:
        holdout = _load_cases(p, doc, path, "holdout", work)
    out = doc.get("out")
    if p.problems or c is None:
        raise TuningError(p.problems)
    single = Path(doc["scenario"]).stem if key == "scenario" and "cases" not in doc else ""
    t = Tuning(path.resolve(), str(doc.get("description", "")), c, case_names(c, single), params,
               metric, over, targets, weights, constraints, int(seed), optimizer, evaluations,
               wall, (path.parent / out).resolve() if isinstance(out, str) else None,
               holdout, case_names(holdout) if holdout else [], sens, f"{key} = {doc[key]}")
    _check_metrics(p, t)
    overlap = {tg for prm in params for tg in prm.targets} & {
        k for r in c.runs for k in r.sets}
    for tg in sorted(overlap):
        p.add(f"target '{tg}' is both tuned and set by the cases' campaign")
    if holdout is not None:
        t.holdout_source = (f"`{doc['holdout']}`" if isinstance(doc["holdout"], str)
                            else "the file's [[holdout]]")
    if p.problems:
        raise TuningError(p.problems)
    return t
