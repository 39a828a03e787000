"""SSP 1.0 import: an SSP archive read into the same :class:`Scenario` a TOML file gives.

Used by ``ftcosim run system.ssp`` (``load_scenario`` dispatches on the suffix). Reads one
flat system of FMU components: connections between them, parameter bindings (external
``.ssv`` or inline), ``DefaultExperiment`` with libcosim's fixed-step annotation, and our
``org.ftcosim`` annotation (algorithm, order, record) when present; without it the
algorithm is Jacobi, what libcosim does. Everything else is reported, all at once.
"""
from __future__ import annotations

import atexit
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from ftcosim.master.errors import ScenarioError
from ftcosim.master.specs import Scenario
from ftcosim.ssp.archive import ANNOTATION_TYPE, FMU_TYPE, NS, validate_archive

__all__ = ["load_ssp"]

_EXTRACTED: list[str] = []


@atexit.register
def _cleanup() -> None:
    for d in _EXTRACTED:
        shutil.rmtree(d, ignore_errors=True)


def _value(el: ET.Element) -> Any:
    kind = el.tag.rpartition("}")[2]
    text = el.get("value")
    if text is None:
        raise ValueError(f"ssv:{kind} without value")
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    if kind == "Boolean":
        if text not in ("true", "false", "1", "0"):
            raise ValueError(f"Boolean value {text!r}")
        return text in ("true", "1")
    if kind in ("String", "Enumeration"):
        return text  # an Enumeration value is the item name
    raise ValueError(f"parameter type ssv:{kind} is not supported")


def _parameter_set(node: ET.Element, where: str, problems: list[str]) -> dict[str, Any]:
    out = {}
    for p in node.findall("ssv:Parameters/ssv:Parameter", NS):
        typed = [c for c in p if c.tag.startswith("{" + NS["ssv"])]
        if not p.get("name"):
            problems.append(f"{where}: a parameter without a name")
            continue
        try:
            if not typed:
                raise ValueError("no typed value")
            out[p.get("name")] = _value(typed[0])
        except ValueError as exc:
            problems.append(f"{where}: parameter '{p.get('name')}': {exc}")
    return out


def _bindings(comp: ET.Element, folder: Path, name: str,
              problems: list[str]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for b in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        where = f"component '{name}'"
        if b.get("prefix"):
            problems.append(f"{where}: ParameterBinding prefix is not supported")
        src = b.get("source")
        if src is not None:
            path = folder / src
            if not path.is_file():
                problems.append(f"{where}: parameter binding source {src} not in the archive")
                continue
            try:
                root = ET.parse(path).getroot()
            except (ET.ParseError, LookupError) as exc:  # LookupError: unknown encoding
                problems.append(f"{where}: parameter binding source {src}: not well-formed "
                                f"XML: {exc}")
                continue
            values.update(_parameter_set(root, f"{where} ({src})", problems))
        for ps in b.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            values.update(_parameter_set(ps, where, problems))
    return values


def _read_annotation(root: ET.Element) -> ET.Element | None:
    for ann in root.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == ANNOTATION_TYPE:
            return ann.find("ftc:Scenario", NS)
    return None


def _number(el: ET.Element, attr: str, label: str, problems: list[str]) -> float | None:
    """The attribute as a float; a problem naming it when it is not a number."""
    text = el.get(attr)
    try:
        return None if text is None else float(text)
    except ValueError:
        problems.append(f"{label}: {el.tag.rpartition('}')[2]} {attr} = {text!r} is not a "
                        "number")
        return None


def _experiment_doc(root: ET.Element, ours: ET.Element | None, label: str,
                    problems: list[str]) -> dict[str, Any]:
    doc: dict[str, Any] = {"algorithm": "jacobi"}
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        for key, attr in (("start", "startTime"), ("stop", "stopTime")):
            if (value := _number(de, attr, label, problems)) is not None:
                doc[key] = value
        fixed = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                        NS)
        if fixed is not None and fixed.get("baseStepSize"):
            if (value := _number(fixed, "baseStepSize", label, problems)) is not None:
                doc["step"] = value
    if ours is not None:
        doc["algorithm"] = ours.get("algorithm", "jacobi")
        if ours.get("step"):
            if (value := _number(ours, "step", label, problems)) is not None:
                doc["step"] = value
        if ours.get("order"):
            doc["order"] = ours.get("order").split()
    return doc


#: What zipfile and zlib raise for a damaged archive or member (no common base class).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError,
               OSError, ValueError)


def _extract(path: Path) -> Path:
    if not zipfile.is_zipfile(path):
        raise ScenarioError(f"{path.name}: not an SSP archive (not a zip file)")
    folder = Path(tempfile.mkdtemp(prefix=f"ftcosim-ssp-{path.stem}-"))
    _EXTRACTED.append(str(folder))
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                target = (folder / info.filename).resolve()
                if folder.resolve() not in target.parents and target != folder.resolve():
                    raise ScenarioError(f"{path.name}: archive entry {info.filename!r} "
                                        "points outside the archive")
            zf.extractall(folder)
    except _ZIP_ERRORS as exc:
        raise ScenarioError(f"{path.name}: damaged SSP archive: "
                            f"{exc or type(exc).__name__}") from None
    if not (folder / "SystemStructure.ssd").is_file():
        raise ScenarioError(f"{path.name}: no SystemStructure.ssd at the archive root")
    return folder


def _components_of(system: ET.Element, folder: Path, label: str, problems: list[str],
                   unusable: set[str]) -> dict[str, Any]:
    """The system's FMU components as scenario tables; those whose FMU cannot be read go
    into ``unusable`` too (their problem said once, not again by the wiring check)."""
    from ftcosim.master.fmufile import read_fmu

    components: dict[str, Any] = {}
    for el in system.findall("ssd:Elements/*", NS):
        kind = el.tag.rpartition("}")[2]
        if kind != "Component":
            problems.append(f"{label}: element {kind} '{el.get('name')}': only a flat system "
                            "of FMU components is supported")
            continue
        name, src = el.get("name"), el.get("source", "")
        if not name:
            problems.append(f"{label}: a Component without a name ({src})")
            continue
        if el.get("type", FMU_TYPE) != FMU_TYPE:
            problems.append(f"{label}: component '{name}': type {el.get('type')} is not an FMU")
            continue
        fmu = folder / src
        values = _bindings(el, folder, name, problems)
        params, start = {}, {}
        try:
            md = read_fmu(fmu)
            causality = {v.name: v.causality for v in md.modelVariables}
        except ValueError as exc:
            problems.append(f"{label}: component '{name}' ({src}): {exc}")
            causality = {}
            unusable.add(name)
        for var, value in values.items():
            (params if causality.get(var) == "parameter" else start)[var] = value
        components[name] = {"fmu": str(fmu), "parameters": params, "start": start}
    return components


def _connections_of(system: ET.Element, label: str, problems: list[str]) -> list[list[str]]:
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        se, ee = c.get("startElement"), c.get("endElement")
        if se is None or ee is None:
            problems.append(f"{label}: connection {c.get('startConnector')} -> "
                            f"{c.get('endConnector')}: connections to the system's own "
                            "connectors are not supported")
            continue
        if any(t.tag.endswith("Transformation") for t in c):  # not ConnectionGeometry
            problems.append(f"{label}: connection {se}.{c.get('startConnector')} -> "
                            f"{ee}.{c.get('endConnector')}: transformations are not supported")
        connections.append([f"{se}.{c.get('startConnector')}", f"{ee}.{c.get('endConnector')}"])
    return connections


def load_ssp(path: str | Path, *, stop: float | None = None, step: float | None = None,
             algorithm: str | None = None, sets: dict[str, Any] | None = None) -> Scenario:
    """Read the SSP archive ``path`` into a :class:`Scenario` (same overrides as TOML).

    Supports one flat system of FMU components with scalar connections and parameter
    bindings (external ``.ssv`` or inline). Raises ScenarioError listing every problem.
    """
    import ftcosim.master.scenario as S

    path = Path(path).resolve()
    label = path.name
    if not path.is_file():
        raise ScenarioError(f"{label}: SSP file not found: {path}")
    folder = _extract(path)
    validate_archive(path)
    try:
        root = ET.parse(folder / "SystemStructure.ssd").getroot()
    except (ET.ParseError, LookupError) as exc:  # LookupError: an unknown encoding
        raise ScenarioError(f"{label}: SystemStructure.ssd: not well-formed XML: {exc}") \
            from None
    problems: list[str] = []
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError(f"{label}: SystemStructure.ssd has no System")
    ours = _read_annotation(root)
    unusable: set[str] = set()
    components = _components_of(system, folder, label, problems, unusable)
    connections = _connections_of(system, label, problems)
    doc: dict[str, Any] = {"experiment": _experiment_doc(root, ours, label, problems),
                           "components": components, "connections": connections}
    if system.get("description"):
        doc["description"] = system.get("description")
    if ours is not None:
        every = ours.get("recordEvery", "1")
        record: dict[str, Any] = {"every": int(every) if every.strip().isdigit() else every}
        variables = [r.get("variable") for r in ours.findall("ftc:Record", NS)]
        if variables:
            record["variables"] = variables
        doc["record"] = record
    problems += S._apply_overrides(doc, label, stop, step, algorithm, sets)
    c = S.SchemaChecker(label)
    c.problems.extend(problems)
    scenario = Scenario(path=path, experiment=S._experiment(c, doc),
                        components=S._components(c, doc), connections=S._connections(c, doc),
                        signals=[], events=[], record=S._record(c, doc), resolved=doc)
    if c.problems:
        # Partial: the wiring check (check_file) adds the problems of the sound parts.
        unusable |= c.unusable
        for name in unusable:
            scenario.components.pop(name, None)
        scenario.unusable = frozenset(unusable)
        raise ScenarioError(c.problems, partial=scenario)
    return scenario
