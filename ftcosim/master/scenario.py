"""Scenario files: TOML loading, ``extends`` inheritance, schema check, resolved dataclasses.

This layer knows nothing about FMUs: it checks the file against the schema (unknown keys,
value types, experiment bounds) and returns a :class:`Scenario` whose paths are absolute.
Wiring against the model descriptions is :mod:`ftcosim.master.validate`'s job.
"""
from __future__ import annotations

import copy
import difflib
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.master import algorithms as _algorithms
from ftcosim.master import guardspec as _guard
from ftcosim.master import mespec as _me
from ftcosim.master import stepspec as _steps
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
    "parse_swaps",
    "parse_value",
    "register_loader",
]

ALGORITHMS = _algorithms.ALGORITHMS
"""Every master algorithm by name and alias (the registry of :mod:`ftcosim.master.algorithms`)."""

_TOP_KEYS = {"extends", "description", "experiment", "components", "connections", "signals",
             "events", "record"}
_EXPERIMENT_KEYS = {"start", "stop", "step", "algorithm", "order", "fmus",
                    "strict"} | _steps.EXPERIMENT_KEYS | _me.EXPERIMENT_KEYS \
    | _guard.EXPERIMENT_KEYS
#: ``[experiment] fmus`` / ``--fmus``: the FMUs as written (native), or the pythonfmu
#: twin of each, found one folder down: ``<dir>/python/<Name>.fmu``.
FMU_FLAVOURS = ("native", "python")
_COMPONENT_KEYS = {"fmu", "parameters", "start", "description"} | _steps.COMPONENT_KEYS \
    | _me.COMPONENT_KEYS | _guard.COMPONENT_KEYS
#: ``drop = [...]`` in a component table of a scenario that ``extends`` another: inherited
#: parameters and start values removed before the merge (popped, never in the document).
_DROP_KEY = "drop"
#: A component's settings as ``(table, name)``: table is "parameters" or "start".
Setting = tuple[str, str]
_RECORD_KEYS = {"variables", "every", "interval", "format"}
#: Result file formats of ``[record] format`` / ``ftcosim run --format``.
RESULT_FORMATS = ("csv", "npy", "npz")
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
    droppable: frozenset[Setting] = frozenset()
    """Settings made for the FMU this component's FMU replaced (inherited through
    ``extends`` across a change of ``fmu``, or from before ``--fmu``): the wiring check
    drops those the new FMU lacks, with one warning, instead of refusing them."""
    replaces: str | None = None
    """File name of the FMU that ``droppable`` was written for (for the warning)."""
    period: float | None = None
    """Own communication period (a multiple of the step); None: every step."""
    extrapolation: dict[str, int] = field(default_factory=dict)
    """Input name (vector shorthand allowed) -> extrapolation order, over the experiment's."""
    interface: str | None = None
    """``interface = "cs" | "me"``; None: the experiment's, else the FMU's own."""
    process: str = "same"
    """``separate``: the FMU runs in a child process of its own (ftcosim.master.isolate)."""
    call_timeout: float | None = None
    """Seconds one FMI call of this component may take (over the experiment's)."""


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
    format: tuple[str, ...] = ("csv",)
    interval: float | None = None
    """``[record] interval`` in seconds, as given (``every`` is made from it)."""


@dataclass(frozen=True)
class ExperimentSpec:
    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    fmus: str = "native"
    extrapolation: int = 0
    step_control: str = "fixed"
    atol: float = 1e-4
    rtol: float = 1e-3
    min_step: float | None = None
    max_step: float | None = None
    event_times: tuple[float, ...] = ()
    strict: bool = False
    """A broken constraint fails the run (``ftcosim run --strict``, exit 3)."""
    model_exchange: _me.MeSettings = field(default_factory=_me.MeSettings)
    """``[experiment] interface`` and the ``me_*`` solver keys."""
    call_timeout: float | None = None
    """Seconds one FMI call may take; None: no limit (ftcosim.master.watchdog)."""
    run_timeout: float | None = None
    """Seconds of wall time the whole run may take; None: no limit."""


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
    unusable: frozenset[str] = frozenset()
    """Components declared but left out for schema problems (only in the partial scenario
    of a ScenarioError): the wiring check passes over references to them in silence."""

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
    problems = []
    for item in items or []:
        key, eq, value = item.partition("=")
        if not eq or "." not in key:
            problems.append(f"--set {item}: expected comp.var=value")
            continue
        out[key.strip()] = parse_value(value.strip())
    if problems:
        raise ScenarioError(problems)
    return out


#: Readers of scenario files other than TOML, by lower-case suffix. Higher layers register
#: theirs (``ftcosim.ssp`` adds ".ssp"), so the master imports nothing of them.
LOADERS: dict[str, Callable[..., Any]] = {}


def register_loader(suffix: str, loader: Callable[..., Any]) -> None:
    """Make :func:`load_scenario` read files ending in ``suffix`` with ``loader``.

    ``loader(path, *, stop, step, algorithm, sets)`` returns a :class:`Scenario`.
    """
    LOADERS[suffix.lower()] = loader


#: Entry-point group of scenario loaders, named by suffix without the dot (pyproject.toml:
#: ``ssp = "ftcosim.ssp.load:load_ssp"``): found without importing the layer that has it.
LOADER_GROUP = "ftcosim.scenario_loaders"


def _loader_for(suffix: str) -> Callable[..., Any] | None:
    suffix = suffix.lower()
    if suffix not in LOADERS and suffix.startswith("."):
        from importlib.metadata import entry_points

        for ep in entry_points(group=LOADER_GROUP, name=suffix[1:]):
            register_loader(suffix, ep.load())
            break
    return LOADERS.get(suffix)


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


@dataclass
class _Document:
    """A scenario document after ``extends``, with what the wiring check may drop."""

    doc: dict[str, Any]
    droppable: dict[str, set[Setting]] = field(default_factory=dict)
    replaces: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def _settings(spec: Any) -> set[Setting]:
    """Every ``(table, name)`` a component table sets."""
    out: set[Setting] = set()
    if isinstance(spec, dict):
        for table in ("parameters", "start"):
            values = spec.get(table)
            if isinstance(values, dict):
                out |= {(table, name) for name in values}
    return out


_INDEX_SUFFIX = re.compile(r"\[\d+\]")


def _names_element(key: str, name: str) -> bool:
    """``key`` is ``name`` or one of its elements ``name[i]``."""
    return key == name or (key.startswith(name + "[") and _INDEX_SUFFIX.fullmatch(
        key[len(name):]) is not None)


def _pop_drops(doc: dict[str, Any], where: str, problems: list[str]) -> dict[str, list[str]]:
    """Remove every component's ``drop`` key from ``doc``; {component: names}."""
    out: dict[str, list[str]] = {}
    comps = doc.get("components")
    if not isinstance(comps, dict):
        return out
    for name, spec in comps.items():
        if not isinstance(spec, dict) or _DROP_KEY not in spec:
            continue
        names = spec.pop(_DROP_KEY)
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
            problems.append(f"{where}: [components.{name}] drop must be a list of parameter "
                            "or start-value names")
            continue
        out[name] = names
    return out


def _apply_drops(base: _Document, drops: dict[str, list[str]], where: str) -> None:
    """Remove the named inherited settings from ``base`` (before the child is merged)."""
    comps = base.doc.get("components", {})
    for comp, names in drops.items():
        spec = comps.get(comp) if isinstance(comps, dict) else None
        if not isinstance(spec, dict):
            base.problems.append(f"{where}: [components.{comp}] drop: no component '{comp}' "
                                 "is inherited")
            continue
        for name in names:
            hit = False
            for table in ("parameters", "start"):
                values = spec.get(table)
                if not isinstance(values, dict):
                    continue
                for key in [k for k in values if _names_element(k, name)]:
                    del values[key]
                    base.droppable.get(comp, set()).discard((table, key))
                    hit = True
            if not hit:
                inherited = sorted(k for _t, k in _settings(spec))
                base.problems.append(
                    f"{where}: [components.{comp}] drop '{name}': no inherited parameter or "
                    f"start value of that name (inherited: {', '.join(inherited) or 'none'})")


def _inherit(base: _Document, child: dict[str, Any]) -> None:
    """Update ``base.droppable`` for ``child`` merged on top of ``base.doc``.

    A child that changes a component's ``fmu`` makes every setting it inherits for that
    component droppable; whatever the child sets itself is never droppable.
    """
    base_comps = base.doc.get("components", {})
    child_comps = child.get("components", {})
    if not isinstance(base_comps, dict) or not isinstance(child_comps, dict):
        return
    for comp, spec in child_comps.items():
        old = base_comps.get(comp)
        if not isinstance(spec, dict) or not isinstance(old, dict):
            continue
        new_fmu, old_fmu = spec.get("fmu"), old.get("fmu")
        if isinstance(new_fmu, str) and isinstance(old_fmu, str) and new_fmu != old_fmu:
            base.droppable[comp] = _settings(old)
            base.replaces[comp] = Path(old_fmu).name
        if comp in base.droppable:
            base.droppable[comp] -= _settings(spec)


def _load_document(path: Path, label: str, chain: list[Path]) -> dict[str, Any]:
    """The merged document of ``path`` (``extends`` resolved); ScenarioError otherwise."""
    loaded = _load_tracked(path, label, chain)
    if loaded.problems:
        raise ScenarioError(loaded.problems)
    return loaded.doc


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False also for a name the system refuses (too long, NUL)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path.name}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} "
                            f"at offset {exc.start}); scenario files are UTF-8") from None
    except OSError as exc:
        raise ScenarioError(f"{path.name}: cannot read: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer past Python's digit limit
        raise ScenarioError(f"{path.name}: invalid TOML: {exc}") from None


def _load_tracked(path: Path, label: str, chain: list[Path]) -> _Document:
    # The chain is walked in a loop, not by recursion: a chain of a thousand files is no
    # reason for a RecursionError. First up to the root, then merged from the root down.
    files: list[tuple[Path, dict[str, Any], dict[str, list[str]], list[str]]] = []
    seen = list(chain)
    current = path
    while True:
        current = current.resolve()
        if current in seen:
            names = " -> ".join(p.name for p in [*seen, current])
            raise ScenarioError(f"{label}: extends cycle: {names}")
        if not _is_file(current):
            where = f"{seen[-1].name}: extends" if seen else label
            raise ScenarioError(f"{where}: scenario file not found: {current}")
        doc = _read_toml(current)
        _absolutise(doc, current.parent)
        problems: list[str] = []
        drops = _pop_drops(doc, current.name, problems)
        parent = doc.pop("extends", None)
        seen.append(current)
        files.append((current, doc, drops, problems))
        if parent is None:
            break
        if not isinstance(parent, str):
            raise ScenarioError(f"{current.name}: extends must be a file name (string)")
        current = current.parent / parent
    root, doc, drops, problems = files.pop()
    for comp in drops:
        problems.append(f"{root.name}: [components.{comp}] drop removes inherited "
                        "settings, but this file extends no other scenario")
    base = _Document(doc, problems=problems)
    for child, doc, drops, problems in reversed(files):
        base.problems.extend(problems)
        _apply_drops(base, drops, child.name)
        _inherit(base, doc)
        base.doc = _deep_merge(base.doc, doc)
    return base


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class SchemaChecker:
    """Collects schema problems so that all of them are reported at once."""

    def __init__(self, label: str):
        self.label = label
        self.problems: list[str] = []
        self.unusable: set[str] = set()
        """Components left out for their problems (references to them are not checked)."""

    def add(self, message: str) -> None:
        self.problems.append(f"{self.label}: {message}")

    def keys(self, table: Any, allowed: set[str], where: str) -> dict[str, Any]:
        if not isinstance(table, dict):
            self.add(f"{where} must be a table")
            return {}
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                self.add(f"unknown key '{key}' in {where}; {hint}allowed: "
                         f"{', '.join(sorted(allowed))}")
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
    if not isinstance(algo, str) or algo not in ALGORITHMS:
        c.add(f"[experiment] algorithm = {algo!r} unknown; allowed: "
              f"{', '.join(_algorithms.algorithm_names())}")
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
    strict = table.get("strict", False)
    if not isinstance(strict, bool):
        c.add(f"[experiment] strict = {strict!r} must be true or false")
        strict = False
    return replace(ExperimentSpec(start, stop, step, ALGORITHMS[algo].name, order, fmus,
                                  **_steps.experiment_keys(c, table, step)), strict=strict,
                   model_exchange=_me.experiment_keys(c, table),
                   **_guard.experiment_keys(c, table))


def flavour_path(fmu: Path, flavour: str) -> Path:
    """Where the ``flavour`` twin of the FMU file ``fmu`` is (``native``: ``fmu`` itself)."""
    return fmu if flavour == "native" else fmu.parent / flavour / fmu.name


def _apply_flavour(c: SchemaChecker, components: dict[str, ComponentSpec],
                   flavour: str, keep: Any = ()) -> None:
    """Point every component not in ``keep`` at its ``flavour`` twin."""
    for name, spec in components.items():
        if name in keep:
            continue
        twin = flavour_path(spec.fmu, flavour)
        if twin != spec.fmu and not _is_file(twin):
            c.add(f"[components.{name}]: fmus = {flavour!r}: no {flavour} twin of "
                  f"{spec.fmu.name} at {twin} (build it with: python build_fmus.py "
                  f"--flavour {flavour})")
            c.unusable.add(name)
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
            c.unusable.add(name)
            continue
        params = spec.get("parameters", {})
        start = spec.get("start", {})
        for key, val in (("parameters", params), ("start", start)):
            if not isinstance(val, dict):
                c.add(f"{where} {key} must be a table of name = value")
        out[name] = ComponentSpec(name, Path(fmu),
                                  dict(params) if isinstance(params, dict) else {},
                                  dict(start) if isinstance(start, dict) else {},
                                  **_steps.component_keys(c, spec, where),
                                  **_me.component_keys(c, spec, where),
                                  **_guard.component_keys(c, spec, where))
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
        if not isinstance(kind, str) or kind not in SIGNAL_KEYS:
            c.add(f"{where} type = {kind!r} unknown; allowed: {', '.join(SIGNAL_KEYS)}")
            continue
        before = len(c.problems)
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
        if len(c.problems) == before:  # a broken signal is not made: its problems are said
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
        if not isinstance(action, str) or action not in _EVENT_ACTIONS:
            c.add(f"{where} action = {action!r} unknown; allowed: bias, override, scale")
            action = None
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
    interval = _interval(c, table, every, doc)
    if interval is not None:
        every = interval[1]
    fmt = table.get("format", "csv")
    try:
        if not isinstance(fmt, (str, list)):
            raise ValueError("must be a string such as \"csv,npz\" or a list of formats")
        formats = normalise_formats(fmt)
    except ValueError as exc:
        c.add(f"[record] format = {fmt!r}: {exc}")
        formats = ("csv",)
    return RecordSpec(variables, every, formats, interval[0] if interval else None)


def _interval(c: SchemaChecker, table: dict[str, Any], every: int,
              doc: dict[str, Any]) -> tuple[float, int] | None:
    """``[record] interval`` (seconds) as (interval, steps per row): a whole number of
    communication steps, within 1e-9 of one; None when not given or refused. Given, it
    replaces ``every`` (an inherited one too: the file that says seconds wins)."""
    if "interval" not in table:
        return None
    value = table["interval"]  # replaces every, an inherited one too
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        c.add(f"[record] interval = {value!r} must be a number of seconds > 0")
        return None
    exp = doc.get("experiment")
    step = exp.get("step", 1e-3) if isinstance(exp, dict) else 1e-3
    if not _is_number(step) or not step > 0:
        return None  # the step's own problem is said in [experiment]
    n = round(value / step)
    if n < 1 or abs(n * step - value) > 1e-9 * max(value, step):
        c.add(f"[record] interval = {value!r} s is not a whole number of steps "
              f"(step = {step!r} s); e.g. interval = {max(n, 1) * step:.9g}")
        return None
    return float(value), n


def normalise_formats(result_format: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"csv"``, ``"npz"``, ``"csv,npz"`` or a sequence of names -> a tuple of formats."""
    if result_format is None:
        return ("csv",)
    items = result_format.split(",") if isinstance(result_format, str) else list(result_format)
    out: list[str] = []
    for item in items:
        name = str(item).strip().lower().lstrip(".")
        if name not in RESULT_FORMATS:
            raise ValueError(f"result format {item!r} unknown; allowed: "
                             f"{', '.join(RESULT_FORMATS)}")
        if name not in out:
            out.append(name)
    if not out:
        raise ValueError("no result format given")
    return tuple(out)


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
        params = comps[comp].setdefault("parameters", {}) if isinstance(comps[comp], dict) \
            else None
        if isinstance(params, dict):  # else the schema check says what is wrong there
            params[var] = value
    return problems


def parse_swaps(items: list[str] | None) -> dict[str, Path]:
    """``["comp=path.fmu", ...]`` (the ``--fmu`` options) as ``{"comp": Path}``."""
    out: dict[str, Path] = {}
    for item in items or []:
        comp, eq, fmu = item.partition("=")
        comp, fmu = comp.strip(), fmu.strip()
        if not eq or not comp or not fmu or "." in comp:
            raise ScenarioError(f"--fmu {item}: expected component=path/to/Other.fmu")
        if comp in out:
            raise ScenarioError(f"--fmu {item}: component '{comp}' is swapped twice")
        out[comp] = Path(fmu)
    return out


def _apply_swaps(c: SchemaChecker, scenario: Scenario, swap: dict[str, str | Path] | None,
                 sets: dict[str, Any] | None) -> None:
    """Replace components' FMUs (``--fmu comp=path``); their settings become droppable.

    The path is taken as given (relative to the working directory), not redirected by
    ``fmus = "python"``. Settings given with ``--set`` stay binding.
    """
    comps = scenario.resolved.get("components")
    for comp, fmu in (swap or {}).items():
        spec = scenario.components.get(comp)
        if spec is None:
            c.add(f"--fmu {comp}={fmu}: unknown component '{comp}' (components: "
                  f"{', '.join(scenario.components)})")
            continue
        path = Path(fmu).resolve()
        own = {("parameters", k.partition(".")[2]) for k in sets or {}
               if k.partition(".")[0] == comp}
        settings = {("parameters", k) for k in spec.parameters} | {("start", k)
                                                                  for k in spec.start}
        scenario.components[comp] = replace(spec, fmu=path, droppable=frozenset(settings - own),
                                            replaces=spec.fmu.name)
        if isinstance(comps, dict) and isinstance(comps.get(comp), dict):
            comps[comp]["fmu"] = str(path)


def load_scenario(path: str | Path, *, stop: float | None = None, step: float | None = None,
                  algorithm: str | None = None, sets: dict[str, Any] | None = None,
                  fmus: str | None = None, swap: dict[str, str | Path] | None = None
                  ) -> Scenario:
    """Load ``path``, resolve ``extends`` and overrides, check the schema.

    ``sets`` maps ``"comp.var"`` to a parameter value, or ``"events[i].value"`` (also
    ``.start``, ``.stop``; i 1-based) to a field of event i (as ``--set`` does).
    ``fmus = "python"`` runs the pythonfmu twin of every FMU (``[experiment] fmus``).
    ``swap`` maps a component name to another FMU file for it (``--fmu comp=path``); the
    scenario's settings of that component which the new FMU lacks are dropped with one
    warning by the wiring check (:func:`ftcosim.master.validate.check`).
    Raises :class:`ScenarioError` with every schema problem found.
    """
    path = Path(path)
    loader = _loader_for(path.suffix)
    if loader is not None:
        if fmus not in (None, "native"):
            raise ScenarioError(f"{path.name}: fmus = {fmus!r} applies to TOML scenarios "
                                "only (an archive carries its own FMUs)")
        scenario = loader(path, stop=stop, step=step, algorithm=algorithm, sets=sets)
        c = SchemaChecker(path.name)
        _apply_swaps(c, scenario, swap, sets)
        if c.problems:
            raise ScenarioError(c.problems, partial=scenario)
        return scenario
    label = path.name
    loaded = _load_tracked(path, label, [])
    doc = loaded.doc
    problems = _apply_overrides(doc, label, stop, step, algorithm, sets, fmus)
    c = SchemaChecker(label)
    c.problems.extend(loaded.problems + problems)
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
    _steps.cross_check(c, scenario.experiment, scenario.components, scenario.connections)
    set_by_hand = {(k.partition(".")[0], ("parameters", k.partition(".")[2]))
                   for k in sets or {}}
    for name, spec in scenario.components.items():
        drop = {s for s in loaded.droppable.get(name, set()) if (name, s) not in set_by_hand}
        if drop:
            scenario.components[name] = replace(spec, droppable=frozenset(drop),
                                                replaces=loaded.replaces.get(name))
    _apply_flavour(c, scenario.components, scenario.experiment.fmus, keep=swap or ())
    _apply_swaps(c, scenario, swap, sets)
    if c.problems:
        # The wiring check (ftcosim.master.validate.check_file) reports the problems of
        # the parts that are sound in the same pass.
        for name in c.unusable:
            scenario.components.pop(name, None)
        scenario.unusable = frozenset(c.unusable)
        raise ScenarioError(c.problems, partial=scenario)
    return scenario
