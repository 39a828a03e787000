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
        for modes, names in groups.items():
            order = [i.name for i in var.declaredType.items if i.name in modes]
            verb = "acts" if len(names) == 1 else "act"
            listed = ", ".join(f"{component}.{n}" for n in names)
            if not order:  # modes="": the FMU uses the value in none of them
                out.append(f"{label}: component '{component}': {listed} {verb} in no "
                           f"{switch}: the FMU does not use {'it' if len(names) == 1 else 'them'}")
                continue
            # a one-mode group says which value turns the parameters on
            hint = (f"; set {component}.{switch} = {order[0]} to use "
                    f"{'it' if len(names) == 1 else 'them'}" if len(order) == 1 else "")
            where = order[0] if len(order) == 1 else \
                f"{', '.join(order[:-1])} or {order[-1]}"
            out.append(f"{label}: component '{component}': {listed} {verb} only in "
                       f"{switch} = {where}; {switch} is {mode}{how}{hint}")
    return out
