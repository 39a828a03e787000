"""Parameter and start values are checked against the model description before any FMU is
instantiated, and every problem of every stage is reported in one pass (issue 11, point 4).

The rules: the declared ``min``/``max`` (the components' ``RANGES``, written into every
build's model description), enumeration items, FMI 2 Integer = 32 bits, Boolean, finite
Real. Checked on the FMI 2.0 native FMUs, their pythonfmu twins and the FMI 3.0 builds
(native and pythonfmu3), which write the ranges each in their own code.
"""
from __future__ import annotations

import re
import textwrap
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest

from ftcosim.cli import main
from ftcosim.fmubuild.build import build_one
from ftcosim.fmubuild.build3 import build3_one
from ftcosim.fmubuild.native import build_native
from ftcosim.master.coercion import INT32, coerce, range_problem
from ftcosim.master.errors import ScenarioError
from ftcosim.master.overrides import parse_sets
from ftcosim.master.validate import check_file

FLAVOURS = ("native", "python", "native-fmi3", "python-fmi3")


@pytest.fixture(scope="module", params=FLAVOURS)
def loop(request: pytest.FixtureRequest, native_fmus,
         tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Plant and Controller of one flavour (file names Plant.fmu, Controller.fmu)."""
    flavour = request.param
    root = tmp_path_factory.mktemp(flavour)
    build = {"native": native_fmus.path, "python": lambda n: build_one(n, root),
             "native-fmi3": lambda n: build_native(n, root, fmi=3),
             "python-fmi3": lambda n: build3_one(n, root)}[flavour]
    return {name: build(name) for name in ("Plant", "Controller")}


def scenario(tmp_path: Path, loop: dict[str, Path], plant: str = "", controller: str = "",
             extra: str = "", name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.01
        [components.plant]
        fmu = "{loop['Plant']}"
        {plant}
        [components.controller]
        fmu = "{loop['Controller']}"
        {controller}
        """) + textwrap.dedent(extra), encoding="utf-8")
    return path


def errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> list[str]:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert all(line.startswith(("ftcosim: error: ", "ftcosim: warning: ")) for line in lines)
    return [line.removeprefix("ftcosim: error: ") for line in lines
            if line.startswith("ftcosim: error: ")]


BAD_PLANT = 'parameters = { m1 = -1.0, "q0[1]" = nan, m2 = 1e400 }'
BAD_CONTROLLER = ("parameters = { mode = 9, ft_p = 2147483648, barrier_floor = 1.5, "
                  "paper_eq50 = 1, ft_q = -2147483649 }")
WANT = [
    "s.toml: component 'plant': parameter 'm1' = -1.0 is below its min 0.0 (Plant.fmu)",
    "s.toml: component 'plant': parameter 'q0[1]' = nan: finite value expected (Plant.fmu)",
    "s.toml: component 'plant': parameter 'm2' = inf: finite value expected (Plant.fmu)",
    "s.toml: component 'controller': parameter 'mode' = 9: no item of ControlMode has value "
    "9 (Controller.fmu)",
    "s.toml: component 'controller': parameter 'ft_p' = 2147483648: past the 32-bit Integer "
    "range -2147483648 .. 2147483647 (Controller.fmu)",
    "s.toml: component 'controller': parameter 'barrier_floor' = 1.5 is above its max 1.0 "
    "(Controller.fmu)",
    "s.toml: component 'controller': parameter 'paper_eq50' = 1: Boolean value (true/false) "
    "expected (Controller.fmu)",
    "s.toml: component 'controller': parameter 'ft_q' = -2147483649: past the 32-bit Integer "
    "range -2147483648 .. 2147483647 (Controller.fmu)",
]


def test_every_bad_value_is_named_with_its_rule(tmp_path, loop, capsys) -> None:
    path = scenario(tmp_path, loop, BAD_PLANT, BAD_CONTROLLER)
    assert errors(["check", str(path)], capsys) == WANT


def test_run_refuses_them_before_any_fmu_is_loaded(tmp_path, loop, capsys,
                                                   monkeypatch) -> None:
    import ftcosim.master.runner as runner

    def no_instances(*args, **kwargs):
        raise AssertionError("an FMU was instantiated")

    monkeypatch.setattr(runner, "build_system", no_instances)
    path = scenario(tmp_path, loop, BAD_PLANT, BAD_CONTROLLER)
    out = tmp_path / "out"
    assert errors(["run", str(path), "--out", str(out)], capsys) == WANT
    assert not out.exists() or not list(out.iterdir())


def test_values_on_the_bounds_pass(tmp_path, loop, capsys) -> None:
    path = scenario(tmp_path, loop, 'parameters = { m1 = 0.0, "q0" = [1e300, -1e300] }',
                    'parameters = { mode = 5, barrier_floor = 1.0, ft_p = 2147483647, '
                    'ft_q = 1, paper_eq50 = true }')
    assert main(["check", str(path)]) == 0, capsys.readouterr().err
    path = scenario(tmp_path, loop, controller='parameters = { mode = "pd" }')
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


def test_enumeration_names_and_start_values(tmp_path, loop, capsys) -> None:
    path = scenario(tmp_path, loop, 'start = { "tau[1]" = "x", "tau_ext" = [1.0, inf] }',
                    'parameters = { mode = "nope" }')
    assert errors(["check", str(path)], capsys) == [
        "s.toml: component 'plant': start value 'tau[1]' = 'x': Real value expected "
        "(Plant.fmu)",
        "s.toml: component 'plant': start value 'tau_ext[2]' = inf: finite value expected "
        "(Plant.fmu)",
        "s.toml: component 'controller': parameter 'mode' = 'nope': not an item of "
        "ControlMode; items: ffdsc, fdsc, uncompensated, mb, pd (Controller.fmu)"]


def test_set_values_and_inherited_values_are_checked_too(tmp_path, loop, capsys) -> None:
    scenario(tmp_path, loop, "parameters = { m1 = -2.0 }", name="base.toml")
    child = tmp_path / "child.toml"
    child.write_text('extends = "base.toml"\n', encoding="utf-8")
    # An unknown component in --set hides nothing: the other settings are checked too.
    assert errors(["run", str(child), "--out", str(tmp_path / "out"), "--set", "nope.x=1",
                   "--set", "plant.m2=-5", "--set", "controller.mode=9"], capsys) == [
        "child.toml: --set nope.x: unknown component 'nope' (components: plant, controller)",
        "child.toml: component 'plant': parameter 'm1' = -2.0 is below its min 0.0 "
        "(Plant.fmu)",
        "child.toml: component 'plant': parameter 'm2' = -5 is below its min 0.0 "
        "(Plant.fmu)",
        "child.toml: component 'controller': parameter 'mode' = 9: no item of ControlMode "
        "has value 9 (Controller.fmu)"]


def test_schema_and_wiring_problems_in_one_error(tmp_path, loop) -> None:
    path = scenario(tmp_path, loop, "parameters = { m1 = -1.0 }", extra="""
        [connections]
        "plant.qq" = "controller.q"
        "ghost.y" = "controller.dq"
        [components.ghost]
        fmu = 5
        """)
    path.write_text(path.read_text().replace("stop = 0.01", "stop = 0.01\nstpo = 2"))
    with pytest.raises(ScenarioError) as info:
        check_file(path, sets={"nope.x": 1, "controller.mode": 9})
    assert info.value.problems == [
        "s.toml: --set nope.x: unknown component 'nope' (components: plant, controller, "
        "ghost)",
        "s.toml: unknown key 'stpo' in [experiment]; did you mean 'stop'? allowed: "
        + info.value.problems[1].partition("allowed: ")[2],
        "s.toml: [components.ghost] fmu must be a path (string)",
        "s.toml: component 'plant': parameter 'm1' = -1.0 is below its min 0.0 (Plant.fmu)",
        "s.toml: component 'controller': parameter 'mode' = 9: no item of ControlMode has "
        "value 9 (Controller.fmu)",
        "s.toml: connection 'plant.qq' -> 'controller.q': variable 'qq' not found in "
        "component 'plant' (Plant.fmu); did you mean 'q'?",
    ]  # no "unknown component 'ghost'": its own problem is said, not its consequences
    assert "step" in info.value.problems[1]


def test_every_malformed_set_is_reported_at_once() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_sets(["plant", "plant.m1=1", "m2=3"])
    assert info.value.problems == ["--set plant: expected comp.var=value",
                                   "--set m2=3: expected comp.var=value"]


def var(type_: str, **kw):
    return SimpleNamespace(type=type_, declaredType=kw.pop("declared", None), **kw)


@pytest.mark.parametrize(("value", "ok"), [(INT32[0], True), (INT32[1], True),
                                           (INT32[0] - 1, False), (INT32[1] + 1, False),
                                           (2**63, False)])
def test_integers_are_32_bit(value: int, ok: bool) -> None:
    if ok:
        assert coerce(var("Integer"), value) == value
    else:
        with pytest.raises(ValueError, match="past the 32-bit Integer range"):
            coerce(var("Integer"), value)


def test_a_real_past_float_is_not_finite() -> None:
    with pytest.raises(ValueError, match="^finite value expected$"):
        coerce(var("Real"), 10**400)


def test_ranges_of_the_variable_or_its_declared_type() -> None:
    assert range_problem(var("Real", min="0.0", max=None), -0.5) == "is below its min 0.0"
    assert range_problem(var("Real", min="0.0", max=None), 0.0) is None
    typed = var("Real", min=None, max=None, declared=SimpleNamespace(min="-1", max="1"))
    assert range_problem(typed, 1.5) == "is above its max 1"
    assert range_problem(typed, -1.0) is None
    own = var("Real", min="-5", max=None, declared=SimpleNamespace(min="0", max=None))
    assert range_problem(own, -2.0) is None  # the variable's own min wins
    assert range_problem(var("Integer", min="1", max="5"), 6) == "is above its max 5"
    assert range_problem(var("Boolean", min="1", max=None), False) is None
    assert range_problem(var("Real", min="abc", max=None), 1.0) == (
        "cannot be checked: the FMU declares min = 'abc', not a number")


def test_an_ssp_archive_gets_one_pass_too(tmp_path, native_fmus, capsys) -> None:
    """Schema problems of an archive (a bad annotation) and its wiring and values."""
    plain = {"Plant": native_fmus.path("Plant"), "Controller": native_fmus.path("Controller")}
    path = scenario(tmp_path, plain, extra='[connections]\n"plant.q" = "controller.q"\n')
    ssp = tmp_path / "s.ssp"
    assert main(["export-ssp", str(path), "-o", str(ssp)]) == 0
    capsys.readouterr()
    with zipfile.ZipFile(ssp) as z:
        files = {n: z.read(n) for n in z.namelist()}
    ssd = files["SystemStructure.ssd"].decode()
    ssd = re.sub(r'(<ftc:Scenario [^>]*?)step="[^"]*"', r'\1step="abc"', ssd)
    ssd = ssd.replace('endConnector="q[1]"', 'endConnector="qq[1]"')
    files["SystemStructure.ssd"] = ssd.encode()
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    assert errors(["check", str(bad)], capsys) == [
        "bad.ssp: Scenario step = 'abc' is not a number",
        "bad.ssp: connection 'plant.q[1]' -> 'controller.qq[1]': variable 'qq[1]' not found "
        "in component 'controller' (Controller.fmu); did you mean 'q[1]' or 'dq[1]' or "
        "'v[1]'?"]
    assert errors(["run", str(bad), "--set", "plant.m1=-3", "--out", str(tmp_path / "o")],
                  capsys)[1:] == [
        "bad.ssp: component 'plant': parameter 'm1' = -3 is below its min 0.0 (Plant.fmu)",
        "bad.ssp: connection 'plant.q[1]' -> 'controller.qq[1]': variable 'qq[1]' not found "
        "in component 'controller' (Controller.fmu); did you mean 'q[1]' or 'dq[1]' or "
        "'v[1]'?"]


def test_a_rule_only_the_fmu_knows_is_bad_input_too(tmp_path, native_fmus, capsys) -> None:
    """``ft_p`` must be odd and > ``ft_q``: no modelDescription attribute says so, the
    controller refuses it at initialisation (NaN outputs and a warning naming the rule),
    and ``ftcosim run`` exits 2 (bad input), not 1, without a partial-results line."""
    from fixtures.scenarios import paper_loop

    from ftcosim.cli import main

    path = paper_loop(tmp_path, native_fmus, "paper_ffdsc.toml")
    code = main(["run", str(path), "--set", "controller.ft_p=4", "--stop", "0.01",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "component 'controller' failed at initialisation" in err
    assert "parameter p = 4.0 must be an odd integer" in err
    assert "partial results" not in err


def test_every_bad_element_of_a_vector_is_named(tmp_path, loop, capsys) -> None:
    path = scenario(tmp_path, loop, controller='parameters = { K1 = [-1.0, -2.0], '
                                               'Kd = ["x", "y"] }')
    assert errors(["check", str(path)], capsys) == [
        "s.toml: component 'controller': parameter 'K1[1]' = -1.0 is below its min 0.0 "
        "(Controller.fmu)",
        "s.toml: component 'controller': parameter 'K1[2]' = -2.0 is below its min 0.0 "
        "(Controller.fmu)",
        "s.toml: component 'controller': parameter 'Kd[1]' = 'x': Real value expected "
        "(Controller.fmu)",
        "s.toml: component 'controller': parameter 'Kd[2]' = 'y': Real value expected "
        "(Controller.fmu)"]
