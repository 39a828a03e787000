"""Settings of a parameter that the chosen mode does not use, from the FMU's own word.

An FMU may state in its model description which parameters act only in some items of
an enumeration parameter (its mode switch): a vendor annotation of tool ``ftcosim``
(docs/interop.md, "Parameters that act only in some modes")::

    <VendorAnnotations>                          FMI 3.0: <Annotations>
      <Tool name="ftcosim">                        <Annotation type="ftcosim">
        <ModeParameters switch="mode">
          <Parameter name="Kp[1]" modes="pd"/>

:func:`idle_in_mode` turns a run's settings into one warning per component and group of
parameters whose value cannot act in the mode of the run (the value set, else the FMU's
start value). The master knows nothing of any FMU: an FMU without the annotation gets
no warning.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from fmpy.model_description import ModelDescription, ScalarVariable

__all__ = ["VENDOR", "ModeTable", "mode_table", "idle_in_mode"]

VENDOR = "ftcosim"
#: (switch variable name, {parameter name: the switch's items it acts in})
ModeTable = tuple[str, dict[str, frozenset[str]]]
#: By (path, size, mtime): a campaign checks the same FMUs for every run.
_TABLES: dict[tuple[str, int, int], list[ModeTable]] = {}


def mode_table(path: Path) -> list[ModeTable]:
    """Every ``ModeParameters`` block of the FMU ``path``'s ftcosim annotation ([] for
    none, or for a description that cannot be read: the check reports that elsewhere)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _TABLES:
        _TABLES[key] = _read(path)
    return _TABLES[key]


def _read(path: Path) -> list[ModeTable]:
    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return []
    tools = [*root.findall(f"VendorAnnotations/Tool[@name='{VENDOR}']"),
             *root.findall(f"Annotations/Annotation[@type='{VENDOR}']")]
    tables = []
    for tool in tools:
        for block in tool.iter("ModeParameters"):
            switch = block.get("switch")
            acts = {p.get("name"): frozenset((p.get("modes") or "").split())
                    for p in block.iter("Parameter") if p.get("name")}
            if switch and acts:
                tables.append((switch, acts))
    return tables


def _item(var: ScalarVariable, value: Any) -> str | None:
    """The enumeration item of ``value`` (an int, or the start value's text)."""
    items = getattr(var.declaredType, "items", None) or []
    try:
        number = int(value)
    except (TypeError, ValueError):
        return str(value) if any(i.name == value for i in items) else None
    return next((i.name for i in items if int(i.value) == number), None)


def idle_in_mode(label: str, component: str, path: Path, md: ModelDescription,
                 settings: list[tuple[ScalarVariable, Any]]) -> list[str]:
    """One warning per group of ``settings`` (variable, value) of ``component`` whose
    parameters act only in modes other than the run's, naming the switch to set."""
    tables = mode_table(path)
    if not tables or not settings:
        return []
    by_name = {v.name: v for v in md.modelVariables}
    set_here = {var.name: value for var, value in settings}
    out = []
    for switch, acts in tables:
        var = by_name.get(switch)
        if var is None or var.type != "Enumeration":
            continue
        given = switch in set_here
        mode = _item(var, set_here[switch] if given else var.start)
        if mode is None:
            continue
        groups: dict[frozenset[str], list[str]] = {}
        for name in set_here:
            modes = acts.get(name)
            if modes is not None and mode not in modes:
                groups.setdefault(modes, []).append(name)
        how = "" if given else " (the FMU's start value)"
        items = [i.name for i in var.declaredType.items]
        for modes, names in groups.items():
            line = _line(component, switch, names, [m for m in items if m in modes],
                         bool(modes), f"{mode}{how}")
            if line:
                out.append(f"{label}: component '{component}': {line}")
    return out


def _line(component: str, switch: str, names: list[str], order: list[str], listed: bool,
          mode: str) -> str | None:
    """The warning about ``names``, which act in the items ``order`` of ``switch`` only
    (none: ``listed`` False, the annotation's empty ``modes``); None when the annotation
    names only items the switch does not have (no claim the check can use)."""
    them = "it" if len(names) == 1 else "them"
    verb = "acts" if len(names) == 1 else "act"
    params = ", ".join(f"{component}.{n}" for n in names)
    if not listed:
        return f"{params} {verb} in no {switch}: the FMU does not use {them}"
    if not order:
        return None
    if len(order) == 1:  # one item turns them on: say which
        return (f"{params} {verb} only in {switch} = {order[0]}; {switch} is {mode}; set "
                f"{component}.{switch} = {order[0]} to use {them}")
    where = f"{', '.join(order[:-1])} or {order[-1]}"
    return f"{params} {verb} only in {switch} = {where}; {switch} is {mode}"
