"""Build the component FMUs with pythonfmu and complete their model descriptions.

pythonfmu 0.7.0 writes a model description that fmpy's validator rejects (no
``InitialUnknowns``) and that lacks units, output dependencies and explicit
variabilities. The interface tables in ``components/<name>/<name>_interface.py`` hold
all of that, so the model description is completed from them here, then validated.
"""
from __future__ import annotations

import hashlib
import importlib
import io
import re
import sys
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from xml.dom import minidom
from xml.etree import ElementTree as ET

import components

__all__ = ["COMPONENTS", "BuildError", "build_all", "build_one", "expected_guid", "is_stale",
           "load_interface", "COMPONENTS_DIR",
           "interface_rows", "range_attributes"]

COMPONENTS_DIR = Path(components.__file__).resolve().parent
SUPPORT = COMPONENTS_DIR / "ftcfmu_support.py"
CORE = COMPONENTS_DIR / "ftcfmu_core.py"  # shared by the FMI 2 and FMI 3 layers
# Fixed namespace so that the GUID is a pure function of the bundled sources.
_GUID_NAMESPACE = uuid.UUID("6f1c2a52-3b7e-4d0c-9a55-0c7a2f1e9b41")


class BuildError(RuntimeError):
    """An FMU could not be built or its model description is invalid."""


@dataclass(frozen=True)
class Component:
    """Where one FMU's sources are: its folder, wrapper script and bundled modules."""

    folder: str
    script: str
    modules: tuple[str, ...]  # paths relative to COMPONENTS_DIR, bundled at top level

    @property
    def interface_module(self) -> str:
        return f"{self.folder}_interface"

    def sources(self) -> list[Path]:
        """The Python files bundled under ``resources/``: wrapper, support, modules."""
        return [COMPONENTS_DIR / self.folder / self.script, SUPPORT, CORE,
                *(COMPONENTS_DIR / m for m in self.modules)]

    def documentation(self) -> list[Path]:
        """Files bundled under ``documentation/`` (reference results)."""
        doc = COMPONENTS_DIR / self.folder / "documentation"
        return sorted(p for p in doc.rglob("*") if p.is_file()) if doc.is_dir() else []


COMPONENTS: dict[str, Component] = {
    "Plant": Component("plant", "Plant.py", ("plant/plant_model.py", "plant/plant_interface.py")),
    "Actuator": Component("actuator", "Actuator.py",
                          ("actuator/actuator_model.py", "actuator/actuator_interface.py")),
    "Controller": Component("controller", "Controller.py",
                            ("controller/controller_model.py",
                             "controller/controller_interface.py",
                             "plant/plant_model.py", "actuator/actuator_model.py")),
    "Reference": Component("reference", "Reference.py",
                           ("reference/reference_model.py",
                            "reference/reference_interface.py")),
}


def load_interface(name: str) -> ModuleType:
    """The interface table module of component ``name`` (e.g. "Plant")."""
    comp = COMPONENTS[name]
    return importlib.import_module(f"components.{comp.folder}.{comp.interface_module}")


def expected_guid(name: str) -> str:
    """GUID of the FMU built from the current sources (a hash of every bundled file,
    documentation included, so that regenerated reference results make a rebuild)."""
    import pythonfmu

    digest = hashlib.sha256(pythonfmu.__version__.encode())
    comp = COMPONENTS[name]
    for path in [*comp.sources(), *comp.documentation()]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest.hexdigest())) + "}"


def is_stale(name: str, fmu_dir: Path) -> bool:
    """True when ``fmu_dir/<name>.fmu`` is missing or was built from other sources."""
    path = Path(fmu_dir) / f"{name}.fmu"
    if not path.is_file():
        return True
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (zipfile.BadZipFile, KeyError, ET.ParseError):
        return True
    return root.get("guid") != expected_guid(name)


# -- units ---------------------------------------------------------------------
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
            "W": {"kg": 1, "m": 2, "s": -3}}
_FACTOR = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def unit_exponents(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit string such as ``N.m``, ``rad/s2`` or ``1/s``."""
    exps: dict[str, int] = {}
    num, _, den = unit.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for factor in filter(None, part.split(".")):
            if factor == "1":
                continue
            m = _FACTOR.match(factor)
            if m is None:
                raise BuildError(f"unit {unit!r}: cannot read factor {factor!r}")
            sym, power = m.group(1), int(m.group(2) or 1)
            base = {sym: 1} if sym in _BASE else _DERIVED.get(sym)
            if base is None:
                raise BuildError(f"unit {unit!r}: unknown symbol {sym!r}")
            for b, e in base.items():
                exps[b] = exps.get(b, 0) + sign * power * e
    return {b: e for b, e in exps.items() if e}


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # shortest text that reads back as the same double
    return str(value)


# -- model description completion ---------------------------------------------
def complete_model_description(xml: bytes, itf: ModuleType, guid: str,
                               needs_execution_tool: bool = True) -> bytes:
    """Return the model description completed from the interface table ``itf``.

    ``needs_execution_tool``: a pythonfmu FMU needs one (a Python with numpy in the
    importing process), a native FMU does not.
    """
    root = ET.fromstring(xml)
    root.set("guid", guid)
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    state = "true" if getattr(itf, "CAN_GET_AND_SET_STATE", False) else "false"
    cs.set("needsExecutionTool", "true" if needs_execution_tool else "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canInterpolateInputs", "false")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    cs.set("canGetAndSetFMUstate", state)
    cs.set("canSerializeFMUstate", state)

    rows = interface_rows(itf)
    svs = root.find("ModelVariables").findall("ScalarVariable")
    if [sv.get("name") for sv in svs] != [r["name"] for r in rows]:
        raise BuildError(f"{itf.MODEL_NAME}: registered variables differ from the interface table")
    _insert_type_and_unit_definitions(root, rows, getattr(itf, "ENUMERATIONS", {}))
    for sv, row in zip(svs, rows):
        _complete_variable(sv, row)
    _complete_structure(root.find("ModelStructure"), rows)
    return pretty_xml(root)


def insert_unit_definitions(root: ET.Element, rows: list[dict]) -> int:
    """Insert ``UnitDefinitions`` for the table's units; return where the next element goes.

    FMI 2.0 and 3.0 both order: CoSimulation, UnitDefinitions, TypeDefinitions, ...
    """
    pos = list(root).index(root.find("CoSimulation")) + 1
    units = sorted({r["unit"] for r in rows if r.get("unit")})
    if units:
        udefs = ET.Element("UnitDefinitions")
        for u in units:
            ET.SubElement(ET.SubElement(udefs, "Unit", name=u), "BaseUnit",
                          {b: str(e) for b, e in unit_exponents(u).items()})
        root.insert(pos, udefs)
        pos += 1
    return pos


def pretty_xml(root: ET.Element) -> bytes:
    """The model description as indented UTF-8 XML without blank lines."""
    text = minidom.parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(
        indent="  ", encoding="UTF-8")
    return b"\n".join(line for line in text.splitlines() if line.strip()) + b"\n"


def _insert_type_and_unit_definitions(root: ET.Element, rows: list[dict],
                                      enums: dict[str, tuple[str, ...]]) -> None:
    pos = insert_unit_definitions(root, rows)
    if enums:
        tdefs = ET.Element("TypeDefinitions")
        for tname, items in enums.items():
            enum = ET.SubElement(ET.SubElement(tdefs, "SimpleType", name=tname), "Enumeration")
            for value, item in enumerate(items, start=1):
                ET.SubElement(enum, "Item", name=item, value=str(value))
        root.insert(pos, tdefs)


def interface_rows(itf: ModuleType) -> list[dict]:
    """The table's rows with their declared ``min`` / ``max`` (``itf.RANGES``) merged in."""
    ranges = getattr(itf, "RANGES", {})
    unknown = sorted(set(ranges) - {r["name"] for r in itf.VARIABLES})
    if unknown:
        raise BuildError(f"{itf.MODEL_NAME}: RANGES names unknown variables {unknown}")
    rows = []
    for row in itf.VARIABLES:
        lo, hi = ranges.get(row["name"], (None, None))
        rows.append({**row, **({"min": lo} if lo is not None else {}),
                     **({"max": hi} if hi is not None else {})})
    return rows


def range_attributes(row: dict) -> dict[str, str]:
    """The row's declared ``min`` / ``max`` as model-description attributes."""
    return {key: _fmt(float(row[key]) if row["type"] == "Real" else int(row[key]))
            for key in ("min", "max") if row.get(key) is not None}


def _complete_variable(sv: ET.Element, row: dict) -> None:
    causality = row["causality"]
    sv.set("variability", row["variability"])
    sv.attrib.pop("initial", None)
    for child in list(sv):
        sv.remove(child)
    attrs: dict[str, str] = {}
    if row["type"] == "Enumeration":
        attrs["declaredType"] = row["declared_type"]
    if row.get("unit"):
        attrs["unit"] = row["unit"]
    attrs.update(range_attributes(row))
    if causality in ("input", "parameter") or row.get("initial") == "exact":
        attrs["start"] = _fmt(row["start"])
    if causality == "output":
        sv.set("initial", row.get("initial", "calculated"))
    elif causality == "calculatedParameter":
        sv.set("initial", "calculated")
    ET.SubElement(sv, row["type"], attrs)


def _complete_structure(structure: ET.Element, rows: list[dict]) -> None:
    index = {r["name"]: i + 1 for i, r in enumerate(rows)}
    for child in list(structure):
        structure.remove(child)
    outputs = [r for r in rows if r["causality"] == "output"]
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for r in outputs:
            deps = " ".join(str(index[d]) for d in r["depends_on"])
            ET.SubElement(node, "Unknown", index=str(index[r["name"]]), dependencies=deps)
    initial = [r for r in rows if (r["causality"] == "output" and r.get("initial") != "exact")
               or r["causality"] == "calculatedParameter"]
    if initial:
        node = ET.SubElement(structure, "InitialUnknowns")
        for r in initial:
            # No dependencies attribute: the initial value may depend on every known.
            ET.SubElement(node, "Unknown", index=str(index[r["name"]]))


def _rewrite_zip(path: Path, md: bytes) -> None:
    with zipfile.ZipFile(path) as zin:
        entries = [(i, zin.read(i)) for i in zin.infolist()]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in sorted(entries, key=lambda e: e[0].filename):
            if info.filename == "modelDescription.xml":
                data = md
            zi = zipfile.ZipInfo(info.filename, date_time=(2022, 4, 23, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = 0o644 << 16
            zout.writestr(zi, data)
    path.write_bytes(buf.getvalue())


def build_one(name: str, dest: Path) -> Path:
    """Build ``dest/<name>.fmu``, complete and validate its model description."""
    from fmpy.validation import validate_fmu
    from pythonfmu import FmuBuilder

    comp = COMPONENTS[name]
    folder = COMPONENTS_DIR / comp.folder
    for p in {str(COMPONENTS_DIR), *(str((COMPONENTS_DIR / m).parent) for m in comp.modules)}:
        if p not in sys.path:
            sys.path.insert(0, p)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    doc = folder / "documentation"
    fmu = FmuBuilder.build_FMU(
        folder / comp.script, dest=dest / f"{name}.fmu",
        project_files=[SUPPORT, CORE, *(COMPONENTS_DIR / m for m in comp.modules)],
        documentation_folder=doc if doc.is_dir() else None)
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zf:
        md = zf.read("modelDescription.xml")
    _rewrite_zip(fmu, complete_model_description(md, load_interface(name), expected_guid(name)))
    problems = validate_fmu(str(fmu))
    if problems:
        raise BuildError(f"{fmu}: fmpy.validation.validate_fmu reports {len(problems)} "
                         "problem(s): " + "; ".join(problems))
    return fmu


def build_all(dest: Path, names: list[str] | None = None, only_stale: bool = False) -> list[Path]:
    """Build the named FMUs (default: all four) into ``dest``; return the paths built."""
    built = []
    for name in names or list(COMPONENTS):
        if only_stale and not is_stale(name, dest):
            continue
        built.append(build_one(name, dest))
    return built
