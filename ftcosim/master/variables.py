"""A model description's variables by name: vector shorthand, close names, units, feedthrough."""
from __future__ import annotations

import difflib
import re

from fmpy.model_description import ModelDescription, ScalarVariable

__all__ = ["feedthrough_map", "resolve_names", "unit_of"]

_INDEXED = re.compile(r"^(.*)\[(\d+)\]$")


def resolve_names(md: ModelDescription, name: str) -> list[ScalarVariable]:
    """``name`` itself, or the elements ``name[1..n]`` in index order; [] if neither exists."""
    for v in md.modelVariables:
        if v.name == name:
            return [v]
    elems = []
    for v in md.modelVariables:
        m = _INDEXED.match(v.name)
        if m and m.group(1) == name:
            elems.append((int(m.group(2)), v))
    return [v for _, v in sorted(elems, key=lambda e: e[0])]


def _suggest(md: ModelDescription, name: str) -> str:
    names = {v.name for v in md.modelVariables}
    names |= {m.group(1) for n in list(names) if (m := _INDEXED.match(n))}
    close = difflib.get_close_matches(name, sorted(names), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _unit(v: ScalarVariable) -> str | None:
    unit = getattr(v, "unit", None)
    if unit is None and v.declaredType is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit


def unit_of(md: ModelDescription, name: str) -> str | None:
    """The declared unit of variable ``name`` of ``md`` (own or of its type), else None."""
    for v in md.modelVariables:
        if v.name == name:
            return _unit(v)
    return None


def feedthrough_map(md: ModelDescription) -> dict[str, set[str]]:
    """Output -> inputs it depends on; a missing ``dependencies`` means all inputs (FMI 2.0)."""
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    listed = {u.variable.name: u for u in md.outputs}
    out = {}
    for v in md.modelVariables:
        if v.causality != "output":
            continue
        u = listed.get(v.name)
        if u is None or u.dependencies is None:
            out[v.name] = set(inputs)
        else:
            out[v.name] = {d.name for d in u.dependencies if d.name in inputs}
    return out
