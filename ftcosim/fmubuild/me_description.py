"""Model Exchange in the native FMUs: the ``<ModelExchange>`` element, the state,
derivative and event-indicator variables and their ModelStructure, from the interface
table's ``ME_STATES`` / ``ME_EVENT_INDICATORS`` / ``ME_OUTPUT_STATES``.

A component's interface module declares (all optional; none: an FMU without states):

* ``ME_STATES``: one dict per continuous state, in the order of the C model's state
  vector: ``name`` (an interface row, e.g. the Plant's output ``q[1]``, or a new local
  variable), ``depends_on`` (the states and inputs its derivative depends on), and for a
  new variable ``unit``, ``description``, ``nominal``;
* ``ME_EVENT_INDICATORS``: dicts ``name``, ``description``, ``depends_on``;
* ``ME_OUTPUT_STATES``: output name -> the states it depends on (beside its inputs).

Value references after the interface table, the rule ``components/native/ftc_instance.c``
(``extra_of``) answers by: the states no row holds, then ``der(<state>)`` of every state,
then the event indicators (FMI 3 requires them as variables; FMI 2 gets the same). The C side
gets ``N_STATES``, ``N_EVENT_INDICATORS`` and ``ME_STATE_ROWS`` in the generated config
header (:func:`config_section`).
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from types import ModuleType
from xml.etree import ElementTree as ET

__all__ = ["me_states", "me_indicators", "extra_variables", "config_section",
           "add_model_exchange2", "add_model_exchange3", "me_only_copy", "cs_only_copy"]


def me_states(itf: ModuleType) -> tuple[dict, ...]:
    """The continuous states the interface table declares (may be empty)."""
    return tuple(getattr(itf, "ME_STATES", ()))


def me_indicators(itf: ModuleType) -> tuple[dict, ...]:
    """The event indicators the interface table declares (may be empty)."""
    return tuple(getattr(itf, "ME_EVENT_INDICATORS", ()))


def _row_names(itf: ModuleType) -> list[str]:
    return [r["name"] for r in itf.VARIABLES]


def extra_variables(itf: ModuleType, fmi: int) -> list[dict]:
    """The variables after the interface table, in value-reference order: dicts with
    ``name``, ``kind`` (state, derivative, indicator) and ``of`` (the state's name).
    ``fmi`` is the FMI version (the list is the same for both)."""
    del fmi
    rows = set(_row_names(itf))
    out = [dict(s, kind="state", of=s["name"]) for s in me_states(itf) if s["name"] not in rows]
    out += [dict(name=f"der({s['name']})", kind="derivative", of=s["name"],
                 depends_on=s["depends_on"]) for s in me_states(itf)]
    # FMI 3 declares event indicators as variables; FMI 2 gets the same local variables
    # (readable with fmi2GetReal) so that both versions have one variable list
    out += [dict(e, kind="indicator", of=None) for e in me_indicators(itf)]
    return out


def config_section(itf: ModuleType) -> list[str]:
    """C lines of the config header: ``N_STATES``, ``N_EVENT_INDICATORS`` and
    ``ME_STATE_ROWS`` (the row holding each state, -1 for an extra variable)."""
    row = {n: i for i, n in enumerate(_row_names(itf))}
    states = me_states(itf)
    lines = [f"#define N_STATES {len(states)}",
             f"#define N_EVENT_INDICATORS {len(me_indicators(itf))}"]
    if not states:
        return [*lines, "#define ME_STATE_ROWS NULL"]
    rows = [str(row.get(s["name"], -1)) for s in states]
    lines.append("static const int ME_STATE_ROWS[N_STATES] = {")
    lines += ["    " + ", ".join(rows[i:i + 16]) + "," for i in range(0, len(rows), 16)]
    return [*lines, "};"]


def _vrs(itf: ModuleType, fmi: int) -> dict[str, int]:
    """Name -> value reference (FMI 2: the index is this + 1)."""
    first = 1 if fmi == 3 else 0
    names = [*_row_names(itf), *(x["name"] for x in extra_variables(itf, fmi))]
    return {n: i + first for i, n in enumerate(names)}


def _check(itf: ModuleType) -> None:
    known = {*_row_names(itf), *(s["name"] for s in me_states(itf))}
    for item in (*me_states(itf), *me_indicators(itf)):
        unknown = [d for d in item["depends_on"] if d not in known]
        if unknown:
            raise ValueError(f"{itf.MODEL_NAME}: {item['name']} depends on unknown "
                             f"variable(s) {unknown}")


def _me_attrs(itf: ModuleType, fmi: int) -> dict[str, str]:
    state = "true" if getattr(itf, "CAN_GET_AND_SET_STATE", False) else "false"
    if fmi == 2:
        return {"modelIdentifier": itf.MODEL_NAME, "needsExecutionTool": "false",
                "completedIntegratorStepNotNeeded": "true",
                "canBeInstantiatedOnlyOncePerProcess": "false",
                "canNotUseMemoryManagementFunctions": "true",
                "canGetAndSetFMUstate": state, "canSerializeFMUstate": state,
                "providesDirectionalDerivative": "false"}
    return {"modelIdentifier": itf.MODEL_NAME, "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": state,
            "canSerializeFMUState": state, "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false", "needsCompletedIntegratorStep": "false",
            "providesEvaluateDiscreteStates": "false"}


def _insert_me_element(root: ET.Element, itf: ModuleType, fmi: int) -> None:
    cs = root.find("CoSimulation")
    me = ET.Element("ModelExchange", _me_attrs(itf, fmi))
    files = cs.find("SourceFiles")
    if files is not None:  # FMI 2: the same sources build both interfaces
        me.append(ET.fromstring(ET.tostring(files)))
    root.insert(list(root).index(cs), me)


def _output_state_deps(itf: ModuleType) -> dict[str, tuple[str, ...]]:
    return dict(getattr(itf, "ME_OUTPUT_STATES", {}))


def _deps_text(names: tuple[str, ...] | list[str], ref: dict[str, int], offset: int) -> str:
    return " ".join(str(i) for i in sorted(ref[n] + offset for n in names))


def add_model_exchange2(root: ET.Element, itf: ModuleType) -> None:
    """Add Model Exchange to a completed FMI 2.0 native model description (in place)."""
    _check(itf)
    _insert_me_element(root, itf, 2)
    root.set("numberOfEventIndicators", str(len(me_indicators(itf))))
    ref = _vrs(itf, 2)
    index = {n: vr + 1 for n, vr in ref.items()}  # ModelVariables order = vr order
    mv = root.find("ModelVariables")
    for x in extra_variables(itf, 2):
        sv = ET.SubElement(mv, "ScalarVariable", name=x["name"],
                           valueReference=str(ref[x["name"]]), causality="local",
                           variability="continuous", initial="calculated")
        if x.get("description") or x["kind"] == "derivative":
            sv.set("description", x.get("description") or f"Time derivative of {x['of']}")
        real = ET.SubElement(sv, "Real")
        if x["kind"] == "derivative":
            real.set("derivative", str(index[x["of"]]))
        if x.get("unit"):
            real.set("unit", x["unit"])
        if x["kind"] == "state":
            real.set("nominal", repr(float(x.get("nominal", 1.0))))
    _structure2(root.find("ModelStructure"), itf, index)


def _structure2(ms: ET.Element, itf: ModuleType, index: dict[str, int]) -> None:
    out_states = _output_state_deps(itf)
    outputs = ms.find("Outputs")
    for u in outputs if outputs is not None else []:
        name = next(n for n, i in index.items() if i == int(u.get("index")))
        extra = out_states.get(name, ())
        if extra:
            old = [int(d) for d in u.get("dependencies", "").split()]
            u.set("dependencies", " ".join(str(i) for i in
                                           sorted({*old, *(index[s] for s in extra)})))
    states = me_states(itf)
    pos = list(ms).index(outputs) + 1 if outputs is not None else 0
    if states:
        ders = ET.Element("Derivatives")
        for s in states:
            ET.SubElement(ders, "Unknown", index=str(index[f"der({s['name']})"]),
                          dependencies=_deps_text(s["depends_on"], index, 0))
        ms.insert(pos, ders)
    initial = ms.find("InitialUnknowns")
    if initial is None:
        initial = ET.SubElement(ms, "InitialUnknowns")
    # the states and derivatives (FMI 2.0 section 2.2.8; the event indicators are plain
    # locals here, not unknowns of the initialisation)
    new = [index[x["name"]] for x in extra_variables(itf, 2) if x["kind"] != "indicator"]
    have = [int(u.get("index")) for u in initial]
    for child in list(initial):
        initial.remove(child)
    # No dependencies attribute: an initial value may depend on every known (the
    # parameters fix the initial states and, with the inputs, the derivatives).
    for i in sorted({*have, *new}):
        ET.SubElement(initial, "Unknown", index=str(i))
    if len(initial) == 0:
        ms.remove(initial)


def add_model_exchange3(root: ET.Element, itf: ModuleType) -> None:
    """Add Model Exchange to an FMI 3.0 native model description (in place)."""
    _check(itf)
    _insert_me_element(root, itf, 3)
    ref = _vrs(itf, 3)
    mv = root.find("ModelVariables")
    for x in extra_variables(itf, 3):
        attrs = {"name": x["name"], "valueReference": str(ref[x["name"]]),
                 "causality": "local", "variability": "continuous"}
        if x.get("description") or x["kind"] == "derivative":
            attrs["description"] = x.get("description") or f"Time derivative of {x['of']}"
        if x["kind"] == "derivative":
            attrs["derivative"] = str(ref[x["of"]])
        if x.get("unit"):
            attrs["unit"] = x["unit"]
        if x["kind"] == "state":
            attrs["nominal"] = repr(float(x.get("nominal", 1.0)))
        attrs["initial"] = "calculated"
        ET.SubElement(mv, "Float64", attrs)
    _structure3(root.find("ModelStructure"), itf, ref)


def _structure3(ms: ET.Element, itf: ModuleType, ref: dict[str, int]) -> None:
    out_states = _output_state_deps(itf)
    by_vr = {vr: n for n, vr in ref.items()}
    outputs = ms.findall("Output")
    for u in outputs:
        extra = out_states.get(by_vr[int(u.get("valueReference"))], ())
        if extra:
            old = [int(d) for d in u.get("dependencies", "").split()]
            u.set("dependencies", " ".join(str(i) for i in
                                           sorted({*old, *(ref[s] for s in extra)})))
    have = [int(u.get("valueReference")) for u in ms.findall("InitialUnknown")]
    for child in ms.findall("InitialUnknown"):
        ms.remove(child)
    for s in me_states(itf):
        ET.SubElement(ms, "ContinuousStateDerivative",
                      valueReference=str(ref[f"der({s['name']})"]),
                      dependencies=_deps_text(s["depends_on"], ref, 0))
    new = [ref[x["name"]] for x in extra_variables(itf, 3) if x["kind"] != "indicator"]
    for vr in sorted({*have, *new}):
        ET.SubElement(ms, "InitialUnknown", valueReference=str(vr))
    for e in me_indicators(itf):
        ET.SubElement(ms, "EventIndicator", valueReference=str(ref[e["name"]]),
                      dependencies=_deps_text(e["depends_on"], ref, 0))


# -- one interface only -----------------------------------------------------------
def _copy_without(src: Path, dst: Path, drop: str) -> Path:
    src, dst = Path(src), Path(dst)
    with zipfile.ZipFile(src) as zin:
        entries = [(i, zin.read(i)) for i in zin.infolist()]
    md = next(data for info, data in entries if info.filename == "modelDescription.xml")
    root = ET.fromstring(md)
    node = root.find(drop)
    keep = "CoSimulation" if drop == "ModelExchange" else "ModelExchange"
    if root.find(keep) is None:
        raise ValueError(f"{src}: has no <{keep}> element")
    if node is not None:
        root.remove(node)
    from ftcosim.fmubuild.build import pretty_xml

    new_md = pretty_xml(root)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            zout.writestr(info, new_md if info.filename == "modelDescription.xml" else data)
    return dst


def me_only_copy(src_fmu: Path | str, dst_fmu: Path | str) -> Path:
    """Write ``dst_fmu``: ``src_fmu`` with only its ``<ModelExchange>`` element (an
    "ME-only" FMU, as a Modelica tool exports one); binaries and sources unchanged."""
    return _copy_without(Path(src_fmu), Path(dst_fmu), "CoSimulation")


def cs_only_copy(src_fmu: Path | str, dst_fmu: Path | str) -> Path:
    """Write ``dst_fmu``: ``src_fmu`` with only its ``<CoSimulation>`` element."""
    return _copy_without(Path(src_fmu), Path(dst_fmu), "ModelExchange")
