"""What a native FMU says about itself, for importers that show it.

* ``documentation/index.html``: what the component models (the interface table's
  description and the component README's equations, with the paper's numbers), a table
  of every variable generated from the interface table, and a reference plot (PNG) drawn
  from the component's reference result;
* an icon: FMI 2.0 ``model.png`` at the root, FMI 3.0 ``terminalsAndIcons/icon.png``;
* FMI 3.0 terminals (``terminalsAndIcons/terminalsAndIcons.xml``): the joint ports, with
  the same terminal and member names on both ends of a connection (matching rule
  ``plug``), so a tool can wire plant, actuator and controller port to port;
* ``displayUnit`` deg, deg/s, deg/s2 on angles and their rates: the values stay SI (rad),
  the unit definition carries the display unit with factor 180/pi;
* which parameters act in which mode (the interface table's ``ACTS_IN``, when it has
  one): a vendor annotation of tool ``ftcosim`` in the model description (docs/interop.md),
  read by ``ftcosim check`` to warn about a value the chosen mode cannot use;
* the reference results laid out by the FMI layered standard for related files
  (FMI-LS-REF, as the Reference-FMUs ship theirs): ``extra/org.fmi-standard.fmi-ls-ref/``
  with ``fmi-ls-manifest.xml``, an experiments file naming the stimuli and the reference
  result, the CSVs and the cross-check options, and ``documentation/fmi-ls-ref.html``.

Everything comes from the component folder (interface table, README, documentation/), so
the files cannot drift from the model; the same inputs give the same bytes.
"""
from __future__ import annotations

import csv
import functools
import html
import io
import math
import re
from pathlib import Path
from types import ModuleType
from xml.etree import ElementTree as ET

import numpy as np

from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR, interface_rows, pretty_xml

__all__ = ["DISPLAY_UNITS", "TERMINALS", "LS_REF", "VENDOR", "add_display_units",
           "add_mode_annotation", "mode_parameters", "fmu_files", "terminals_xml", "inputs"]

#: SI unit -> (display unit, factor): display value = factor * value.
DISPLAY_UNITS = {"rad": ("deg", 180.0 / math.pi), "rad/s": ("deg/s", 180.0 / math.pi),
                 "rad/s2": ("deg/s2", 180.0 / math.pi)}
LS_REF = "extra/org.fmi-standard.fmi-ls-ref"
#: Tool name (FMI 2.0 ``Tool name``, FMI 3.0 ``Annotation type``) of ftcosim's annotations.
VENDOR = "ftcosim"
_LS_NS = "http://fmi-standard.org/fmi-ls-manifest"
_LS_VERSION = "1.0.0-alpha.1"  # FMI-LS-REF draft the Reference-FMUs' manifests name

#: Per component: (terminal name, description, member variables). A terminal has the same
#: name and members wherever it appears, so that ports plug together by name.
_JOINTS = ("joints", "Joint angles q and rates dq (rad, rad/s)",
           ("q[1]", "q[2]", "dq[1]", "dq[2]"))
_TORQUE = ("torque", "Delivered joint torques tau (N.m)", ("tau[1]", "tau[2]"))
_COMMAND = ("command", "Actuator commands v (N.m)", ("v[1]", "v[2]"))
_MEASURED = ("actuator_measurement", "Healthy actuator torque tau_sd and fault torque phi "
             "(N.m)", ("tau_sd[1]", "tau_sd[2]", "phi[1]", "phi[2]"))
_REFERENCE = ("reference", "Desired trajectory yd, dyd, ddyd (rad, rad/s, rad/s2)",
              ("yd[1]", "yd[2]", "dyd[1]", "dyd[2]", "ddyd[1]", "ddyd[2]"))
TERMINALS: dict[str, tuple[tuple[str, str, tuple[str, ...]], ...]] = {
    "Plant": (_TORQUE, ("disturbance", "External disturbance torques tau_ext (N.m)",
                        ("tau_ext[1]", "tau_ext[2]")), _JOINTS),
    "Actuator": (_COMMAND, _TORQUE, _MEASURED),
    "Controller": (_JOINTS, _REFERENCE, _MEASURED, _COMMAND),
    "Reference": (_REFERENCE,),
}
_PAPER = ("Zhang et al. (2022), finite-time neural-network fault-tolerant control of a "
          "two-link manipulator")


def inputs(name: str) -> list[Path]:
    """Every file the self-description of ``name`` is made from (for the build token)."""
    folder = COMPONENTS_DIR / COMPONENTS[name].folder
    doc = folder / "documentation"
    return [Path(__file__), folder / "README.md",
            *sorted(p for p in doc.rglob("*") if p.is_file())]


# -- model description ------------------------------------------------------------------
def add_display_units(root: ET.Element) -> None:
    """``DisplayUnit`` deg (deg/s, deg/s2) in the unit definitions of rad (rad/s, rad/s2)
    and ``displayUnit`` on every variable in those units (FMI 2.0 and 3.0 alike)."""
    udefs = root.find("UnitDefinitions")
    if udefs is None:
        return
    for unit in udefs.findall("Unit"):
        if unit.get("name") in DISPLAY_UNITS:
            shown, factor = DISPLAY_UNITS[unit.get("name")]
            ET.SubElement(unit, "DisplayUnit", name=shown, factor=repr(factor))
    for el in root.iter():
        if el.tag != "Unit" and el.get("unit") in DISPLAY_UNITS:
            el.set("displayUnit", DISPLAY_UNITS[el.get("unit")][0])


def mode_parameters(itf: ModuleType) -> dict[str, tuple[str, ...]]:
    """Parameter name -> the items of ``itf.MODE_SWITCH`` it acts in, for every parameter
    row the table's ``ACTS_IN`` restricts (``K1`` covers ``K1[1]``, ``K1[2]``); {} for a
    table without one. ValueError when an entry names no parameter or an unknown item."""
    acts = getattr(itf, "ACTS_IN", None)
    if not acts:
        return {}
    switch = next(r for r in itf.VARIABLES if r["name"] == itf.MODE_SWITCH)
    items = itf.ENUMERATIONS[switch["declared_type"]]
    out: dict[str, tuple[str, ...]] = {}
    for row in itf.VARIABLES:
        field = re.sub(r"\[\d+\]$", "", row["name"])
        if row["causality"] == "parameter" and field in acts:
            out[row["name"]] = acts[field]
    unknown = sorted(set(acts) - {re.sub(r"\[\d+\]$", "", n) for n in out})
    bad = sorted({m for modes in acts.values() for m in modes} - set(items))
    if unknown or bad:
        raise ValueError(f"{itf.MODEL_NAME}: ACTS_IN names no parameter {unknown} or "
                         f"no item of {itf.MODE_SWITCH} {bad}")
    return out


def add_mode_annotation(root: ET.Element, itf: ModuleType) -> None:
    """The vendor annotation stating which parameters act only in some modes
    (:func:`mode_parameters`); nothing for a table without them. FMI 2.0:
    ``VendorAnnotations`` before ``ModelVariables``; FMI 3.0: ``Annotations`` after
    ``ModelStructure`` (where each schema places them)::

        <Tool name="ftcosim">  (FMI 3.0: <Annotation type="ftcosim">)
          <ModeParameters switch="mode">
            <Parameter name="Kp[1]" modes="pd"/> ...

    ``modes``: the enumeration items, space-separated."""
    params = mode_parameters(itf)
    if not params:
        return
    if root.get("fmiVersion") == "2.0":
        vendor = ET.Element("VendorAnnotations")
        tool = ET.SubElement(vendor, "Tool", name=VENDOR)
        at = next(i for i, el in enumerate(root) if el.tag == "ModelVariables")
        root.insert(at, vendor)
    else:
        tool = ET.SubElement(ET.SubElement(root, "Annotations"), "Annotation", type=VENDOR)
    block = ET.SubElement(tool, "ModeParameters", switch=itf.MODE_SWITCH,
                          description="Parameters that act (can change the command) only in "
                          "some modes, or in none (modes empty)")
    for name, modes in params.items():
        ET.SubElement(block, "Parameter", name=name, modes=" ".join(modes))

# -- terminals ----------------------------------------------------------------------------
def terminals_xml(name: str, itf: ModuleType) -> bytes:
    """``terminalsAndIcons.xml`` (FMI 3.0) of component ``name``."""
    known = {r["name"] for r in itf.VARIABLES}
    root = ET.Element("fmiTerminalsAndIcons", fmiVersion="3.0")
    terms = ET.SubElement(root, "Terminals")
    for tname, text, members in TERMINALS[name]:
        missing = [m for m in members if m not in known]
        if missing:
            raise ValueError(f"{name}: terminal {tname!r} names unknown variables {missing}")
        term = ET.SubElement(terms, "Terminal", name=tname, matchingRule="plug",
                             terminalKind=f"ftcosim.{tname}", description=text)
        for m in members:
            ET.SubElement(term, "TerminalMemberVariable", variableName=m, memberName=m,
                          variableKind="signal")
    return pretty_xml(root)


# -- reference results (FMI-LS-REF) ---------------------------------------------------------
def _reference_files(name: str) -> dict[str, Path]:
    doc = COMPONENTS_DIR / COMPONENTS[name].folder / "documentation"
    return {p.name: p for p in sorted(doc.glob(f"{name}_*")) if p.is_file()}


def _options(path: Path) -> dict[str, str]:
    rows = csv.reader(path.read_text(encoding="utf-8").splitlines())
    return {row[0]: row[1] for row in rows if len(row) == 2}


def _ls_ref(name: str) -> dict[str, bytes]:
    files = _reference_files(name)
    if f"{name}_ref.csv" not in files:
        return {}
    out = {f"{LS_REF}/{f}": p.read_bytes() for f, p in files.items()}
    opt = _options(files[f"{name}_ref.opt"]) if f"{name}_ref.opt" in files else {}
    exps = ET.Element("Experiments", name=f"{name} reference",
                      description=f"The reference run of {name} (FMI cross-check layout)")
    attrs = {k: opt[o] for k, o in (("startTime", "StartTime"), ("stopTime", "StopTime"),
                                    ("stepSize", "StepSize"), ("tolerance", "RelTol"))
             if o in opt}
    exp = ET.SubElement(exps, "Experiment", name="reference",
                        description="Co-Simulation with fmpy: inputs applied at t, outputs "
                        "sampled at t + h, every output recorded", **attrs)
    if f"{name}_in.csv" in files:
        ET.SubElement(exp, "Stimuli", source=f"{name}_in.csv")
    ET.SubElement(exp, "References", source=f"{name}_ref.csv")
    out[f"{LS_REF}/{name}.exp"] = pretty_xml(exps)
    ET.register_namespace("fmi-ls", _LS_NS)
    man = ET.Element("fmiReferences", {f"{{{_LS_NS}}}fmi-ls-name": "org.fmi-standard.fmi-ls-ref",
                                       f"{{{_LS_NS}}}fmi-ls-version": _LS_VERSION,
                                       f"{{{_LS_NS}}}fmi-ls-description":
                                       "Layered Standard providing information on related "
                                       "files included in an FMU."})
    related = [("application/x-ma-ls-experiments", f"{name}.exp", "experiment/validation",
                "The reference experiment: stimuli, settings, reference result"),
               ("text/csv", f"{name}_ref.csv", "result",
                "Reference result of the experiment (every output)")]
    if f"{name}_in.csv" in files:
        related.append(("text/csv", f"{name}_in.csv", "testcase",
                        "Input signals of the reference experiment"))
    if f"{name}_ref.opt" in files:
        related.append(("text/csv", f"{name}_ref.opt", "configuration",
                        "FMI cross-check options of the experiment"))
    related.append(("text/html", "../../documentation/index.html", "document",
                    "The FMU's documentation"))
    for mime, source, role, text in related:
        ET.SubElement(man, "Related", type=mime, source=source, role=role, description=text)
    out[f"{LS_REF}/fmi-ls-manifest.xml"] = pretty_xml(man)
    return out


# -- pictures -----------------------------------------------------------------------------------
def _png(fig: object) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})  # no version: same bytes
    return buf.getvalue()


def _read_csv(text: str) -> tuple[list[str], np.ndarray]:
    lines = text.splitlines()
    header = next(csv.reader(lines[:1]))
    data = np.array([[float(x) for x in row] for row in csv.reader(lines[1:]) if row])
    return header, data


def reference_plot(name: str) -> bytes | None:
    """The reference result as a PNG: one panel per variable group (q, dq, ...), SI units."""
    path = _reference_files(name).get(f"{name}_ref.csv")
    return None if path is None else _plot(name, path.read_text(encoding="utf-8"))


@functools.cache  # by content: one drawing per process for both FMI versions
def _plot(name: str, text: str) -> bytes:
    from matplotlib.figure import Figure

    header, data = _read_csv(text)
    units = {r["name"]: r.get("unit") or "1" for r in load_rows(name)}
    groups: dict[str, list[int]] = {}
    for i, col in enumerate(header[1:], start=1):
        groups.setdefault(re.sub(r"\[\d+\]$", "", col), []).append(i)
    fig = Figure(figsize=(7.0, 1.15 + 1.35 * len(groups)), dpi=100, layout="constrained")
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (group, cols) in zip(axes, groups.items()):
        for i in cols:
            ax.plot(data[:, 0], data[:, i], lw=1.0, label=header[i])
        ax.set_ylabel(f"{group}\n[{units.get(header[cols[0]], '1')}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if len(cols) > 1:  # beside the panel, never over the curves
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[-1].set_xlabel("time [s]", fontsize=8)
    fig.suptitle(f"{name}: reference result ({name}_ref.csv)", fontsize=10)
    return _png(fig)


@functools.cache
def icon(name: str) -> bytes:
    """A 128 x 128 icon: the component's glyph over its name."""
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch

    fig = Figure(figsize=(1.28, 1.28), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.add_patch(FancyBboxPatch((0.05, 0.05), 0.9, 0.9, boxstyle="round,pad=0,rounding_size=0.1",
                                fc="#eef3fb", ec="#1f4e99", lw=2))
    t = np.linspace(0.0, 1.0, 200)
    x = 0.15 + 0.7 * t
    if name == "Plant":  # a two-link arm on its base
        ax.plot([0.25, 0.5, 0.78], [0.4, 0.62, 0.48], color="#1f4e99", lw=4,
                solid_capstyle="round")
        ax.plot([0.25, 0.5, 0.78], [0.4, 0.62, 0.48], "o", color="#c0392b", ms=5)
        ax.plot([0.15, 0.35], [0.35, 0.35], color="#333333", lw=3)
    elif name == "Actuator":  # the smooth saturation u_M tanh(v / u_M)
        ax.plot(x, 0.55 + 0.2 * np.tanh(6.0 * (t - 0.5)), color="#1f4e99", lw=3)
    elif name == "Controller":  # a small network
        for xa, ya in ((0.25, 0.45), (0.25, 0.7)):
            for yb in (0.4, 0.575, 0.75):
                ax.plot([xa, 0.5], [ya, yb], color="#7f8c8d", lw=1)
                ax.plot([0.5, 0.75], [yb, 0.575], color="#7f8c8d", lw=1)
        ax.plot([0.25, 0.25, 0.5, 0.5, 0.5, 0.75], [0.45, 0.7, 0.4, 0.575, 0.75, 0.575],
                "o", color="#1f4e99", ms=6)
    else:  # the sine of the desired trajectory
        ax.plot(x, 0.57 + 0.17 * np.sin(2.0 * math.pi * t), color="#1f4e99", lw=3)
    ax.text(0.5, 0.17, name, ha="center", va="center", fontsize=11, color="#1f4e99",
            weight="bold")
    return _png(fig)


# -- index.html -------------------------------------------------------------------------------
def load_rows(name: str) -> list[dict]:
    from ftcosim.fmubuild.build import load_interface

    return interface_rows(load_interface(name))


def _readme_parts(name: str) -> tuple[str, str]:
    """The README's opening paragraph and its Equations section (Markdown text)."""
    text = (COMPONENTS_DIR / COMPONENTS[name].folder / "README.md").read_text(encoding="utf-8")
    body = text.split("\n", 1)[1].strip()
    intro = body.split("\n\n", 1)[0]
    m = re.search(r"^## Equations.*?\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    return intro, (m.group(1).strip() if m else "")


def _cell(value: object) -> str:
    if value is None or value == "":
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return html.escape(repr(value) if isinstance(value, float) else str(value))


def _variables_table(rows: list[dict], fmi: int) -> str:
    head = ("name", "value reference", "causality", "variability", "type", "unit",
            "display unit", "start", "min", "max", "description")
    out = ["<table>", "<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for vr, r in enumerate(rows, start=1 if fmi == 3 else 0):
        unit = r.get("unit") or ""
        cells = (r["name"], vr, r["causality"], r["variability"], r["type"], unit,
                 DISPLAY_UNITS.get(unit, ("",))[0],
                 r.get("start") if r["causality"] in ("parameter", "input")
                 or r.get("initial") == "exact" else "",
                 r.get("min"), r.get("max"), r.get("description", ""))
        out.append("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_STYLE = ("body{font-family:sans-serif;max-width:70em;margin:1em auto;padding:0 1em}"
          "table{border-collapse:collapse;font-size:85%}td,th{border:1px solid #ccc;"
          "padding:2px 6px;text-align:left;vertical-align:top}th{background:#eef3fb}"
          "pre{background:#f6f8fa;padding:0.8em;overflow-x:auto;font-size:85%}")


def index_html(name: str, itf: ModuleType, fmi: int, has_plot: bool) -> bytes:
    """``documentation/index.html`` of the native FMI ``fmi`` FMU of ``name``."""
    rows = interface_rows(itf)
    intro, equations = _readme_parts(name)
    me = getattr(itf, "ME_STATES", None)
    exp = itf.DEFAULT_EXPERIMENT
    ref = f"../{LS_REF}"
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(name)} (FMI {fmi}.0)</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(name)}</h1>",
        f"<p><b>{html.escape(itf.DESCRIPTION)}</b></p>",
        f"<p>{html.escape(intro)}</p>",
        f"<p>Source: {html.escape(_PAPER)}. A native C99 FMU of ftcosim, FMI {fmi}.0 "
        "Co-Simulation and Model Exchange in one binary; the C sources are in "
        "<code>sources/</code>. Values are SI; angles and their rates carry the display "
        "unit deg (deg/s, deg/s2).</p>",
        f"<p>Default experiment: {exp['start']!r} s to {exp['stop']!r} s, step "
        f"{exp['step']!r} s.</p>",
        "<h2>Equations</h2>",
        "<p>From the component's README (Markdown text); the paper's parameter values are "
        "the start values in the table below.</p>",
        f"<pre>{html.escape(equations)}</pre>",
        "<h2>Reference result</h2>",
    ]
    if has_plot:
        parts.append(f'<p><img src="{name}_ref.png" alt="{name} reference result"></p>')
    parts += [
        f'<p>The files are laid out by FMI-LS-REF in <code>{LS_REF}/</code> '
        f'(<a href="{ref}/fmi-ls-manifest.xml">manifest</a>, '
        f'<a href="{ref}/{name}.exp">experiment</a>, '
        f'<a href="{ref}/{name}_ref.csv">{name}_ref.csv</a>); see '
        '<a href="fmi-ls-ref.html">fmi-ls-ref.html</a>.</p>',
        f"<h2>Variables ({len(rows)})</h2>",
        "<p>Generated from the interface table"
        + (f"; Model Exchange adds the states no row holds, der() of each of the "
           f"{len(me)} states and the event indicators after these rows" if me else "")
        + ".</p>",
        _variables_table(rows, fmi),
        "</body></html>", ""]
    return "\n".join(parts).encode()


def _ls_ref_html(name: str) -> bytes:
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{name}: reference files</title><style>{_STYLE}</style></head><body>",
        f"<h1>{name}: reference files (FMI-LS-REF)</h1>",
        f"<p>One experiment, <code>{name}.exp</code>: the FMU run as Co-Simulation with "
        "fmpy from the default experiment's start to its stop time, every output recorded "
        f"at every step (<code>{name}_ref.csv</code>), the inputs of "
        f"<code>{name}_in.csv</code> (when the FMU has inputs) applied at t and the outputs "
        "sampled at t + h, so a direct-feedthrough output in row t + h shows the input of "
        f"row t. <code>{name}_ref.opt</code> holds the same settings in the FMI cross-check "
        "form.</p>",
        "<p>Expected deviations: none on the platform that wrote the result (the FMU is "
        "deterministic, fixed step); another platform's math library may change the last "
        "bit of some values (measured: win64 at most 2.7e-16 of a variable's range, "
        "aarch64 Linux none).</p>",
        "</body></html>", ""]).encode()


def fmu_files(name: str, itf: ModuleType, fmi: int) -> dict[str, bytes]:
    """Every self-describing file of the native FMI ``fmi`` FMU of ``name``, by archive
    path (documentation, icon, FMI 3 terminals, FMI-LS-REF reference files)."""
    plot = reference_plot(name)
    files = {"documentation/index.html": index_html(name, itf, fmi, plot is not None)}
    ls_ref = _ls_ref(name)
    if plot is not None:
        files[f"documentation/{name}_ref.png"] = plot
    if ls_ref:
        files["documentation/fmi-ls-ref.html"] = _ls_ref_html(name)
        files.update(ls_ref)
    if fmi == 2:
        files["model.png"] = icon(name)
    else:
        files["terminalsAndIcons/icon.png"] = icon(name)
        files["terminalsAndIcons/terminalsAndIcons.xml"] = terminals_xml(name, itf)
    return files
