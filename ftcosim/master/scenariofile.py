"""Reading scenario files: TOML, ``extends`` chains with their ``drop`` keys, loaders by suffix."""
from __future__ import annotations

import copy
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.master.errors import ScenarioError
from ftcosim.master.specs import Setting

__all__ = ["LOADER_GROUP", "LOADERS", "register_loader"]

#: ``drop = [...]`` in a component table of a scenario that ``extends`` another: inherited
#: parameters and start values removed before the merge (popped, never in the document).
_DROP_KEY = "drop"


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
