"""Scenario files: TOML loading, ``extends`` inheritance, schema check, resolved dataclasses.

This layer knows nothing about FMUs: it checks the file against the schema (unknown keys,
value types, experiment bounds) and returns a :class:`Scenario` whose paths are absolute.
Wiring against the model descriptions is :mod:`ftcosim.master.validate`'s job.
"""
from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.master.errors import ScenarioError

__all__ = [
    "ALGORITHMS",
    "ComponentSpec",
    "ConnectionSpec",
    "EventSpec",
    "ExperimentSpec",
    "RecordSpec",
    "Scenario",
    "SignalSpec",
    "flavour_path",
    "load_scenario",
    "parse_sets",
    "parse_value",
    "register_loader",
]

ALGORITHMS = {"gauss-seidel": "gauss-seidel", "gs": "gauss-seidel", "jacobi": "jacobi"}

_TOP_KEYS = {"extends", "description", "experiment", "components", "connections", "signals",
             "events", "record"}
_EXPERIMENT_KEYS = {"start", "stop", "step", "algorithm", "order", "fmus"}
#: ``[experiment] fmus`` / ``--fmus``: the FMUs as written (native), or the pythonfmu
#: twin of each, found one folder down: ``<dir>/python/<Name>.fmu``.
FMU_FLAVOURS = ("native", "python")
_COMPONENT_KEYS = {"fmu", "parameters", "start", "description"}
_RECORD_KEYS = {"variables", "every"}
_EVENT_KEYS = {"target", "action", "value", "start", "stop"}
_EVENT_ACTIONS = {"override", "bias", "scale"}
SIGNAL_KEYS: dict[str, set[str]] = {
    "constant": {"value"},
    "sine": {"amplitude", "omega", "phase", "offset"},
    "step": {"time", "before", "after"},
    "ramp": {"start", "slope", "offset", "stop"},
    "table": {"file", "column"},
}
_SIGNAL_REQUIRED: dict[str, set[str]] = {
    "constant": {"value"}, "sine": {"amplitude"}, "step": {"time", "after"},
    "ramp": {"slope"}, "table": {"file"},
}


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu: Path
    parameters: dict[str, Any] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ConnectionSpec:
    """``source`` (an output) drives ``destination`` (an input); either may be a vector name."""

    source: str
    destination: str


@dataclass(frozen=True)
class SignalSpec:
    target: str
    kind: str
    params: dict[str, Any]


@dataclass(frozen=True)
class EventSpec:
    """From ``start`` (inclusive) to ``stop`` (exclusive) ``action`` is applied to ``target``."""

    target: str
    action: str
    value: float
    start: float
    stop: float


@dataclass(frozen=True)
class RecordSpec:
    variables: list[str] | None = None
    every: int = 1


@dataclass(frozen=True)
class ExperimentSpec:
    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    fmus: str = "native"


@dataclass
class Scenario:
    path: Path
    experiment: ExperimentSpec
    components: dict[str, ComponentSpec]
    connections: list[ConnectionSpec]
    signals: list[SignalSpec]
    events: list[EventSpec]
    record: RecordSpec
    resolved: dict[str, Any]
    """The merged TOML document (after ``extends`` and overrides), with absolute paths."""

    @property
    def label(self) -> str:
        return self.path.name


def parse_value(text: str) -> Any:
    """Parse a command-line value as a TOML value (``1e-3``, ``true``, ``"x"``), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_sets(items: list[str] | None) -> dict[str, Any]:
    """``["comp.var=value", ...]`` (the ``--set`` options) as ``{"comp.var": value}``."""
    out = {}
    for item in items or []:
        key, eq, value = item.partition("=")
        if not eq or "." not in key:
            raise ScenarioError(f"--set {item}: expected comp.var=value")
        out[key.strip()] = parse_value(value.strip())
    return out


#: Readers of scenario files other than TOML, by lower-case suffix. Higher layers register
#: theirs (``ftcosim.ssp`` adds ".ssp"), so the master imports nothing of them.
LOADERS: dict[str, Callable[..., Any]] = {}


def register_loader(suffix: str, loader: Callable[..., Any]) -> None:
    """Make :func:`load_scenario` read files ending in ``suffix`` with ``loader``.

    ``loader(path, *, stop, step, algorithm, sets)`` returns a :class:`Scenario`.
    """
    LOADERS[suffix.lower()] = loader


def _deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    # Tables merge key by key; anything else (arrays included) replaces the inherited value.
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _absolutise(doc: dict[str, Any], folder: Path) -> None:
    """Make file paths absolute relative to the file that declares them, before merging."""
    comps = doc.get("components")
    if isinstance(comps, dict):
        for spec in comps.values():
            if isinstance(spec, dict) and isinstance(spec.get("fmu"), str):
                spec["fmu"] = str((folder / spec["fmu"]).resolve())
    sigs = doc.get("signals")
    if isinstance(sigs, dict):
        for spec in sigs.values():
            if isinstance(spec, dict) and isinstance(spec.get("file"), str):
                spec["file"] = str((folder / spec["file"]).resolve())


def _load_document(path: Path, label: str, chain: list[Path]) -> dict[str, Any]:
    path = path.resolve()
    if path in chain:
        names = " -> ".join(p.name for p in [*chain, path])
        raise ScenarioError(f"{label}: extends cycle: {names}")
    if not path.is_file():
        where = f"{chain[-1].name}: extends" if chain else label
        raise ScenarioError(f"{where}: scenario file not found: {path}")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: invalid TOML: {exc}") from None
    _absolutise(doc, path.parent)
    parent = doc.pop("extends", None)
    if parent is None:
        return doc
    if not isinstance(parent, str):
        raise ScenarioError(f"{path.name}: extends must be a file name (string)")
    base = _load_document(path.parent / parent, label, [*chain, path])
    return _deep_merge(base, doc)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class SchemaChecker:
    """Collects schema problems so that all of them are reported at once."""

    def __init__(self, label: str):
        self.label = label
        self.problems: list[str] = []

    def add(self, message: str) -> None:
        self.problems.append(f"{self.label}: {message}")

    def keys(self, table: Any, allowed: set[str], where: str) -> dict[str, Any]:
        if not isinstance(table, dict):
            self.add(f"{where} must be a table")
            return {}
        for key in table:
            if key not in allowed:
                self.add(f"unknown key '{key}' in {where}; allowed: {', '.join(sorted(allowed))}")
        return table

    def number(self, table: dict[str, Any], key: str, where: str, default: float) -> float:
        value = table.get(key, default)
        if not _is_number(value) or not math.isfinite(value):
            self.add(f"{where} {key} = {value!r} must be a finite number")
            return default
        return float(value)


def _experiment(c: SchemaChecker, doc: dict[str, Any]) -> ExperimentSpec:
    table = c.keys(doc.get("experiment", {}), _EXPERIMENT_KEYS, "[experiment]")
    start = c.number(table, "start", "[experiment]", 0.0)
    stop = c.number(table, "stop", "[experiment]", 1.0)
    step = c.number(table, "step", "[experiment]", 1e-3)
    if step <= 0.0:
        c.add(f"[experiment] step = {step!r} must be > 0")
    if stop <= start:
        c.add(f"[experiment] stop = {stop!r} must be > start = {start!r}")
    algo = table.get("algorithm", "gauss-seidel")
    if algo not in ALGORITHMS:
        c.add(f"[experiment] algorithm = {algo!r} unknown; allowed: gauss-seidel, gs, jacobi")
        algo = "gauss-seidel"
    order = table.get("order")
    if order is not None and not (isinstance(order, list)
                                  and all(isinstance(x, str) for x in order)):
        c.add("[experiment] order must be a list of component names")
        order = None
    fmus = table.get("fmus", "native")
    if fmus not in FMU_FLAVOURS:
        c.add(f"[experiment] fmus = {fmus!r} unknown; allowed: {', '.join(FMU_FLAVOURS)}")
        fmus = "native"
    return ExperimentSpec(start, stop, step, ALGORITHMS[algo], order, fmus)


def flavour_path(fmu: Path, flavour: str) -> Path:
    """Where the ``flavour`` twin of the FMU file ``fmu`` is (``native``: ``fmu`` itself)."""
    return fmu if flavour == "native" else fmu.parent / flavour / fmu.name


def _apply_flavour(c: SchemaChecker, components: dict[str, ComponentSpec],
                   flavour: str) -> None:
    for name, spec in components.items():
        twin = flavour_path(spec.fmu, flavour)
        if twin != spec.fmu and not twin.is_file():
            c.add(f"[components.{name}]: fmus = {flavour!r}: no {flavour} twin of "
                  f"{spec.fmu.name} at {twin} (build it with: python build_fmus.py "
                  f"--flavour {flavour})")
        components[name] = replace(spec, fmu=twin)


def _components(c: SchemaChecker, doc: dict[str, Any]) -> dict[str, ComponentSpec]:
    table = doc.get("components", {})
    if not isinstance(table, dict) or not table:
        c.add("[components] must declare at least one component")
        return {}
    out: dict[str, ComponentSpec] = {}
    for name, spec in table.items():
        where = f"[components.{name}]"
        if "." in name or "[" in name:
            c.add(f"{where}: component names may not contain '.' or '['")
        spec = c.keys(spec, _COMPONENT_KEYS, where)
        fmu = spec.get("fmu")
        if not isinstance(fmu, str):
            c.add(f"{where} fmu must be a path (string)")
            continue
        params = spec.get("parameters", {})
        start = spec.get("start", {})
        for key, val in (("parameters", params), ("start", start)):
            if not isinstance(val, dict):
                c.add(f"{where} {key} must be a table of name = value")
        out[name] = ComponentSpec(name, Path(fmu),
                                  dict(params) if isinstance(params, dict) else {},
                                  dict(start) if isinstance(start, dict) else {})
    return out


def _connections(c: SchemaChecker, doc: dict[str, Any]) -> list[ConnectionSpec]:
    raw = doc.get("connections", {})
    pairs: list[tuple[Any, Any]] = []
    if isinstance(raw, dict):
        for src, dst in raw.items():
            for d in (dst if isinstance(dst, list) else [dst]):
                pairs.append((src, d))
    elif isinstance(raw, list):
        for item in raw:
            if isinstance(item, list) and len(item) == 2:
                pairs.append((item[0], item[1]))
            else:
                c.add(f"connections: {item!r} must be a pair [\"comp.output\", \"comp.input\"]")
    else:
        c.add("connections must be a table (\"a.y\" = \"b.u\") or a list of pairs")
    out = []
    for src, dst in pairs:
        if not (isinstance(src, str) and isinstance(dst, str)):
            c.add(f"connections: {src!r} -> {dst!r}: both ends must be strings 'comp.var'")
            continue
        out.append(ConnectionSpec(src, dst))
    return out


def _signals(c: SchemaChecker, doc: dict[str, Any]) -> list[SignalSpec]:
    table = doc.get("signals", {})
    if not isinstance(table, dict):
        c.add("[signals] must be a table of \"comp.input\" = { type = ..., ... }")
        return []
    out = []
    for target, spec in table.items():
        where = f'[signals."{target}"]'
        if not isinstance(spec, dict):
            c.add(f"{where} must be a table")
            continue
        kind = spec.get("type")
        if kind not in SIGNAL_KEYS:
            c.add(f"{where} type = {kind!r} unknown; allowed: {', '.join(SIGNAL_KEYS)}")
            continue
        c.keys(spec, SIGNAL_KEYS[kind] | {"type"}, where)
        for key in sorted(_SIGNAL_REQUIRED[kind] - set(spec)):
            c.add(f"{where} a {kind} signal needs '{key}'")
        params = {k: v for k, v in spec.items() if k != "type"}
        for key, val in params.items():
            if key in ("file", "column"):
                continue
            vals = val if isinstance(val, list) else [val]
            if not vals or not all(_is_number(v) and math.isfinite(v) for v in vals):
                c.add(f"{where} {key} = {val!r} must be a finite number or a list of numbers")
        out.append(SignalSpec(target, kind, params))
    return out


def _events(c: SchemaChecker, doc: dict[str, Any]) -> list[EventSpec]:
    raw = doc.get("events", [])
    if not isinstance(raw, list):
        c.add("events must be an array of tables ([[events]])")
        return []
    out = []
    for i, spec in enumerate(raw):
        where = f"[[events]] #{i + 1}"
        spec = c.keys(spec, _EVENT_KEYS, where)
        if not spec:
            continue
        target, action = spec.get("target"), spec.get("action")
        if not isinstance(target, str):
            c.add(f"{where} target must be 'comp.var'")
        if action not in _EVENT_ACTIONS:
            c.add(f"{where} action = {action!r} unknown; allowed: bias, override, scale")
        if "value" not in spec:
            c.add(f"{where} needs 'value'")
        value = c.number(spec, "value", where, 0.0)
        start = c.number(spec, "start", where, -math.inf) if "start" in spec else -math.inf
        stop = c.number(spec, "stop", where, math.inf) if "stop" in spec else math.inf
        if stop <= start:
            c.add(f"{where} stop = {stop!r} must be > start = {start!r}")
        if isinstance(target, str) and action in _EVENT_ACTIONS:
            out.append(EventSpec(target, action, value, start, stop))
    return out


def _record(c: SchemaChecker, doc: dict[str, Any]) -> RecordSpec:
    table = c.keys(doc.get("record", {}), _RECORD_KEYS, "[record]")
    variables = table.get("variables")
    if variables is not None and not (isinstance(variables, list)
                                      and all(isinstance(v, str) for v in variables)):
        c.add("[record] variables must be a list of 'comp.var' names")
        variables = None
    every = table.get("every", 1)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        c.add(f"[record] every = {every!r} must be an integer >= 1")
        every = 1
    return RecordSpec(variables, every)


#: ``--set events[i].field=value``: event i (1-based, file order after ``extends``). Component
#: names cannot contain '[', so such a key never names a component parameter.
_EVENT_SET = re.compile(r"^events\[(\d+)\]\.(value|start|stop)$")


def _set_event(doc: dict[str, Any], label: str, key: str, index: int, field_name: str,
               value: Any) -> list[str]:
    events = doc.get("events")
    n = len(events) if isinstance(events, list) else 0
    if not 1 <= index <= n or not isinstance(events[index - 1], dict):
        return [f"{label}: --set {key}: no event {index} (the scenario has {n} events)"]
    events[index - 1][field_name] = value
    return []


def _apply_overrides(doc: dict[str, Any], label: str, stop: float | None, step: float | None,
                     algorithm: str | None, sets: dict[str, Any] | None,
                     fmus: str | None = None) -> list[str]:
    problems = []
    exp = doc.setdefault("experiment", {})
    if isinstance(exp, dict):
        for key, val in (("stop", stop), ("step", step), ("algorithm", algorithm),
                         ("fmus", fmus)):
            if val is not None:
                exp[key] = val
    comps = doc.get("components", {})
    for key, value in (sets or {}).items():
        event = _EVENT_SET.match(key)
        if event:
            problems += _set_event(doc, label, key, int(event[1]), event[2], value)
            continue
        comp, _, var = key.partition(".")
        if not var or not isinstance(comps, dict) or comp not in comps:
            known = ", ".join(comps) if isinstance(comps, dict) else ""
            problems.append(f"{label}: --set {key}: unknown component '{comp}' "
                            f"(components: {known})")
            continue
        comps[comp].setdefault("parameters", {})[var] = value
    return problems


def load_scenario(path: str | Path, *, stop: float | None = None, step: float | None = None,
                  algorithm: str | None = None, sets: dict[str, Any] | None = None,
                  fmus: str | None = None) -> Scenario:
    """Load ``path``, resolve ``extends`` and overrides, check the schema.

    ``sets`` maps ``"comp.var"`` to a parameter value, or ``"events[i].value"`` (also
    ``.start``, ``.stop``; i 1-based) to a field of event i (as ``--set`` does).
    ``fmus = "python"`` runs the pythonfmu twin of every FMU (``[experiment] fmus``).
    Raises :class:`ScenarioError` with every schema problem found.
    """
    path = Path(path)
    loader = LOADERS.get(path.suffix.lower())
    if loader is not None:
        if fmus not in (None, "native"):
            raise ScenarioError(f"{path.name}: fmus = {fmus!r} applies to TOML scenarios "
                                "only (an archive carries its own FMUs)")
        return loader(path, stop=stop, step=step, algorithm=algorithm, sets=sets)
    label = path.name
    doc = _load_document(path, label, [])
    problems = _apply_overrides(doc, label, stop, step, algorithm, sets, fmus)
    c = SchemaChecker(label)
    c.problems.extend(problems)
    c.keys(doc, _TOP_KEYS - {"extends"}, "the top level")
    scenario = Scenario(
        path=path.resolve(),
        experiment=_experiment(c, doc),
        components=_components(c, doc),
        connections=_connections(c, doc),
        signals=_signals(c, doc),
        events=_events(c, doc),
        record=_record(c, doc),
        resolved=doc,
    )
    _apply_flavour(c, scenario.components, scenario.experiment.fmus)
    if c.problems:
        raise ScenarioError(c.problems)
    return scenario
