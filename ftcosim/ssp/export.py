"""SSP 1.0 export and import: a scenario as a System Structure Package, and back.

Export (``ftcosim export-ssp SCENARIO -o system.ssp``) writes ``SystemStructure.ssd``
(components with their input/output connectors and units, scalar connections, a
``DefaultExperiment`` with libcosim's fixed-step annotation), one ``.ssv`` parameter set
per component holding the scenario's parameter and start values, and the FMUs under
``resources/``. Signal sources become a generated FMU ``resources/Signals.fmu`` (component
``signals``) wired to the driven inputs, so any SSP tool runs the same closed loop. Timed
events have no SSP form: they are left out and reported by name. What only ftcosim uses
(algorithm, Gauss-Seidel order, what to record) goes into an ``org.ftcosim`` annotation.

Import (:func:`load_ssp`, in :mod:`ftcosim.ssp.load`, used by ``ftcosim run system.ssp``)
reads such an archive, or any flat SSP 1.0 system of FMU components, into the same
:class:`~ftcosim.master.specs.Scenario` a TOML file gives. Without our annotation the algorithm
is Jacobi (what libcosim does).
"""
from __future__ import annotations

import argparse
import hashlib
import io
import math
import tempfile
import textwrap
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.dom import minidom
from xml.etree import ElementTree as ET

from ftcosim.master.overrides import parse_sets, parse_swaps
from ftcosim.master.scenario import load_scenario
from ftcosim.master.specs import Scenario
from ftcosim.ssp.archive import ANNOTATION_TYPE, FMU_TYPE, NS, validate_archive

__all__ = ["ExportReport", "export_ssp", "integer_enum_copy", "register", "add_ssp_parsers",
           "cmd_export_ssp"]

SIGNALS = "signals"
PARAMETER_SET = "parameters"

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


def integer_enum_copy(path: Path) -> bytes:
    """The FMI 2.0 FMU ``path`` with every Enumeration variable declared Integer instead.

    FMI 2.0 sets and gets Enumerations through fmi2SetInteger/fmi2GetInteger, so the
    binary is unaffected; only the declared type changes, which is what libcosim (which
    ignores FMI 2.0 Enumeration variables) needs to set a parameter such as ``mode``.
    """
    with zipfile.ZipFile(path) as zin:
        entries = [(info, zin.read(info)) for info in zin.infolist()]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                for sv in root.iter("ScalarVariable"):
                    enum = sv.find("Enumeration")
                    if enum is not None:
                        attrs = {k: v for k, v in enum.attrib.items()
                                 if k in ("start", "min", "max", "quantity")}
                        sv.remove(enum)
                        ET.SubElement(sv, "Integer", attrs)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(info, data)
    return out.getvalue()


def _enum_notes(report: ExportReport, name: str, settings: list[tuple[Any, Any]],
                integer_enums: bool) -> None:
    for var, value in settings:
        if var.type != "Enumeration":
            continue
        if integer_enums:
            report.notes.append(f"{name}.{var.name} = {value}: declared Integer in the "
                                "archive's copy of the FMU, so libcosim sets it")
        elif value == var.start:
            report.notes.append(f"{name}.{var.name} = {value} is an Enumeration, which "
                                "libcosim ignores; it equals the FMU's start value")
        else:
            report.notes.append(f"{name}.{var.name} = {value} is an Enumeration, which "
                                f"libcosim ignores: libcosim runs with the start value "
                                f"{var.start} (export with --integer-enums to avoid this)")


def export_ssp(scenario: str | Path, out: str | Path, *, sets: dict[str, Any] | None = None,
               integer_enums: bool = False,
               swap: dict[str, str | Path] | None = None,
               python_signals: bool = False) -> ExportReport:
    """Write ``scenario`` (TOML) as the SSP 1.0 archive ``out``; return what was done.

    With ``integer_enums`` the archive's copies of FMI 2.0 FMUs declare their Enumeration
    variables as Integer (:func:`integer_enum_copy`), so that libcosim can set them.
    ``swap`` replaces components' FMUs (``--fmu comp=path``, as for ``ftcosim run``); the
    settings a new FMU lacks are left out and named in ``notes``. The signal sources
    become a native (C) Signals FMU, or with ``python_signals`` the pythonfmu one (whose
    importer then needs Python with pythonfmu's runtime).
    Raises ScenarioError if the scenario is invalid.
    """
    from ftcosim.fmubuild.sourcefmu import SignalOutput, source_spec
    from ftcosim.master.validate import check

    sc = load_scenario(scenario, sets=sets, swap=swap)
    wiring = check(sc)
    exp = sc.experiment
    out = Path(out)
    report = ExportReport(out, list(sc.components), len(wiring.connections), None)
    report.notes += [w for w in wiring.warnings
                     if any(f"component '{n}':" in w for n in wiring.dropped)]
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
        fmi2 = md.fmiVersion.startswith("2.")
        rewrite = integer_enums and fmi2 and any(v.type == "Enumeration"
                                                 for v in md.modelVariables)
        if arc not in files:
            files[arc] = integer_enum_copy(spec.fmu) if rewrite else spec.fmu
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=name, type=FMU_TYPE,
                             source=arc)
        _connectors(comp, md, units, report, name, enum_as_integer=rewrite)
        if not fmi2:
            report.notes.append(f"{name} is FMI {md.fmiVersion}: libcosim (libcosimpy 0.0.6) "
                                "refuses it ('Unsupported FMI version'); ftcosim runs it")
        settings = wiring.settings.get(name, [])
        _enum_notes(report, name, settings, rewrite)
        if settings:
            ssv = f"resources/{name}.ssv"
            # One set name for every component: ecos applies only the set named in
            # init(), so a shared name lets init(0, "parameters") apply them all.
            files[ssv] = _ssv(PARAMETER_SET, settings)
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

        sig_arc = "resources/Signals.fmu"
        while sig_arc in files:  # a component FMU of that name already
            sig_arc = sig_arc.replace(".fmu", "_.fmu")
        with tempfile.TemporaryDirectory(prefix="ftcosim-ssp-") as tmp:
            fmu = _build_signals(outputs, Path(tmp) / "Signals.fmu", sc, python_signals,
                                 report, sig_name)
            files[sig_arc] = fmu.read_bytes()
            # Connectors and units from its model description, as for any other FMU.
            sig_md = read_model_description(str(fmu))
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=sig_name, type=FMU_TYPE,
                             source=sig_arc)
        _connectors(comp, sig_md, units, report, sig_name)
        report.signals_fmu = sig_name
        report.components.append(sig_name)
        report.connections += len(wiring.signals)
    report.left_out = [_describe_event(i + 1, ev) for i, ev in enumerate(sc.events)]
    report.notes += _ecos_notes(wiring.settings)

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
        from ftcosim.master.system import step_order

        # Stepped last in Gauss-Seidel, the Signals FMU hands every consumer f(t_k) for the
        # step from t_k, as the master's own sources do; stepped first it would be f(t_k+1).
        order = [*step_order(wiring), report.signals_fmu]
    _annotation(root, sc, report, order)

    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _pretty(root))
        for arc, data in sorted(files.items()):
            zf.writestr(arc, data if isinstance(data, bytes) else Path(data).read_bytes())
    validate_archive(out)
    return report


def _ecos_notes(settings: dict[str, list[Any]]) -> list[str]:
    """ecos (ecospy 0.7) applies one parameter set, the one named in ``init``."""
    if not any(settings.values()):
        return []
    return [f'ecos applies the parameter bindings only when asked: '
            f'EcosSimulation(...).init(0, "{PARAMETER_SET}")']


def _build_signals(outputs: list[Any], dest: Path, sc: Scenario, python: bool,
                   report: ExportReport, name: str) -> Path:
    """The Signals FMU: native (C) by default, pythonfmu on request (noted)."""
    from ftcosim.fmubuild.nativesignals import build_native_signals_fmu
    from ftcosim.fmubuild.sourcefmu import build_signals_fmu

    exp = sc.experiment
    build = build_signals_fmu if python else build_native_signals_fmu
    if python:
        report.notes.append(f"{name} is a pythonfmu FMU (--python-signals): its importer "
                            "needs Python with numpy and pythonfmu's runtime")
    return build(outputs, dest, scenario=sc.path.name,
                 experiment=(exp.start, exp.stop, exp.step))


def _connectors(comp: ET.Element, md: Any, units: dict[str, Any], report: ExportReport,
                name: str, enum_as_integer: bool = False) -> None:
    connectors = ET.SubElement(comp, _q("ssd", "Connectors"))
    unit_defs = {u.name: u.baseUnit for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.causality not in ("input", "output"):
            continue
        vtype = "Integer" if enum_as_integer and v.type == "Enumeration" else v.type
        if vtype not in _CONNECTOR_TYPES:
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
        ET.SubElement(c, _q("ssc", vtype), attrs)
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


# -- command line --------------------------------------------------------------------
_EXAMPLES = """examples:
  ftcosim export-ssp scenarios/paper.toml -o out/paper.ssp
  ftcosim export-ssp scenarios/paper_fdsc.toml -o out/fdsc.ssp --integer-enums
  ftcosim export-ssp scenarios/paper.toml -o out/cplant.ssp --fmu plant=out/swap/CPlant.fmu
  ftcosim run out/paper.ssp --stop 2
"""


def cmd_export_ssp(args: argparse.Namespace) -> int:
    out = Path(args.output) if args.output else Path(args.scenario).with_suffix(".ssp")
    report = export_ssp(args.scenario, out, sets=parse_sets(args.set),
                        integer_enums=args.integer_enums, swap=parse_swaps(args.fmu),
                        python_signals=args.python_signals)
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
                       description=textwrap.fill(
                           "Write a scenario as an SSP 1.0 archive (the FMUs, a "
                           "SystemStructure.ssd and one .ssv parameter set) that libcosim "
                           "and ftcosim run read; signal sources become a generated Signals "
                           "FMU, timed events are left out and named.", 88),
                       epilog=_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("-o", "--output", help="archive to write (default: SCENARIO.ssp)")
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", default=[],
                   help="set a parameter before exporting; repeatable")
    p.add_argument("--fmu", action="append", metavar="COMP=FMU", default=[],
                   help="put this FMU file in the archive for component COMP (as for "
                        "ftcosim run); repeatable")
    p.add_argument("--integer-enums", action="store_true",
                   help="declare Enumeration variables Integer in the archive's FMI 2.0 FMU "
                        "copies, so that libcosim (which ignores Enumerations) sets them")
    p.add_argument("--python-signals", action="store_true",
                   help="signal sources as a pythonfmu FMU instead of the native (C) one")
    p.set_defaults(func=cmd_export_ssp)


add_ssp_parsers = register

