"""The rules of ftcosim.master.validate one by one: value coercion, units through declared
types, feedthrough maps, name suggestions, references to broken FMUs."""
from __future__ import annotations

import math
import textwrap
from types import SimpleNamespace

import pytest

from ftcosim.master.coercion import coerce
from ftcosim.master.errors import ScenarioError
from ftcosim.master.scenario import load_scenario
from ftcosim.master.validate import check
from ftcosim.master.variables import _suggest, _unit, feedthrough_map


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


def test_unit_of_a_variable_by_name() -> None:
    from ftcosim.master.variables import unit_of

    md = SimpleNamespace(modelVariables=[
        SimpleNamespace(name="q", unit=None, declaredType=SimpleNamespace(unit="rad")),
        SimpleNamespace(name="tau", unit="N.m", declaredType=None),
        SimpleNamespace(name="k", unit=None, declaredType=None)])
    assert [unit_of(md, n) for n in ("tau", "q", "k", "nope")] == ["N.m", "rad", None, None]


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


def test_every_problem_of_every_kind_is_reported_at_once(tmp_path, mocks) -> None:
    """Two of each: a check that stopped at its first problem (break for continue) shows."""
    from fixtures.mock_fmus import patch_model_description

    src_int = patch_model_description(mocks / "Source.fmu", retype={"y": "Integer"},
                                      dest=tmp_path / "SourceInt.fmu")
    gain_str = patch_model_description(mocks / "Gain.fmu", retype={"k": "String"},
                                       dest=tmp_path / "GainStr.fmu")
    int_int = patch_model_description(mocks / "Integrator.fmu",
                                      retype={"w[1]": "Integer", "w[2]": "Integer"},
                                      dest=tmp_path / "IntegratorInt.fmu")
    path = write(tmp_path, f"""
        [experiment]
        order = ["src", "int"]
        [components.gone1]
        fmu = "{tmp_path}/gone1.fmu"
        [components.gone2]
        fmu = "{tmp_path}/gone2.fmu"
        [components.src]
        fmu = "{mocks}/Source.fmu"
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        parameters = {{ nope1 = 1.0, nope2 = 2.0, u = 1.0, w = 1.0, trace = true }}
        start = {{ w = [1.0, 2.0, 3.0], x = 1.0, z = 1.0 }}
        [components.gain]
        fmu = "{mocks}/GainInt.fmu"
        [components.isrc]
        fmu = "{src_int}"
        [components.sgain]
        fmu = "{gain_str}"
        [components.iint]
        fmu = "{int_int}"
        [connections]
        "src.qqq1" = "int.u"
        "src.qqq2" = "int.u"
        "int.z" = "gain.u"
        "isrc.y" = "gain.u"
        "src.y" = ["int.w[1]", "int.w[2]"]
        [signals."int.w"]
        type = "constant"
        value = 1.0
        [signals."src.y"]
        type = "constant"
        value = 1.0
        [signals."int.nope"]
        type = "constant"
        value = 1.0
        [signals."int.nope7"]
        type = "constant"
        value = 1.0
        [signals."int.z"]
        type = "constant"
        value = 1.0
        [signals."sgain.u"]
        type = "table"
        file = "{tmp_path}/none1.csv"
        [signals."iint.u"]
        type = "table"
        file = "{tmp_path}/none2.csv"
        [[events]]
        target = "int.nope3"
        action = "bias"
        value = 1.0
        [[events]]
        target = "int.nope4"
        action = "bias"
        value = 1.0
        [[events]]
        target = "iint.w"
        action = "bias"
        value = 1.0
        [record]
        variables = ["int.nope5", "int.nope6", "sgain.k", "int.x"]
        """)
    assert problems(path) == [
        f"component 'gone1': FMU file not found: {tmp_path}/gone1.fmu",
        f"component 'gone2': FMU file not found: {tmp_path}/gone2.fmu",
        "component 'int': parameter 'nope1' not found in Integrator.fmu",
        "component 'int': parameter 'nope2' not found in Integrator.fmu",
        "component 'int': 'u' is not a parameter (causality input); set it under start",
        "component 'int': 'w[1]' is not a parameter (causality input); set it under start",
        "component 'int': 'w[2]' is not a parameter (causality input); set it under start",
        "component 'int': start 'w': 3 values for 2 elements",
        "component 'int': start 'x': variable has no start value to set (causality output)",
        "component 'int': start 'z[1]': variable has no start value to set (causality "
        "output)",
        "component 'int': start 'z[2]': variable has no start value to set (causality "
        "output)",
        "connection 'src.qqq1' -> 'int.u': variable 'qqq1' not found in component 'src' "
        "(Source.fmu)",
        "connection 'src.qqq2' -> 'int.u': variable 'qqq2' not found in component 'src' "
        "(Source.fmu)",
        "connection 'int.z' -> 'gain.u': 2 source elements for 1 destination elements",
        "connection 'isrc.y' -> 'gain.u': only Real connections are supported (this is "
        "Integer)",
        "input 'int.w[1]' is driven twice: by connection from 'src.y' and by a constant signal",
        "input 'int.w[2]' is driven twice: by connection from 'src.y' and by a constant signal",
        "signal 'src.y': 'src.y' must be a Real input (is Real output)",
        "signal 'int.nope': variable 'nope' not found in component 'int' (Integrator.fmu)",
        "signal 'int.nope7': variable 'nope7' not found in component 'int' (Integrator.fmu)",
        "signal 'int.z': 'int.z[1]' must be a Real input (is Real output)",
        "signal 'int.z': 'int.z[2]' must be a Real input (is Real output)",
        f"signal 'sgain.u': [Errno 2] No such file or directory: '{tmp_path}/none1.csv'",
        f"signal 'iint.u': [Errno 2] No such file or directory: '{tmp_path}/none2.csv'",
        "event #1 on 'int.nope3': variable 'nope3' not found in component 'int' "
        "(Integrator.fmu)",
        "event #2 on 'int.nope4': variable 'nope4' not found in component 'int' "
        "(Integrator.fmu)",
        "event #3 on 'iint.w': 'iint.w[1]' must be a Real input, output or tunable parameter "
        "(is Integer input, continuous)",
        "event #3 on 'iint.w': 'iint.w[2]' must be a Real input, output or tunable parameter "
        "(is Integer input, continuous)",
        "[record] variables: variable 'nope5' not found in component 'int' (Integrator.fmu)",
        "[record] variables: variable 'nope6' not found in component 'int' (Integrator.fmu)",
        "[record] variables: 'sgain.k' is String; only numeric variables are recorded",
        "[experiment] order ['src', 'int'] must list every component exactly once: gone1, "
        "gone2, src, int, gain, isrc, sgain, iint",
    ]


def test_two_signals_on_one_input_are_refused(tmp_path, mocks) -> None:
    path = write(tmp_path, f"""
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        [signals."int.w"]
        type = "constant"
        value = 1.0
        [signals."int.w[2]"]
        type = "sine"
        amplitude = 1.0
        """)
    assert problems(path) == ["input 'int.w[2]' is driven twice: by a constant signal and by "
                              "a sine signal"]


def test_algebraic_loop_is_named_by_its_cycle_only(tmp_path, mocks) -> None:
    # a.y feeds c (a dead end, searched first) and b; b.y feeds a: the loop is a -> b -> a.
    path = write(tmp_path, f"""
        [components.a]
        fmu = "{mocks}/Gain.fmu"
        [components.b]
        fmu = "{mocks}/Gain.fmu"
        [components.c]
        fmu = "{mocks}/Gain.fmu"
        [connections]
        "a.y" = ["c.u", "b.u"]
        "b.y" = "a.u"
        """)
    assert problems(path) == ["algebraic loop of direct-feedthrough outputs: a.y -> b.y -> a.y"]


def test_duplicate_record_names_are_recorded_once(tmp_path, mocks) -> None:
    path = write(tmp_path, f"""
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        [record]
        variables = ["int.z", "int.z[1]", "int.x", "int.z"]
        """)
    wiring = check(load_scenario(path))
    assert [p.name for p in wiring.record] == ["int.z[1]", "int.z[2]", "int.x"]
    # the unconnected inputs are the only warnings (not every variable without a driver)
    assert wiring.warnings == [
        "s.toml: input 'int.u' is not connected; it keeps its start value 0",
        "s.toml: input 'int.w[1]' is not connected; it keeps its start value 0",
        "s.toml: input 'int.w[2]' is not connected; it keeps its start value 0"]


def test_stop_a_nanosecond_off_the_grid_is_a_warning(tmp_path, mocks) -> None:
    path = write(tmp_path, f"""
        [experiment]
        start = 0.5
        stop = 0.600000001
        step = 0.001
        [components.src]
        fmu = "{mocks}/Source.fmu"
        """)
    assert check(load_scenario(path)).warnings == [
        "s.toml: stop - start is not a multiple of step: the grid ends at t = 0.6 s, before "
        "stop = 0.6 s"]
    path.write_text(path.read_text().replace("0.600000001", "0.6"))
    assert check(load_scenario(path)).warnings == []  # on the grid from start = 0.5


def test_table_with_only_a_time_column_is_refused(tmp_path) -> None:
    from ftcosim.master.signals import make_sources

    (tmp_path / "t.csv").write_text("time\n0\n1\n")
    with pytest.raises(ValueError, match=r"^table column None not in \[\]$"):
        make_sources("table", {"file": str(tmp_path / "t.csv")}, 1)


def test_integer_and_enumeration_values_end_at_the_32_bit_range() -> None:
    lo, hi = -2**31, 2**31 - 1
    for type_ in ("Integer", "Enumeration"):
        v = var(type_, {} if type_ == "Enumeration" else None)
        assert coerce(v, lo) == lo and coerce(v, hi) == hi
        for bad in (lo - 1, hi + 1):
            with pytest.raises(ValueError, match=r"past the 32-bit .*range -2147483648 .. "
                                                 r"2147483647$"):
                coerce(v, bad)


def test_a_max_is_checked_without_a_min() -> None:
    from ftcosim.master.coercion import range_problem

    v = SimpleNamespace(type="Real", min=None, max="2.5", declaredType=None)
    assert range_problem(v, 3.0) == "is above its max 2.5"
    assert range_problem(v, 2.5) is None


def test_settings_a_swapped_fmu_lacks_are_dropped_with_one_warning(tmp_path, mocks) -> None:
    from ftcosim.master.validate import check_file

    path = write(tmp_path, f"""
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        parameters = {{ x0 = 1.0, trace = true }}
        start = {{ "w[1]" = 2.0, u = 0.5 }}
        """)
    wiring = check_file(path, swap={"int": mocks / "Gain.fmu"})
    assert wiring.warnings == ["s.toml: component 'int': Gain.fmu (replacing Integrator.fmu) "
                               "has no 'x0', 'w[1]' (start value): left out of the run",
                               "s.toml: input 'int.u' is not connected; it keeps its start "
                               "value 0.5"]
    assert [(v.name, value) for v, value in wiring.settings["int"]] == [("trace", True),
                                                                         ("u", 0.5)]
    assert wiring.dropped == {"int": ["x0", "w[1]"]}
