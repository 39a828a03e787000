"""The command line as a new user meets it: help per command, --debug anywhere, readable
``info``, units in ``plot``, no silent overwrite of another input's results, tidy times.
"""
from __future__ import annotations

import json
import logging
import re
import textwrap
from pathlib import Path

import pytest

from ftcosim.cli import build_parser, info_lines, main, result_units, tidy_times

ROOT = Path(__file__).resolve().parents[1]

#: command -> a string that only its own help has (its example), and the commands whose
#: examples must not appear in it.
OWN_EXAMPLE = {
    "run": "ftcosim run scenarios/paper.toml --out out/paper",
    "check": "ftcosim check scenarios/paper.toml --fmu plant=",
    "info": "ftcosim info fmus/Controller.fmu",
    "plot": "ftcosim plot out/paper/paper.csv",
    "reproduce": "ftcosim reproduce --out out/paper",
    "campaign": "ftcosim campaign campaigns/fault_severity.toml",
    "campaign-report": "ftcosim campaign-report out/fault_severity",
    "export-ssp": "ftcosim export-ssp scenarios/paper.toml -o out/paper.ssp",
}


def help_of(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", sorted(OWN_EXAMPLE))
def test_each_help_shows_its_own_example_and_describes_its_arguments(command, capsys):
    text = help_of(command, capsys)
    assert OWN_EXAMPLE[command] in text
    for other, example in OWN_EXAMPLE.items():
        if other != command and not example.startswith(f"ftcosim {command} "):
            assert f"  {example}" not in text, f"{command} --help shows {other}'s example"
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    for action in sub._actions:
        if action.dest != "help":
            assert action.help, f"{command}: argument {action.dest} has no help"
    # no line of the help runs over (the export-ssp epilog once lost its line break)
    assert all(len(line) <= 100 for line in text.splitlines()), command


def test_debug_and_log_level_are_accepted_after_the_command(tmp_path, capsys):
    missing = str(tmp_path / "nothere.toml")
    assert main(["check", missing]) == 2
    assert "Traceback" not in capsys.readouterr().err
    for argv in (["--debug", "check", missing], ["check", missing, "--debug"],
                 ["check", "--debug", missing]):
        with pytest.raises(ValueError, match="scenario file not found"):
            main(argv)
    args = build_parser().parse_args(["--debug", "check", missing])
    assert args.debug is True and args.log_level == "WARNING"
    args = build_parser().parse_args(["check", missing, "--log-level", "INFO"])
    assert args.debug is False and args.log_level == "INFO"


def test_info_fits_the_width_and_keeps_every_variable(capsys):
    fmu = ROOT / "fmus" / "Actuator.fmu"
    if not fmu.is_file():
        pytest.skip("fmus/Actuator.fmu not built (build_fmus.py)")
    assert main(["info", str(fmu), "--width", "100"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(line) for line in lines) <= 100
    assert "FaultKind = Enumeration(abrupt=1, incipient=2, stuck=3, float=4)" in out
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    for v in md.modelVariables:  # every variable keeps a row of its own
        assert any(line.split()[:1] == [v.name] for line in lines), v.name
    wide = info_lines(md, "Actuator.fmu", width=220)
    assert max(len(line) for line in wide) <= 220
    assert len(wide) < len(lines)  # descriptions beside the columns when there is room


def test_plot_labels_axes_with_declared_units(tmp_path, mocks, capsys):
    path = tmp_path / "chain.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.3
        step = 0.1
        [components.src]
        fmu = "{mocks}/Source.fmu"
        [components.int]
        fmu = "{mocks}/Integrator.fmu"
        [connections]
        "src.y" = "int.u"
        """))
    assert main(["run", str(path), "--out", str(tmp_path)]) == 0
    from fmpy import read_model_description

    md = read_model_description(str(mocks / "Integrator.fmu"))
    declared = {v.name: getattr(v, "unit", None) for v in md.modelVariables}
    units, why = result_units(tmp_path / "chain.csv", ["int.x", "src.y"])
    assert why is None
    assert units["int.x"] == (declared["x"] or "-")
    assert set(units) == {"int.x", "src.y"}
    (tmp_path / "chain.json").unlink()
    units, why = result_units(tmp_path / "chain.csv", ["int.x"])
    assert units == {} and "chain.json" in why
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "chain.csv"), "int.x"]) == 0
    assert "warning: chain.csv: no units: chain.json" in capsys.readouterr().err


def test_results_of_another_input_are_not_replaced_silently(tmp_path, mocks, capsys):
    body = textwrap.dedent(f"""
        [experiment]
        stop = 0.2
        step = 0.1
        [components.src]
        fmu = "{mocks}/Source.fmu"
        """)
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "same.toml").write_text(body)
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "a" / "same.toml"), "--out", str(out)]) == 0
    assert main(["run", str(tmp_path / "a" / "same.toml"), "--out", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err  # a rerun of the same input
    assert main(["run", str(tmp_path / "b" / "same.toml"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert (f"ftcosim: warning: {out / 'same'}.csv held the results of "
            f"{tmp_path / 'a' / 'same.toml'}; replacing them with those of "
            f"{tmp_path / 'b' / 'same.toml'} (give --out to keep both)") in err
    meta = json.loads((out / "same.json").read_text())
    assert meta["scenario_file"] == str(tmp_path / "b" / "same.toml")


def test_times_in_log_lines_are_tidy(caplog):
    assert tidy_times("Controller at t = 15.312000000000001: |e1| = [0.20002088121316222]") \
        == "Controller at t = 15.312: |e1| = [0.20002088121316222]"
    assert tidy_times("failed at t = 0.30000000000000004 s") == "failed at t = 0.3 s"
    assert tidy_times("t = 2.5 and t = 1e-3") == "t = 2.5 and t = 1e-3"
    from ftcosim.cli.report import _TidyFormatter

    record = logging.LogRecord("ftcosim.fmu.c", logging.WARNING, __file__, 1,
                               "at t = %s: x", (repr(0.1 * 3),), None)
    assert re.fullmatch(r"WARNING ftcosim\.fmu\.c: at t = 0\.3: x",
                        _TidyFormatter("%(levelname)s %(name)s: %(message)s").format(record))
