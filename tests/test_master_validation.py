"""Bad input: one test per rule of the scenario validation, through the CLI (exit code 2)."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from ftcosim.cli import main

BASE = """
[experiment]
stop = 0.5
step = 0.1

[components.src]
fmu = "{m}/Source.fmu"
[components.gain]
fmu = "{m}/Gain.fmu"
[components.int]
fmu = "{m}/Integrator.fmu"

[connections]
"src.y" = "int.u"
"int.x" = "gain.u"
"""


def write(tmp_path: Path, mocks: Path, text: str, name: str = "s.toml",
          base: bool = True) -> Path:
    body = (BASE if base else "") + textwrap.dedent(text)
    path = tmp_path / name
    path.write_text(body.replace("{m}", str(mocks)))
    return path


def errors_of(path: Path, capsys: pytest.CaptureFixture[str],
              command: str = "check") -> list[str]:
    code = main([command, str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    return [line.removeprefix("ftcosim: error: ") for line in err.splitlines()
            if line.startswith("ftcosim: error: ")]


def test_valid_scenario_passes(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, "")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr()
    assert "Gauss-Seidel order: src -> int -> gain" in out.out
    assert "input 'int.w[1]' is not connected; it keeps its start value" in out.err


def test_fmu_missing(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[components.x]\nfmu = "nothere.fmu"\n')
    assert errors_of(path, capsys) == [
        f"s.toml: component 'x': FMU file not found: {tmp_path / 'nothere.fmu'}"]


def test_fmu_not_a_zip(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[components.x]\nfmu = "{m}/NotAZip.fmu"\n')
    assert errors_of(path, capsys) == [
        f"s.toml: component 'x': not an FMU (not a zip file): {mocks / 'NotAZip.fmu'}"]


def test_fmu_without_cosimulation(tmp_path, mocks, capsys):
    # Model Exchange only is run by the master (tests/test_me_master.py); forced to CS, it
    # is refused with one line.
    path = write(tmp_path, mocks, '[components.x]\nfmu = "{m}/GainME.fmu"\ninterface = "cs"\n')
    assert errors_of(path, capsys) == [
        "s.toml: component 'x': interface = \"cs\": GainME.fmu is Model Exchange only (no "
        "CoSimulation element); leave interface unset or set \"me\""]


def test_fmu_without_binary_for_this_platform(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[components.x]\nfmu = "{m}/GainNoBinary.fmu"\n')
    assert errors_of(path, capsys) == [
        "s.toml: component 'x': GainNoBinary.fmu has no binary for this platform "
        "(binaries/linux64/FtmGain.so)"]


def test_variable_not_found_suggests(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '"src.yy" = "gain.k"\n')
    # '"src.yy"' lands in [connections] (the last table of BASE)
    assert errors_of(path, capsys) == [
        "s.toml: connection 'src.yy' -> 'gain.k': variable 'yy' not found in component "
        "'src' (Source.fmu); did you mean 'y'?"]


def test_unknown_component(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '"sr.y" = "gain.u"\n')
    assert errors_of(path, capsys) == [
        "s.toml: connection 'sr.y' -> 'gain.u': unknown component 'sr'; did you mean 'src'?"]


def test_output_to_output(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '"gain.y" = "src.y"\n')
    assert errors_of(path, capsys) == [
        "s.toml: connection 'gain.y' -> 'src.y': destination 'src.y' is an output, "
        "must be an input"]


def test_input_to_input(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '"gain.u" = "int.w[1]"\n')
    assert errors_of(path, capsys) == [
        "s.toml: connection 'gain.u' -> 'int.w[1]': source 'gain.u' is an input, "
        "must be an output"]


def test_type_mismatch(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, """
        [components.int]
        fmu = "{m}/Integrator.fmu"
        [components.gi]
        fmu = "{m}/GainInt.fmu"
        [connections]
        "int.x" = "gi.u"
        """, base=False)
    assert errors_of(path, capsys) == [
        "s.toml: connection 'int.x' -> 'gi.u': type mismatch: Real -> Integer"]


def test_unit_mismatch(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, """
        [components.a]
        fmu = "{m}/Source.fmu"
        [components.b]
        fmu = "{m}/Gain.fmu"
        [connections]
        "a.y" = "b.u"
        """, base=False)
    assert errors_of(path, capsys) == [
        "s.toml: connection 'a.y' -> 'b.u': unit mismatch: 'a.y' [N.m] -> 'b.u' [rad]"]


def test_input_driven_by_two_connections(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '"gain.y" = "int.u"\n')
    assert errors_of(path, capsys) == [
        "s.toml: input 'int.u' is driven twice: by connection from 'src.y' and by "
        "connection from 'gain.y'"]


def test_input_driven_by_connection_and_signal(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[signals."int.u"]\ntype = "constant"\nvalue = 1.0\n')
    assert errors_of(path, capsys) == [
        "s.toml: input 'int.u' is driven twice: by connection from 'src.y' and by a "
        "constant signal"]


def test_parameter_missing(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, "[components.gain.parameters]\nkk = 2.0\n")
    assert errors_of(path, capsys) == [
        "s.toml: component 'gain': parameter 'kk' not found in Gain.fmu; did you mean 'k'?"]


def test_parameter_non_numeric(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[components.gain.parameters]\nk = "two"\n')
    assert errors_of(path, capsys) == [
        "s.toml: component 'gain': parameter 'k' = 'two': Real value expected (Gain.fmu)"]


def test_enumeration_item_unknown(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, '[components.f]\nfmu = "{m}/Fail.fmu"\n'
                 'parameters = { mode = "explode" }\n')
    assert errors_of(path, capsys) == [
        "s.toml: component 'f': parameter 'mode' = 'explode': not an item of FailMode; "
        "items: discard, raise, nan (Fail.fmu)"]


def test_step_not_positive(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, BASE.replace("step = 0.1", "step = 0.0"), base=False)
    assert errors_of(path, capsys) == ["s.toml: [experiment] step = 0.0 must be > 0"]


def test_stop_not_after_start(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, BASE.replace("stop = 0.5", "start = 1.0\nstop = 0.5"),
                 base=False)
    assert errors_of(path, capsys) == ["s.toml: [experiment] stop = 0.5 must be > start = 1.0"]


def test_extends_cycle(tmp_path, mocks, capsys):
    write(tmp_path, mocks, 'extends = "b.toml"\n', name="a.toml", base=False)
    write(tmp_path, mocks, 'extends = "a.toml"\n', name="b.toml", base=False)
    assert errors_of(tmp_path / "a.toml", capsys) == [
        "a.toml: extends cycle: a.toml -> b.toml -> a.toml"]


def test_unknown_key(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, BASE.replace("step = 0.1", "step = 0.1\nstpo = 2"),
                 base=False)
    from ftcosim.master.schema import _EXPERIMENT_KEYS  # every layer adds its keys

    assert {"stop", "interface", "me_solver", "step_control"} <= _EXPERIMENT_KEYS
    assert errors_of(path, capsys) == [
        "s.toml: unknown key 'stpo' in [experiment]; did you mean 'stop'? allowed: "
        + ", ".join(sorted(_EXPERIMENT_KEYS))]


def test_algebraic_loop_is_named(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, """
        [components.g1]
        fmu = "{m}/Gain.fmu"
        [components.g2]
        fmu = "{m}/Gain.fmu"
        [connections]
        "g1.y" = "g2.u"
        "g2.y" = "g1.u"
        """, base=False)
    assert errors_of(path, capsys) == [
        "s.toml: algebraic loop of direct-feedthrough outputs: g1.y -> g2.y -> g1.y"]


def test_missing_dependencies_mean_feedthrough(tmp_path, mocks, capsys):
    # GainNoDeps declares no dependencies: per FMI its output depends on every input.
    path = write(tmp_path, mocks, """
        [components.g1]
        fmu = "{m}/Gain.fmu"
        [components.g2]
        fmu = "{m}/GainNoDeps.fmu"
        [connections]
        "g1.y" = "g2.u"
        "g2.y" = "g1.u"
        """, base=False)
    assert errors_of(path, capsys) == [
        "s.toml: algebraic loop of direct-feedthrough outputs: g1.y -> g2.y -> g1.y"]


def test_every_problem_reported_at_once(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, """
        "gain.y" = "int.u"
        "src.q" = "gain.u"
        [components.gain.parameters]
        k = true
        """)
    assert errors_of(path, capsys) == [
        "s.toml: component 'gain': parameter 'k' = True: Real value expected (Gain.fmu)",
        "s.toml: input 'int.u' is driven twice: by connection from 'src.y' and by "
        "connection from 'gain.y'",
        "s.toml: connection 'src.q' -> 'gain.u': variable 'q' not found in component 'src' "
        "(Source.fmu)",
    ]


def test_bad_input_on_run_also_exits_2(tmp_path, mocks, capsys):
    path = write(tmp_path, mocks, "[components.gain.parameters]\nkk = 2.0\n")
    assert len(errors_of(path, capsys, command="run")) == 1


def test_missing_scenario_file(tmp_path, capsys):
    assert errors_of(tmp_path / "none.toml", capsys) == [
        f"none.toml: scenario file not found: {tmp_path / 'none.toml'}"]


def test_debug_shows_traceback(tmp_path, mocks):
    path = write(tmp_path, mocks, "[components.gain.parameters]\nkk = 2.0\n")
    with pytest.raises(ValueError, match="parameter 'kk' not found"):
        main(["--debug", "check", str(path)])
