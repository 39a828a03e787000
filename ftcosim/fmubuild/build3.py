"""Build FMI 3.0 variants of the component FMUs from the same model code, with pythonfmu3.

The wrapper scripts are written against ``ftcfmu_support`` (pythonfmu, FMI 2). For FMI 3
each script is copied into a temporary folder as ``<Script>_fmi3.py`` with two textual
changes: it imports ``ftcfmu3_support`` (the same ``InterfaceSlave`` API over pythonfmu3)
and its class also names ``Fmi3Slave`` as a base, because pythonfmu3 finds the slave class
with a regular expression on the source (``class X(... Fmi3Slave ...)``), not by
inheritance. The distinct module names keep FMI 2 and FMI 3 FMUs of the same component
apart in one process (shared ``sys.modules``); the model files are byte-identical and are
shared. The model description is then completed from the interface table (units,
variabilities, Enumeration types, output dependencies, InitialUnknowns) and validated.
"""
from __future__ import annotations

import hashlib
import re
import shutil
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from types import ModuleType
from xml.etree import ElementTree as ET

from ftcosim.fmubuild.build import (
    COMPONENTS,
    COMPONENTS_DIR,
    CORE,
    BuildError,
    _fmt,
    _rewrite_zip,
    insert_unit_definitions,
    interface_rows,
    load_interface,
    pretty_xml,
    range_attributes,
)

__all__ = ["SUPPORT3", "build3_one", "build3_all", "expected_token3", "fmi3_script",
           "complete_model_description3"]

SUPPORT3 = COMPONENTS_DIR / "ftcfmu3_support.py"
_NAMESPACE = uuid.UUID("0b7d3c1e-5a8f-4e2b-8c61-3f9e2d4a7b15")
_IMPORT = re.compile(r"^from ftcfmu_support import ([^\n]+)$", re.M)
_TYPE3 = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Enumeration",
          "Boolean": "Boolean", "String": "String"}


def fmi3_script(source: str, class_name: str) -> str:
    """The FMI 3 copy of a wrapper script's text (see the module docstring)."""
    text, n = _IMPORT.subn(r"from ftcfmu3_support import \1, Fmi3Slave", source, count=1)
    if n != 1:
        raise BuildError(f"{class_name}: the wrapper must import from ftcfmu_support "
                         "on one line ('from ftcfmu_support import ...')")
    cls = re.compile(rf"^class {class_name}\(([^)]*)\):", re.M)
    text, n = cls.subn(rf"class {class_name}(\1, Fmi3Slave):", text, count=1)
    if n != 1:
        raise BuildError(f"wrapper script has no 'class {class_name}(...):' line")
    return text


def _script3_name(name: str) -> str:
    return f"{Path(COMPONENTS[name].script).stem}_fmi3.py"


def expected_token3(name: str) -> str:
    """instantiationToken of the FMI 3 FMU built from the current sources."""
    import pythonfmu3

    comp = COMPONENTS[name]
    digest = hashlib.sha256(f"fmi3 {pythonfmu3.__version__}".encode())
    for path in [COMPONENTS_DIR / comp.folder / comp.script, SUPPORT3, CORE,
                 *(COMPONENTS_DIR / m for m in comp.modules)]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return "{" + str(uuid.uuid5(_NAMESPACE, digest.hexdigest())) + "}"


# -- model description completion ---------------------------------------------
def complete_model_description3(xml: bytes, itf: ModuleType, token: str) -> bytes:
    """Return the FMI 3 model description rebuilt around the interface table ``itf``.

    pythonfmu3 0.3.4 writes no units, no ``dependencies``, ``canHandleVariable...`` from
    an unrelated loop variable; everything the table
    knows is rewritten here. Value reference 0 is ``time``, row i has reference i.
    """
    root = ET.fromstring(xml)
    root.set("instantiationToken", token)
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    state = "true" if getattr(itf, "CAN_GET_AND_SET_STATE", False) else "false"
    # needsExecutionTool: the FMU runs only inside a Python with numpy (pythonfmu3).
    for key, value in (("needsExecutionTool", "true"),
                       ("canHandleVariableCommunicationStepSize", "true"),
                       ("canBeInstantiatedOnlyOncePerProcess", "false"),
                       ("canGetAndSetFMUState", state), ("canSerializeFMUState", state)):
        cs.set(key, value)
    rows = interface_rows(itf)
    mv = root.find("ModelVariables")
    names = [v.get("name") for v in mv]
    if names != ["time", *(r["name"] for r in rows)]:
        raise BuildError(f"{itf.MODEL_NAME}: registered variables differ from the interface "
                         f"table: {names}")
    for old in ("UnitDefinitions", "TypeDefinitions"):
        for node in root.findall(old):
            root.remove(node)
    _insert_definitions(root, rows, getattr(itf, "ENUMERATIONS", {}))
    for child in list(mv)[1:]:
        mv.remove(child)
    for vr, row in enumerate(rows, start=1):
        mv.append(_variable(row, vr))
    _structure(root.find("ModelStructure"), rows)
    return pretty_xml(root)


def _insert_definitions(root: ET.Element, rows: list[dict],
                        enums: dict[str, tuple[str, ...]]) -> None:
    pos = insert_unit_definitions(root, rows)
    if enums:
        tdefs = ET.Element("TypeDefinitions")
        for tname, items in enums.items():
            enum = ET.SubElement(tdefs, "EnumerationType", name=tname)
            for value, item in enumerate(items, start=1):
                ET.SubElement(enum, "Item", name=item, value=str(value))
        root.insert(pos, tdefs)


def _variable(row: dict, vr: int) -> ET.Element:
    causality = row["causality"]
    attrs = {"name": row["name"], "valueReference": str(vr), "causality": causality,
             "variability": row["variability"]}
    if row.get("description"):
        attrs["description"] = row["description"]
    if row["type"] == "Enumeration":
        attrs["declaredType"] = row["declared_type"]
    if row.get("unit"):
        attrs["unit"] = row["unit"]
    if causality == "output":
        attrs["initial"] = row.get("initial", "calculated")
    elif causality == "calculatedParameter":
        attrs["initial"] = "calculated"
    if causality in ("input", "parameter") or row.get("initial") == "exact":
        attrs["start"] = _fmt(row["start"])
    attrs.update(range_attributes(row))
    el = ET.Element(_TYPE3[row["type"]], attrs)
    if row["type"] == "String" and "start" in attrs:
        ET.SubElement(el, "Start", value=attrs.pop("start"))
    return el


def _structure(structure: ET.Element, rows: list[dict], first_vr: int = 1) -> None:
    vr = {r["name"]: i for i, r in enumerate(rows, start=first_vr)}
    for child in list(structure):
        structure.remove(child)
    for r in rows:
        if r["causality"] == "output":
            deps = " ".join(str(vr[d]) for d in r["depends_on"])
            # FMI 3: an empty dependencies attribute means "depends on no input".
            ET.SubElement(structure, "Output", valueReference=str(vr[r["name"]]),
                          dependencies=deps)
    for r in rows:
        if (r["causality"] == "output" and r.get("initial") != "exact") \
                or r["causality"] == "calculatedParameter":
            ET.SubElement(structure, "InitialUnknown", valueReference=str(vr[r["name"]]))


# -- build ----------------------------------------------------------------------
def build3_one(name: str, dest: Path) -> Path:
    """Build ``dest/<name>.fmu`` as FMI 3.0 CS, complete and validate it."""
    from fmpy.validation import validate_fmu
    from pythonfmu3 import FmuBuilder

    comp = COMPONENTS[name]
    script = COMPONENTS_DIR / comp.folder / comp.script
    if not script.is_file():
        raise BuildError(f"{name}: wrapper script {script} does not exist yet")
    for p in {str(COMPONENTS_DIR), *(str((COMPONENTS_DIR / m).parent) for m in comp.modules)}:
        if p not in sys.path:
            sys.path.insert(0, p)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"ftcosim-fmi3-{name}-") as tmp:
        script3 = Path(tmp) / _script3_name(name)
        script3.write_text(fmi3_script(script.read_text(encoding="utf-8"), name),
                           encoding="utf-8")
        doc = COMPONENTS_DIR / comp.folder / "documentation"
        with tempfile.TemporaryDirectory(prefix="ftcosim-fmi3-out-") as out:
            built = Path(FmuBuilder.build_FMU(
                script3, dest=out,
                project_files=[SUPPORT3, CORE, *(COMPONENTS_DIR / m for m in comp.modules)],
                documentation_folder=doc if doc.is_dir() else None))
            fmu = dest / f"{name}.fmu"
            shutil.copyfile(built, fmu)
    with zipfile.ZipFile(fmu) as zf:
        md = zf.read("modelDescription.xml")
    _rewrite_zip(fmu, complete_model_description3(md, load_interface(name),
                                                  expected_token3(name)))
    problems = validate_fmu(str(fmu))
    if problems:
        raise BuildError(f"{fmu}: fmpy.validation.validate_fmu reports {len(problems)} "
                         "problem(s): " + "; ".join(problems))
    return fmu


def is_stale3(name: str, fmu_dir: Path) -> bool:
    """True when ``fmu_dir/<name>.fmu`` is missing or not built from the current sources."""
    path = Path(fmu_dir) / f"{name}.fmu"
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
    except (OSError, zipfile.BadZipFile, KeyError, ET.ParseError):
        return True
    return root.get("instantiationToken") != expected_token3(name)


def build3_all(dest: Path, names: list[str] | None = None,
               only_stale: bool = False) -> list[Path]:
    """Build the named FMI 3 FMUs (default: every component whose wrapper exists)."""
    if names is None:
        names = [n for n, c in COMPONENTS.items()
                 if (COMPONENTS_DIR / c.folder / c.script).is_file()]
    built = []
    for name in names:
        if only_stale and not is_stale3(name, dest):
            continue
        built.append(build3_one(name, dest))
    return built
