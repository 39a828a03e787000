"""The rules of ftcosim.master.validate one by one: value coercion, units through declared
types, feedthrough maps, name suggestions, references to broken FMUs."""
from __future__ import annotations

import math
import textwrap
from types import SimpleNamespace

import pytest

from ftcosim.master.errors import ScenarioError
from ftcosim.master.scenario import load_scenario
from ftcosim.master.validate import _suggest, _unit, check, coerce, feedthrough_map


def var(type_: str, items: dict[str, int] | None = None, **kw):
    declared = None
    if items is not None:
        declared = SimpleNamespace(name="Mode", items=[SimpleNamespace(name=k, value=v)
                                                      for k, v in items.items()])
    return SimpleNamespace(type=type_, declaredType=declared, **kw)


@pytest.mark.parametrize(("type_", "value", "want"), [
    ("Real", 3, 3.0), ("Real", -0.5, -0.5), ("Integer", 7, 7), ("Boolean", False, False),
    ("String", "x", "x"), ("Enumeration", "b", 2), ("Enumeration", 1, 1),
])
def test_values_are_coerced_to_the_variables_type(type_, value, want) -> None:
    got = coerce(var(type_, {"a": 1, "b": 2} if type_ == "Enumeration" else None), value)
    assert got == want and type(got) is type(want)


@pytest.mark.parametrize(("type_", "value", "message"), [
    ("Real", True, "Real value expected"), ("Real", "1.0", "Real value expected"),
    ("Real", math.inf, "finite value expected"), ("Real", math.nan, "finite value expected"),
    ("Integer", True, "Integer value expected"), ("Integer", 2.0, "Integer value expected"),
    ("Boolean", 1, r"Boolean value \(true/false\) expected"),
    ("Boolean", "true", r"Boolean value \(true/false\) expected"),
    ("String", 1, "String value expected"),
    ("Enumeration", "c", "not an item of Mode; items: a, b"),
    ("Enumeration", 3, "no item of Mode has value 3"),
    ("Enumeration", True, "Enumeration item name or integer expected"),
    ("Enumeration", 1.0, "Enumeration item name or integer expected"),
    ("Binary", b"", "variables of type Binary cannot be set"),
])
def test_values_of_the_wrong_kind_are_refused(type_, value, message) -> None:
    with pytest.raises(ValueError, match=f"^{message}$"):
        coerce(var(type_, {"a": 1, "b": 2} if type_ == "Enumeration" else None), value)


def test_enumeration_without_items_takes_any_integer() -> None:
    assert coerce(var("Enumeration", {}), 42) == 42


def test_unit_from_the_variable_or_its_declared_type() -> None:
    assert _unit(SimpleNamespace(unit="N.m", declaredType=SimpleNamespace(unit="rad"))) == "N.m"
    assert _unit(SimpleNamespace(unit=None, declaredType=SimpleNamespace(unit="rad"))) == "rad"
    assert _unit(SimpleNamespace(unit=None, declaredType=None)) is None


def model(variables: list[tuple[str, str]], outputs: dict[str, list[str] | None]):
    vs = {n: SimpleNamespace(name=n, causality=c) for n, c in variables}
    return SimpleNamespace(
        modelVariables=list(vs.values()),
        outputs=[SimpleNamespace(variable=vs[o], dependencies=None if deps is None
                                 else [vs[d] for d in deps]) for o, deps in outputs.items()])


def test_feedthrough_map_lists_every_output_and_only_outputs() -> None:
    md = model([("u", "input"), ("w", "input"), ("k", "parameter"), ("y", "output"),
                ("z", "output"), ("x", "output"), ("s", "local")],
               {"y": ["u", "k"], "z": None, "x": []})  # k is no input: not a dependency
    assert feedthrough_map(md) == {"y": {"u"}, "z": {"u", "w"}, "x": set()}
    md.outputs = md.outputs[:1]  # outputs missing from ModelStructure depend on all inputs
    assert feedthrough_map(md) == {"y": {"u"}, "z": {"u", "w"}, "x": {"u", "w"}}


def test_suggestions_include_vector_names_and_stop_at_three() -> None:
    md = SimpleNamespace(modelVariables=[SimpleNamespace(name=n) for n in
                                         ("tau[1]", "tau[2]", "gain1", "gain2", "gain3",
                                          "gain4")])
    assert _suggest(md, "tua") == "; did you mean 'tau'?"  # the vector, not its elements
    hint = _suggest(md, "gain")
    assert hint.count("'gain") == 3 and hint.startswith("; did you mean 'gain")
    assert _suggest(md, "zzzzzz") == ""


def write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    return path


def problems(path) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        check(load_scenario(path))
    return [p.split(": ", 1)[1] for p in str(info.value).splitlines()]


def test_references_to_a_broken_fmu_add_no_second_problem(tmp_path, mocks) -> None:
    path = write(tmp_path, f"""
        [components.src]
        fmu = "{mocks}/Source.fmu"
        [components.bad]
        fmu = "{tmp_path}/missing.fmu"
        parameters = {{ k = 1.0 }}
        [connections]
        "src.y" = "bad.u"
        [[events]]
        target = "bad.y"
        action = "bias"
        value = 1.0
        [record]
        variables = ["bad.y", "src.y"]
        """)
    assert problems(path) == [f"component 'bad': FMU file not found: {tmp_path}/missing.fmu"]


@pytest.mark.parametrize("ref", ["srcy", "src.", ".y"])
def test_reference_needs_component_dot_variable(tmp_path, mocks, ref) -> None:
    path = write(tmp_path, f"""
        [components.src]
        fmu = "{mocks}/Source.fmu"
        [record]
        variables = ["{ref}"]
        """)
    want = (f"[record] variables: '{ref}' must be 'component.variable'" if ref != ".y"
            else "[record] variables: unknown component ''")
    assert problems(path) == [want]


FMI1 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="Old" modelIdentifier="Old" guid="{0}"
  numberOfContinuousStates="0" numberOfEventIndicators="0">
<ModelVariables><ScalarVariable name="y" valueReference="0" causality="output"><Real/>
</ScalarVariable></ModelVariables>
</fmiModelDescription>"""


def test_fmi_1_fmu_is_refused_by_version(tmp_path) -> None:
    import zipfile

    fmu = tmp_path / "Old.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", FMI1)
    path = write(tmp_path, f'[components.old]\nfmu = "{fmu}"\n')
    assert problems(path) == ["component 'old': Old.fmu is FMI 1.0; FMI 2.0 and 3.0 are "
                              "supported"]
