"""Self-describing native FMUs (ftcosim.fmubuild.selfdoc): documentation/index.html with a
variables table and a reference plot, an icon, display units, FMI 3 terminals that plug
together, and the reference results laid out by FMI-LS-REF.

Built FMUs, layer 2 (contract). The FMUs are built without fmpy's validator, which then
runs on the Plant (FMI 2 and 3) and the Reference here; the Controller's takes minutes
and its own build runs it (build_fmus.py refuses any problem).
"""
from __future__ import annotations

import math
import struct
import zipfile
from html.parser import HTMLParser
from pathlib import Path
from posixpath import normpath
from xml.etree import ElementTree as ET

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.build import interface_rows, load_interface
from ftcosim.fmubuild.crosscheck import documentation_dir
from ftcosim.fmubuild.native import build_native
from ftcosim.fmubuild.selfdoc import LS_REF, TERMINALS

LS_NS = "{http://fmi-standard.org/fmi-ls-manifest}"
TERMINALS_XSD = Path(fmpy.__file__).parent / "schema" / "fmi3" / "fmi3TerminalsAndIcons.xsd"
#: (from, terminal, to): an output terminal and the input terminal it plugs into.
PLUGS = [("Actuator", "torque", "Plant"), ("Plant", "joints", "Controller"),
         ("Controller", "command", "Actuator"), ("Actuator", "actuator_measurement",
                                                 "Controller"),
         ("Reference", "reference", "Controller")]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    root = tmp_path_factory.mktemp("selfdoc")
    out = {}
    for name, fmi in (("Plant", 2), ("Plant", 3), ("Actuator", 3), ("Reference", 3),
                      ("Controller", 3)):  # validated where a test needs it
        out[name, fmi] = build_native(name, root / f"fmi{fmi}", fmi=fmi,
                                      platforms=("linux64",), validate=False)
    return out


def entries(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.rows: list[list[str]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.links += [v for k, v in attrs if k in ("href", "src") and v]
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


@pytest.mark.parametrize("fmi", (2, 3), ids=lambda v: f"fmi{v}")
def test_index_html_tables_every_variable_and_links_resolve(
        fmi: int, fmus: dict[tuple[str, int], Path]) -> None:
    files = entries(fmus["Plant", fmi])
    page = _Page()
    page.feed(files["documentation/index.html"].decode())
    rows = interface_rows(load_interface("Plant"))
    header, *body = page.rows
    assert header[:3] == ["name", "value reference", "causality"]
    assert [r[0] for r in body] == [r["name"] for r in rows]
    md = read_model_description(str(fmus["Plant", fmi]))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    assert all(int(r[1]) == vrs[r[0]] for r in body)  # the FMU's own references
    by_name = {r[0]: r for r in body}
    assert by_name["q[1]"][5:7] == ["rad", "deg"] and by_name["m1"][7] == "2.0"
    text = files["documentation/index.html"].decode()
    assert "M(q) ddq + C(q, dq) dq + G(q) = tau + tau_ext" in text  # the README's equations
    for link in page.links:  # every picture and file the page names is in the archive
        assert normpath(f"documentation/{link}") in files, link
    assert "documentation/Plant_ref.png" in [normpath(f"documentation/{x}") for x in page.links]
    width, height = png_size(files["documentation/Plant_ref.png"])
    assert width >= 600 and height >= 300
    icon = files["model.png" if fmi == 2 else "terminalsAndIcons/icon.png"]
    assert png_size(icon) == (128, 128)
    assert not [n for n in files if n.startswith("documentation/") and n.endswith(".csv")]


@pytest.mark.parametrize("fmi", (2, 3), ids=lambda v: f"fmi{v}")
def test_angles_display_in_degrees_values_stay_si(fmi: int,
                                                  fmus: dict[tuple[str, int], Path]) -> None:
    fmu = fmus["Plant", fmi]
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    units = {u.name: {d.name: d.factor for d in u.displayUnits} for u in md.unitDefinitions}
    assert units["rad"] == {"deg": 180.0 / math.pi}
    assert units["rad/s"] == {"deg/s": 180.0 / math.pi}
    assert units["N.m"] == {}
    by_unit: dict[str | None, set[str | None]] = {}
    for v in md.modelVariables:
        by_unit.setdefault(v.unit, set()).add(v.displayUnit)
    assert by_unit["rad"] == {"deg"} and by_unit["rad/s"] == {"deg/s"}
    assert by_unit["N.m"] == {None}
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["q0[2]"]) == 1.0  # rad, as the paper's eq. 51


def test_terminals_follow_the_schema_and_plug_together(
        fmus: dict[tuple[str, int], Path]) -> None:
    from lxml import etree

    schema = etree.XMLSchema(etree.parse(str(TERMINALS_XSD)))
    terms: dict[str, dict[str, list[tuple[str, str]]]] = {}
    for name in TERMINALS:
        fmu = fmus[name, 3]
        xml = entries(fmu)["terminalsAndIcons/terminalsAndIcons.xml"]
        doc = etree.fromstring(xml)
        assert schema.validate(doc), f"{name}: {schema.error_log}"
        causality = {v.name: v.causality for v in read_model_description(str(fmu)).modelVariables}
        terms[name] = {}
        for t in doc.iter("Terminal"):
            members = [(m.get("memberName"), causality[m.get("variableName")])
                       for m in t.iter("TerminalMemberVariable")]
            assert len({c for _, c in members}) == 1, (name, t.get("name"), members)
            terms[name][t.get("name")] = members
    for src, term, dst in PLUGS:
        out, inp = terms[src][term], terms[dst][term]
        assert [m for m, _ in out] == [m for m, _ in inp], (src, term, dst)
        assert {c for _, c in out} == {"output"} and {c for _, c in inp} == {"input"}
    assert set(terms["Plant"]) == {"torque", "disturbance", "joints"}


def test_reference_results_laid_out_by_fmi_ls_ref(fmus: dict[tuple[str, int], Path]) -> None:
    for name in ("Plant", "Reference"):
        files = entries(fmus[name, 3])
        man = ET.fromstring(files[f"{LS_REF}/fmi-ls-manifest.xml"])
        assert man.tag == "fmiReferences"
        assert man.get(f"{LS_NS}fmi-ls-name") == "org.fmi-standard.fmi-ls-ref"
        assert man.get(f"{LS_NS}fmi-ls-version")
        related = {r.get("role"): r.get("source") for r in man.iter("Related")}
        for source in related.values():  # relative to the manifest's folder
            assert normpath(f"{LS_REF}/{source}") in files, source
        assert related["result"] == f"{name}_ref.csv"
        assert files[f"{LS_REF}/{name}_ref.csv"] == \
            (documentation_dir(name) / f"{name}_ref.csv").read_bytes()
        exp = ET.fromstring(files[f"{LS_REF}/{related['experiment/validation']}"])
        (experiment,) = exp.iter("Experiment")
        opt = dict(line.split(",") for line in
                   files[f"{LS_REF}/{name}_ref.opt"].decode().split())
        assert float(experiment.get("stopTime")) == float(opt["StopTime"])
        assert float(experiment.get("stepSize")) == float(opt["StepSize"])
        assert experiment.find("References").get("source") == f"{name}_ref.csv"
        stimuli = experiment.find("Stimuli")
        assert (stimuli is not None) == (f"{LS_REF}/{name}_in.csv" in files) == (name == "Plant")


def test_self_description_is_reproducible(tmp_path: Path,
                                          fmus: dict[tuple[str, int], Path]) -> None:
    again = build_native("Reference", tmp_path, fmi=3, platforms=("linux64",))
    assert entries(again) == entries(fmus["Reference", 3])  # plot and icon bytes included
    assert validate_fmu(str(again)) == []
