"""A scenario's overrides: ``--set``, ``--stop``/``--step``/``--algorithm``, ``--fmu``, ``fmus``."""
from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.master.errors import ScenarioError
from ftcosim.master.scenariofile import _is_file
from ftcosim.master.schema import SchemaChecker
from ftcosim.master.specs import ComponentSpec, Scenario

__all__ = ["flavour_path", "parse_sets", "parse_swaps", "parse_value"]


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
