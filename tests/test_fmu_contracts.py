"""Every built FMU against its interface table (the one declaration of its contract).

Parametrised over the components of ``ftcosim.fmubuild.build.COMPONENTS``; a component is skipped
only while its wrapper script does not exist.
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Any

import pytest
from conftest import Instance, component_params
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.build import (
    COMPONENTS,
    build_one,
    expected_guid,
    interface_rows,
    load_interface,
)
from ftcosim.fmubuild.cconfig import config_header
from ftcosim.fmubuild.native import HEADERS, NATIVE_DIR, build_native, native_token, source_files

H = 1e-3

# A second parameter set per component for the side-by-side test; the fallback scales the
# first positive Real parameter by 0.9 (keeps it positive and inside any [0, 1] range).
VARIANTS: dict[str, dict[str, Any]] = {"Plant": {"q0[1]": 0.5, "m2": 1.0}}


def rows_by_name(name: str) -> dict[str, dict[str, Any]]:
    return {r["name"]: r for r in load_interface(name).VARIABLES}


def expected_start(row: dict[str, Any]) -> Any:
    """The start value the model description must carry (None where FMI forbids one)."""
    if row["causality"] in ("input", "parameter") or row.get("initial") == "exact":
        return row["start"]
    return None


def parse_start(text: str | None, typ: str) -> Any:
    if text is None:
        return None
    if typ == "Real":
        return float(text)
    if typ == "Boolean":
        assert text in ("true", "false"), text
        return text == "true"
    if typ in ("Integer", "Enumeration"):
        return int(text)
    return text


def real_inputs(inst: Instance) -> list[str]:
    return [v.name for v in inst.md.modelVariables if v.causality == "input" and v.type == "Real"]


def real_outputs(inst: Instance) -> list[str]:
    return [v.name for v in inst.md.modelVariables if v.causality == "output"
            and v.type == "Real"]


def input_values(names: list[str], k: int) -> list[float]:
    """Nonzero, slowly varying inputs: every input moves, each differently."""
    return [(1.0 + 0.25 * i) * (1.0 + 0.5 * math.sin(0.05 * k + i)) for i in range(len(names))]


def drive(inst: Instance, k0: int, n: int) -> list[list[float]]:
    """n steps from step index k0 with input_values; Real outputs after each step."""
    ins, outs = real_inputs(inst), real_outputs(inst)
    in_refs, out_refs = [inst.vr[x] for x in ins], [inst.vr[x] for x in outs]
    result = []
    for k in range(k0, k0 + n):
        if in_refs:
            inst.fmu.setReal(in_refs, input_values(ins, k))
        inst.fmu.doStep(k * H, H)
        result.append(inst.fmu.getReal(out_refs))
    return result


# -- the model description ------------------------------------------------------------
@pytest.mark.parametrize("name", component_params())
def test_variables_match_interface_table(fmus, name: str) -> None:
    md = read_model_description(str(fmus.path(name)))
    rows = interface_rows(load_interface(name))
    # the table first; Model Exchange locals (native only) follow: tests/test_me_native.py
    assert [v.name for v in md.modelVariables][:len(rows)] == [r["name"] for r in rows]
    assert all(v.causality == "local" for v in md.modelVariables[len(rows):])
    for v, row in zip(md.modelVariables, rows):
        where = f"{name}.{row['name']}"
        assert v.causality == row["causality"], where
        assert v.variability == row["variability"], where
        assert v.type == ("Enumeration" if row["type"] == "Enumeration" else row["type"]), where
        assert v.unit == row.get("unit"), where
        assert v.description == row.get("description"), where
        assert parse_start(v.start, row["type"]) == expected_start(row), where
        declared = v.declaredType.name if v.declaredType is not None else None
        assert declared == row.get("declared_type"), where
        for key in ("min", "max"):  # declared ranges, so importers can refuse bad values
            text = getattr(v, key)
            assert (None if text is None else float(text)) == row.get(key), (where, key)


@pytest.mark.parametrize("name", component_params())
def test_output_dependencies_as_declared(fmus, name: str) -> None:
    md = read_model_description(str(fmus.path(name)))
    outputs = [r for r in load_interface(name).VARIABLES if r["causality"] == "output"]
    assert [u.variable.name for u in md.outputs] == [r["name"] for r in outputs]
    for unknown, row in zip(md.outputs, outputs):
        # inputs as the table says; the states an output reads (ME) are locals
        assert [d.name for d in unknown.dependencies if d.causality != "local"] == \
            list(row["depends_on"]), row["name"]


@pytest.mark.parametrize("name", component_params())
def test_units_defined_with_base_units(fmus, name: str) -> None:
    md = read_model_description(str(fmus.path(name)))
    used = {r["unit"] for r in load_interface(name).VARIABLES if r.get("unit")}
    assert {u.name for u in md.unitDefinitions} == used


@pytest.mark.parametrize("name", component_params())
def test_validate_fmu_reports_nothing(fmus, name: str) -> None:
    assert validate_fmu(str(fmus.path(name))) == []


@pytest.mark.parametrize("name", component_params())
def test_capabilities(fmus, name: str) -> None:
    md = read_model_description(str(fmus.path(name)))
    cs = md.coSimulation
    claims_state = bool(getattr(load_interface(name), "CAN_GET_AND_SET_STATE", False))
    # A pythonfmu FMU runs only inside a Python with numpy; a native one needs nothing.
    assert cs.needsExecutionTool is (fmus.flavour == "python")
    assert cs.canInterpolateInputs is False
    assert cs.canBeInstantiatedOnlyOncePerProcess is False
    assert cs.canHandleVariableCommunicationStepSize is True
    assert cs.canGetAndSetFMUstate is claims_state
    assert cs.canSerializeFMUstate is claims_state


def _guid(flavour: str, name: str) -> str:
    return native_token(name, 2) if flavour == "native" else expected_guid(name)


def _build(flavour: str, name: str, dest: Path) -> Path:
    # Not validated again (a minute of fmpy's validator on the controller): the session's
    # build was (test_validate_fmu_reports_nothing), and its model description must equal
    # these builds'.
    return (build_native(name, dest, validate=False) if flavour == "native"
            else build_one(name, dest))


@pytest.mark.parametrize("name", component_params())
def test_guid_is_hash_of_sources(fmus, name: str) -> None:
    assert read_model_description(str(fmus.path(name))).guid == _guid(fmus.flavour, name)


@pytest.mark.parametrize("name", component_params())
def test_build_is_reproducible(fmus, tmp_path: Path, name: str) -> None:
    a = _build(fmus.flavour, name, tmp_path / "a")
    b = _build(fmus.flavour, name, tmp_path / "b")
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        md_a, md_b = za.read("modelDescription.xml"), zb.read("modelDescription.xml")
    assert md_a == md_b  # includes the GUID: no date, no random uuid
    with zipfile.ZipFile(fmus.path(name)) as zs:
        assert zs.read("modelDescription.xml") == md_a
    assert a.read_bytes() == b.read_bytes()  # the whole archive: fixed dates and order


@pytest.mark.parametrize("name", component_params())
def test_bundled_sources_are_the_repository_files(fmus, name: str) -> None:
    with zipfile.ZipFile(fmus.path(name)) as zf:
        if fmus.flavour == "python":
            for src in COMPONENTS[name].sources():
                assert zf.read(f"resources/{src.name}") == src.read_bytes(), src.name
            return
        for src in [*source_files(name, 2), *(NATIVE_DIR / h for h in HEADERS)]:
            assert zf.read(f"sources/{src.name}") == src.read_bytes(), src.name
        header = f"sources/{COMPONENTS[name].folder}_config.h"
        assert zf.read(header).decode() == config_header(load_interface(name),
                                                          _guid("native", name))
        files = read_model_description(str(fmus.path(name))).buildConfigurations
        assert files[0].sourceFileSets[0].sourceFiles == [p.name for p in
                                                          source_files(name, 2)]


# -- run time behaviour ---------------------------------------------------------------
@pytest.mark.parametrize("name", component_params())
def test_default_run_gives_finite_outputs(instantiate, name: str) -> None:
    inst = instantiate(name)
    for row in drive(inst, 0, 50):
        assert all(math.isfinite(x) for x in row), inst.log_text()
    assert not [m for s, m in inst.messages if s in ("ERROR", "FATAL")]


@pytest.mark.parametrize("name", component_params())
def test_state_round_trip_or_no_claim(instantiate, name: str) -> None:
    if not getattr(load_interface(name), "CAN_GET_AND_SET_STATE", False):
        pytest.skip(f"{name} does not claim canGetAndSetFMUstate (checked in test_capabilities)")
    inst = instantiate(name)
    drive(inst, 0, 20)
    state = inst.fmu.getFMUstate()
    first = drive(inst, 20, 30)
    inst.fmu.setFMUstate(state)
    second = drive(inst, 20, 30)
    inst.fmu.freeFMUstate(state)
    assert first == second  # exact: bit for bit
    assert first[0] != first[-1]  # the outputs moved, so the comparison means something


def test_all_fmus_in_one_process(instantiate) -> None:
    """Every available FMU instantiated at once (shared sys.modules) matches its solo run."""
    names = [p.values[0] for p in component_params() if not p.marks[0].args[0]]
    solo = {}
    for name in names:
        inst = instantiate(name, instance_name=f"solo_{name}")
        solo[name] = drive(inst, 0, 30)
    together = {name: instantiate(name, instance_name=f"together_{name}") for name in names}
    runs: dict[str, list[list[float]]] = {name: [] for name in names}
    for k in range(30):  # interleaved, one step of each per round
        for name, inst in together.items():
            runs[name] += drive(inst, k, 1)
    for name in names:
        assert runs[name] == solo[name], name


def variant(inst: Instance, name: str) -> dict[str, Any]:
    if name in VARIANTS:
        return VARIANTS[name]
    for v in inst.md.modelVariables:
        if v.causality == "parameter" and v.type == "Real" and float(v.start) > 0.0:
            return {v.name: 0.9 * float(v.start)}
    raise AssertionError(f"{name}: no positive Real parameter to vary; add it to VARIANTS")


@pytest.mark.parametrize("name", component_params())
def test_two_instances_do_not_interfere(instantiate, name: str) -> None:
    probe = instantiate(name, instance_name="probe")
    other = variant(probe, name)
    solo_a = drive(instantiate(name, instance_name="solo_a"), 0, 30)
    solo_b = drive(instantiate(name, other, instance_name="solo_b"), 0, 30)
    assert solo_a != solo_b, f"{name}: {other} changes no output; pick another variant"
    a = instantiate(name, instance_name="a")
    b = instantiate(name, other, instance_name="b")
    run_a, run_b = [], []
    for k in range(30):
        run_a += drive(a, k, 1)
        run_b += drive(b, k, 1)
    assert run_a == solo_a
    assert run_b == solo_b


# -- committed cross-check reference results -------------------------------------------
@pytest.mark.parametrize("name", component_params())
def test_reproduces_committed_reference_result(fmus, name: str) -> None:
    """The FMU built from the current sources reproduces ``<Model>_ref.csv`` (written by
    ``python -m ftcosim.fmubuild.crosscheck``): any change of results shows up here."""
    import numpy as np
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    from ftcosim.fmubuild.crosscheck import documentation_dir, read_opt

    doc = documentation_dir(name)
    opt_file, ref_file, in_file = (doc / f"{name}{s}" for s in ("_ref.opt", "_ref.csv",
                                                                "_in.csv"))
    assert opt_file.is_file() and ref_file.is_file(), (
        f"no reference result for {name}: run "
        f"`python -m ftcosim.fmubuild.crosscheck --only {name}` "
        "and commit components/*/documentation/")
    opt = read_opt(opt_file)
    ref = read_csv(ref_file)
    inputs = read_csv(in_file) if in_file.is_file() else None
    result = simulate_fmu(str(fmus.path(name)), start_time=opt["StartTime"],
                          stop_time=opt["StopTime"], step_size=opt["StepSize"],
                          output_interval=opt["StepSize"], relative_tolerance=opt["RelTol"],
                          input=inputs, validate=False)
    assert result.dtype.names == ref.dtype.names
    np.testing.assert_array_equal(result["time"], ref["time"])
    for col in ref.dtype.names[1:]:
        # Same machine, same code: equal to the last bit in practice; 1e-9 relative
        # to the column's scale leaves room for another libm only.
        scale = max(1.0, float(np.max(np.abs(ref[col]))))
        worst = float(np.max(np.abs(result[col] - ref[col])))
        assert worst <= 1e-9 * scale, f"{name}.{col} differs from {ref_file.name} by {worst:.3g}"
