"""The scenario schema: the keys of each table, checked into specs, every problem at once."""
from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from ftcosim.master import algorithms as _algorithms
from ftcosim.master import guardspec as _guard
from ftcosim.master import mespec as _me
from ftcosim.master import stepspec as _steps
from ftcosim.master.specs import (
    ComponentSpec,
    ConnectionSpec,
    EventSpec,
    ExperimentSpec,
    RecordSpec,
    SignalSpec,
)

__all__ = ["ALGORITHMS", "FMU_FLAVOURS", "RESULT_FORMATS", "SIGNAL_KEYS", "SchemaChecker",
           "normalise_formats"]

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
