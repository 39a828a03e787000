"""SSP 1.0 export and import: a scenario as a System Structure Package, and back.

Export (``ftcosim export-ssp SCENARIO -o system.ssp``) writes ``SystemStructure.ssd``
(components with their input/output connectors and units, scalar connections, a
``DefaultExperiment`` with libcosim's fixed-step annotation), one ``.ssv`` parameter set
per component holding the scenario's parameter and start values, and the FMUs under
``resources/``. Signal sources become a generated FMU ``resources/Signals.fmu`` (component
``signals``) wired to the driven inputs, so any SSP tool runs the same closed loop. Timed
events have no SSP form: they are left out and reported by name. What only ftcosim uses
(algorithm, Gauss-Seidel order, what to record) goes into an ``org.ftcosim`` annotation.

Import (:func:`load_ssp`, used by ``ftcosim run system.ssp``) reads such an archive, or any
flat SSP 1.0 system of FMU components, into the same :class:`~ftcosim.scenario.Scenario` a
TOML file gives. Without our annotation the algorithm is Jacobi (what libcosim does).
"""
from __future__ import annotations

import argparse
import atexit
import hashlib
import math
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.dom import minidom
from xml.etree import ElementTree as ET

from .errors import ScenarioError
from .scenario import Scenario, load_scenario

__all__ = ["ExportReport", "export_ssp", "load_ssp", "register", "add_ssp_parsers",
           "cmd_export_ssp", "NS"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "ftc": "urn:ftcosim:ssp-annotation:1",
}
for _prefix, _uri in NS.items():
    # libcosim reads the SSD with boost::property_tree: it matches the literal prefixes
    # "ssd:", "ssc:", "ssv:", "osp:", so these exact prefixes must be written.
    ET.register_namespace(_prefix, _uri)

FMU_TYPE = "application/x-fmu-sharedlibrary"
ANNOTATION_TYPE = "org.ftcosim"
SIGNALS = "signals"
_CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")  # libcosim rejects the others


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


@dataclass
class ExportReport:
    """What :func:`export_ssp` wrote and what it could not express."""

    path: Path
    components: list[str]
    connections: int
    signals_fmu: str | None
    left_out: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# -- export ------------------------------------------------------------------------
def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _unit_element(units: dict[str, Any], parent: ET.Element) -> None:
    node = ET.SubElement(parent, _q("ssd", "Units"))
    for name in sorted(units):
        u = ET.SubElement(node, _q("ssc", "Unit"), name=name)
        bu = units[name]
        attrs = {k: str(getattr(bu, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                 if bu is not None and getattr(bu, k)}
        if bu is not None and bu.factor != 1.0:
            attrs["factor"] = repr(float(bu.factor))
        if bu is not None and bu.offset != 0.0:
            attrs["offset"] = repr(float(bu.offset))
        ET.SubElement(u, _q("ssc", "BaseUnit"), attrs)


def _ssv(name: str, settings: list[tuple[Any, Any]]) -> bytes:
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for var, value in settings:
        p = ET.SubElement(params, _q("ssv", "Parameter"), name=var.name)
        # An FMI Enumeration goes out as its Integer value: libcosim has no ssv:Enumeration.
        kind = "Integer" if var.type == "Enumeration" else var.type
        ET.SubElement(p, _q("ssv", kind), value=_fmt(value))
    return _pretty(root)


def _pretty(root: ET.Element) -> bytes:
    text = minidom.parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(
        indent="  ", encoding="UTF-8")
    return b"\n".join(line for line in text.splitlines() if line.strip()) + b"\n"


def _resource_names(specs: dict[str, Path]) -> dict[Path, str]:
    """Archive name per distinct FMU file: ``resources/<stem>.fmu``, suffixed on clashes."""
    names: dict[Path, str] = {}
    taken: dict[str, str] = {}
    for path in specs.values():
        path = path.resolve()
        if path in names:
            continue
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        stem, n = path.stem, 1
        while (arc := f"resources/{stem}{'' if n == 1 else f'_{n}'}.fmu") in taken \
                and taken[arc] != digest:
            n += 1
        taken[arc] = digest
        names[path] = arc
    return names


def _describe_event(i: int, ev: Any) -> str:
    window = f"from {ev.start:g} s" + ("" if math.isinf(ev.stop) else f" to {ev.stop:g} s")
    return f"event #{i} on '{ev.target}' ({ev.action} {ev.value:g} {window})"


def export_ssp(scenario: str | Path, out: str | Path, *,
               sets: dict[str, Any] | None = None) -> ExportReport:
    """Write ``scenario`` (TOML) as the SSP 1.0 archive ``out``; return what was done.

    Raises ScenarioError if the scenario is invalid.
    """
    from .sourcefmu import SignalOutput, build_signals_fmu, source_spec
    from .validate import check

    sc = load_scenario(scenario, sets=sets)
    wiring = check(sc)
    exp = sc.experiment
    out = Path(out)
    report = ExportReport(out, list(sc.components), len(wiring.connections), None)
    resources = _resource_names({n: s.fmu for n, s in sc.components.items()})

    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0",
                      name=sc.path.stem)
    system = ET.SubElement(root, _q("ssd", "System"), name=sc.path.stem)
    if sc.resolved.get("description"):
        system.set("description", str(sc.resolved["description"]))
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    units: dict[str, Any] = {}
    files: dict[str, bytes | Path] = {}
    for name, spec in sc.components.items():
        md = wiring.models[name]
        arc = resources[spec.fmu.resolve()]
        files[arc] = spec.fmu
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=name, type=FMU_TYPE,
                             source=arc)
        _connectors(comp, md, units, report, name)
        if md.fmiVersion.startswith("3."):
            report.notes.append(f"{name} is FMI {md.fmiVersion}: libcosim (libcosimpy 0.0.6) "
                                "refuses it ('Unsupported FMI version'); ftcosim runs it")
        settings = wiring.settings.get(name, [])
        for var, value in settings:
            if var.type == "Enumeration":
                report.notes.append(
                    f"{name}.{var.name} = {value} is an Enumeration: written as ssv:Integer; "
                    "libcosim ignores FMI 2.0 Enumeration variables and keeps the FMU's "
                    f"start value {var.start}")
        if settings:
            ssv = f"resources/{name}.ssv"
            files[ssv] = _ssv(f"{name} parameters", settings)
            bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            ET.SubElement(bindings, _q("ssd", "ParameterBinding"), source=ssv)

    pairs = [(s.component, s.var.name, d.component, d.var.name) for s, d in wiring.connections]
    if wiring.signals:
        sig_name = SIGNALS
        while sig_name in sc.components:
            sig_name += "_"
        outputs = []
        for port, source in wiring.signals:
            kind, params = source_spec(source)
            unit = getattr(port.var, "unit", None) or (
                getattr(port.var.declaredType, "unit", None) if port.var.declaredType else None)
            outputs.append(SignalOutput(port.name, unit, kind, params))
            pairs.append((sig_name, port.name, port.component, port.var.name))
        from fmpy import read_model_description

        with tempfile.TemporaryDirectory(prefix="ftcosim-ssp-") as tmp:
            fmu = build_signals_fmu(outputs, Path(tmp) / "Signals.fmu", scenario=sc.path.name,
                                    experiment=(exp.start, exp.stop, exp.step))
            files["resources/Signals.fmu"] = fmu.read_bytes()
            # Connectors and units from its model description, as for any other FMU.
            sig_md = read_model_description(str(fmu))
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=sig_name, type=FMU_TYPE,
                             source="resources/Signals.fmu")
        _connectors(comp, sig_md, units, report, sig_name)
        report.signals_fmu = sig_name
        report.components.append(sig_name)
        report.connections += len(wiring.signals)
    report.left_out = [_describe_event(i + 1, ev) for i, ev in enumerate(sc.events)]

    if pairs:
        conns = ET.SubElement(system, _q("ssd", "Connections"))
        for se, sconn, ee, econn in pairs:
            ET.SubElement(conns, _q("ssd", "Connection"), startElement=se,
                          startConnector=sconn, endElement=ee, endConnector=econn)
    if units:
        _unit_element(units, root)
    _default_experiment(root, exp)
    order = sc.experiment.order
    if report.signals_fmu:
        from .system import step_order

        # Stepped last in Gauss-Seidel, the Signals FMU hands every consumer f(t_k) for the
        # step from t_k, as the master's own sources do; stepped first it would be f(t_k+1).
        order = [*step_order(wiring), report.signals_fmu]
    _annotation(root, sc, report, order)

    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _pretty(root))
        for arc, data in sorted(files.items()):
            zf.writestr(arc, data if isinstance(data, bytes) else Path(data).read_bytes())
    _validate_archive(out)
    return report


def _connectors(comp: ET.Element, md: Any, units: dict[str, Any], report: ExportReport,
                name: str) -> None:
    connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
    unit_defs = {u.name: u.baseUnit for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.causality not in ("input", "output"):
            continue
        if v.type not in _CONNECTOR_TYPES:
            report.notes.append(f"{name}.{v.name}: {v.type} {v.causality} has no connector "
                                "(SSP tools such as libcosim reject it)")
            continue
        c = ET.SubElement(connectors, _q("ssd", "Connector"), name=v.name, kind=v.causality)
        attrs = {}
        unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None)
                                            if v.declaredType is not None else None)
        if v.type == "Real" and unit:
            attrs["unit"] = unit
            units.setdefault(unit, unit_defs.get(unit))
        ET.SubElement(c, _q("ssc", v.type), attrs)
    if not len(connectors):
        comp.remove(connectors)


def _default_experiment(root: ET.Element, exp: Any) -> None:
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(exp.start),
                       stopTime=repr(exp.stop))
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type="com.opensimulationplatform")
    alg = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(exp.step))


def _annotation(root: ET.Element, sc: Scenario, report: ExportReport,
                order: list[str] | None) -> None:
    exp = sc.experiment
    ann = ET.SubElement(ET.SubElement(root, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type=ANNOTATION_TYPE)
    node = ET.SubElement(ann, _q("ftc", "Scenario"), source=sc.path.name,
                         algorithm=exp.algorithm, step=repr(exp.step),
                         recordEvery=str(sc.record.every))
    if order:
        node.set("order", " ".join(order))
    for var in sc.record.variables or []:
        ET.SubElement(node, _q("ftc", "Record"), variable=var)
    for item in report.left_out:
        ET.SubElement(node, _q("ftc", "LeftOut"), what=item)


def _validate_archive(path: Path) -> None:
    """fmpy's SSP reader validates the SSD and every referenced SSV against the schemas."""
    from fmpy.ssp.ssd import read_ssd

    try:
        read_ssd(str(path), validate=True)
    except Exception as exc:  # fmpy raises bare Exception with the schema messages
        raise ScenarioError(f"{path.name}: {exc}") from None


# -- import ------------------------------------------------------------------------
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
            values.update(_parameter_set(ET.parse(path).getroot(), f"{where} ({src})",
                                         problems))
        for ps in b.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            values.update(_parameter_set(ps, where, problems))
    return values


def _read_annotation(root: ET.Element) -> ET.Element | None:
    for ann in root.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == ANNOTATION_TYPE:
            return ann.find("ftc:Scenario", NS)
    return None


def _experiment_doc(root: ET.Element, ours: ET.Element | None) -> dict[str, Any]:
    doc: dict[str, Any] = {"algorithm": "jacobi"}
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        for key, attr in (("start", "startTime"), ("stop", "stopTime")):
            if de.get(attr) is not None:
                doc[key] = float(de.get(attr))
        fixed = de.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                        NS)
        if fixed is not None and fixed.get("baseStepSize"):
            doc["step"] = float(fixed.get("baseStepSize"))
    if ours is not None:
        doc["algorithm"] = ours.get("algorithm", "jacobi")
        if ours.get("step"):
            doc["step"] = float(ours.get("step"))
        if ours.get("order"):
            doc["order"] = ours.get("order").split()
    return doc


def _extract(path: Path) -> Path:
    if not zipfile.is_zipfile(path):
        raise ScenarioError(f"{path.name}: not an SSP archive (not a zip file)")
    folder = Path(tempfile.mkdtemp(prefix=f"ftcosim-ssp-{path.stem}-"))
    _EXTRACTED.append(str(folder))
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            target = (folder / info.filename).resolve()
            if folder.resolve() not in target.parents and target != folder.resolve():
                raise ScenarioError(f"{path.name}: archive entry {info.filename!r} points "
                                    "outside the archive")
        zf.extractall(folder)
    if not (folder / "SystemStructure.ssd").is_file():
        raise ScenarioError(f"{path.name}: no SystemStructure.ssd at the archive root")
    return folder


def load_ssp(path: str | Path, *, stop: float | None = None, step: float | None = None,
             algorithm: str | None = None, sets: dict[str, Any] | None = None) -> Scenario:
    """Read the SSP archive ``path`` into a :class:`Scenario` (same overrides as TOML).

    Supports one flat system of FMU components with scalar connections and parameter
    bindings (external ``.ssv`` or inline). Raises ScenarioError listing every problem.
    """
    from . import scenario as S
    from .validate import read_fmu

    path = Path(path).resolve()
    label = path.name
    if not path.is_file():
        raise ScenarioError(f"{label}: SSP file not found: {path}")
    folder = _extract(path)
    _validate_archive(path)
    root = ET.parse(folder / "SystemStructure.ssd").getroot()
    problems: list[str] = []
    system = root.find("ssd:System", NS)
    ours = _read_annotation(root)
    components: dict[str, Any] = {}
    for el in system.findall("ssd:Elements/*", NS):
        kind = el.tag.rpartition("}")[2]
        if kind != "Component":
            problems.append(f"{label}: element {kind} '{el.get('name')}': only a flat system "
                            "of FMU components is supported")
            continue
        name, src = el.get("name"), el.get("source", "")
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
        for var, value in values.items():
            (params if causality.get(var) == "parameter" else start)[var] = value
        components[name] = {"fmu": str(fmu), "parameters": params, "start": start}
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        se, ee = c.get("startElement"), c.get("endElement")
        if se is None or ee is None:
            problems.append(f"{label}: connection {c.get('startConnector')} -> "
                            f"{c.get('endConnector')}: connections to the system's own "
                            "connectors are not supported")
            continue
        if len(c):
            problems.append(f"{label}: connection {se}.{c.get('startConnector')} -> "
                            f"{ee}.{c.get('endConnector')}: transformations are not supported")
        connections.append([f"{se}.{c.get('startConnector')}", f"{ee}.{c.get('endConnector')}"])
    doc: dict[str, Any] = {"experiment": _experiment_doc(root, ours), "components": components,
                           "connections": connections}
    if system.get("description"):
        doc["description"] = system.get("description")
    if ours is not None:
        record: dict[str, Any] = {"every": int(ours.get("recordEvery", "1"))}
        variables = [r.get("variable") for r in ours.findall("ftc:Record", NS)]
        if variables:
            record["variables"] = variables
        doc["record"] = record
    problems += S._apply_overrides(doc, label, stop, step, algorithm, sets)
    c = S._Checker(label)
    c.problems.extend(problems)
    scenario = Scenario(path=path, experiment=S._experiment(c, doc),
                        components=S._components(c, doc), connections=S._connections(c, doc),
                        signals=[], events=[], record=S._record(c, doc), resolved=doc)
    if c.problems:
        raise ScenarioError(c.problems)
    return scenario


# -- command line --------------------------------------------------------------------
_EXAMPLES = """examples:
  ftcosim export-ssp scenarios/paper.toml -o out/paper.ssp
  ftcosim export-ssp scenarios/paper.toml -o out/fdsc.ssp --set controller.mode=fdsc
  ftcosim run out/paper.ssp --stop 2
"""


def cmd_export_ssp(args: argparse.Namespace) -> int:
    from .cli import _parse_sets

    out = Path(args.output) if args.output else Path(args.scenario).with_suffix(".ssp")
    report = export_ssp(args.scenario, out, sets=_parse_sets(args.set))
    print(f"wrote {report.path}: {len(report.components)} components "
          f"({', '.join(report.components)}), {report.connections} connections"
          + (f"; signal sources as generated FMU component '{report.signals_fmu}'"
             if report.signals_fmu else ""))
    for item in report.left_out:
        print(f"  left out (no SSP form): {item}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0


def register(sub: Any) -> None:
    """Add ``export-ssp`` to the ``ftcosim`` subcommands (found via cli.PLUGIN_MODULES)."""
    p = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive",
                       epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("-o", "--output", help="archive to write (default: SCENARIO.ssp)")
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", default=[],
                   help="set a parameter before exporting; repeatable")
    p.set_defaults(func=cmd_export_ssp)


add_ssp_parsers = register
