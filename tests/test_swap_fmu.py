"""Swapping one component's FMU in one line: ``--fmu comp=Other.fmu`` and ``extends``.

Semantics (docs/scenarios.md, "Swapping a component's FMU"): settings written for the
replaced FMU that the new one lacks are dropped with one warning naming them; settings the
user writes for the new FMU, connections, signals, events and recorded variables it cannot
satisfy are errors, all reported at once. The other tool's FMU here is the C plant of the
test fixtures (CPlant.fmu, gcc, no pythonfmu) and variants of its model description.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fixtures.cplant.build_cplant import cplant_fmu

import ftcosim
from ftcosim.cli import main
from ftcosim.master.overrides import parse_swaps
from ftcosim.master.scenario import load_scenario
from ftcosim.master.validate import check

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
PAPER_BASE = ROOT / "scenarios" / "paper_base.toml"
NAMES = {"reference": "Reference", "controller": "Controller", "actuator": "Actuator",
         "plant": "Plant"}

EQ50_LINE = ('    <ScalarVariable name="paper_eq50" valueReference="0" causality="parameter" '
             'variability="fixed"><Boolean start="false"/></ScalarVariable>\n')


def variant(dest: Path, name: str, edits: list[tuple[str, str]]) -> Path:
    """A copy of CPlant.fmu whose modelDescription.xml has ``edits`` (old, new) applied."""
    src = cplant_fmu()
    out = dest / name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in edits:
                    assert old in text, old
                    text = text.replace(old, new)
                data = text.encode()
            zout.writestr(item, data)
    return out


@pytest.fixture(scope="module")
def loop(fmus, tmp_path_factory) -> Path:
    """scenarios/paper.toml on this session's FMUs (fmus/ may be stale)."""
    folder = tmp_path_factory.mktemp("swap")
    lines = [f'extends = "{PAPER}"']
    for comp, name in NAMES.items():
        lines += [f"[components.{comp}]", f'fmu = "{fmus.path(name)}"']
    path = folder / "paper.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def ext_plant(tmp_path_factory) -> Path:
    """A plant FMU of another tool without the paper_eq50 parameter (the issue's case)."""
    return variant(tmp_path_factory.mktemp("ext"), "ExtPlant.fmu", [(EQ50_LINE, "")])


def child(tmp_path: Path, base: Path, body: str, name: str = "child.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'extends = "{base}"\n' + body)
    return path


def errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> list[str]:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line.removeprefix("ftcosim: error: ") for line in err.splitlines()
            if line.startswith("ftcosim: error: ")]


def test_extends_changing_only_the_fmu_drops_inherited_parameters(loop, ext_plant, tmp_path,
                                                                  capsys):
    path = child(tmp_path, loop, f'[components.plant]\nfmu = "{ext_plant}"\n')
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr()
    warnings = [w for w in out.err.splitlines() if "left out" in w]
    assert warnings == ["ftcosim: warning: child.toml: component 'plant': ExtPlant.fmu "
                        "(replacing Plant.fmu) has no 'paper_eq50': left out of the run"]
    assert f"plant: {ext_plant} (CPlant, gcc (ftcosim test fixture)) replaces Plant.fmu" \
        in out.out
    wiring = check(load_scenario(path))
    assert wiring.dropped == {"plant": ["paper_eq50"]}
    assert wiring.settings["plant"] == []
    # the controller's inherited settings are kept: its FMU did not change
    assert {v.name for v, _ in wiring.settings["controller"]} == {"mode", "paper_eq50"}


def test_command_line_swap_is_the_same_as_extends(loop, ext_plant, tmp_path, capsys):
    assert main(["check", str(loop), "--fmu", f"plant={ext_plant}"]) == 0
    err = capsys.readouterr().err
    assert "component 'plant': ExtPlant.fmu (replacing Plant.fmu) has no 'paper_eq50'" in err
    sc = load_scenario(loop, swap=parse_swaps([f"plant={ext_plant}"]))
    assert sc.components["plant"].fmu == ext_plant
    assert sc.resolved["components"]["plant"]["fmu"] == str(ext_plant)


def test_settings_written_for_the_new_fmu_stay_errors(loop, ext_plant, tmp_path, capsys):
    # in the file that swaps: a typo there must not vanish into a warning
    path = child(tmp_path, loop, f'[components.plant]\nfmu = "{ext_plant}"\n'
                 'parameters = { paper_eq50 = true }\n')
    assert errors(["check", str(path)], capsys) == [
        "child.toml: component 'plant': parameter 'paper_eq50' not found in ExtPlant.fmu"]
    # on the command line beside --fmu
    assert main(["run", str(loop), "--fmu", f"plant={ext_plant}", "--set",
                 "plant.paper_eq50=true", "--stop", "0.01", "--out", str(tmp_path)]) == 2
    assert "parameter 'paper_eq50' not found in ExtPlant.fmu" in capsys.readouterr().err
    # a scenario without extends has nothing inherited: its own settings are binding
    assert main(["check", str(child(tmp_path, loop, "", "plain.toml"))]) == 0


def test_what_the_new_fmu_cannot_satisfy_is_listed_at_once(fmus, tmp_path, capsys):
    bad = variant(tmp_path, "BadPlant.fmu", [
        ('name="dq[1]"', 'name="qd[1]"'), ('name="dq[2]"', 'name="qd[2]"'),
        ('description="Actuator torque 1"><Real unit="N.m"',
         'description="Actuator torque 1"><Real unit="N"'),
        ('name="tau_ext[1]" valueReference="6" causality="input" variability="continuous"',
         'name="tau_ext[1]" valueReference="6" causality="parameter" variability="fixed"'),
    ])
    base = tmp_path / "base.toml"
    lines = [f'extends = "{PAPER_BASE}"']
    for comp, name in NAMES.items():
        lines += [f"[components.{comp}]", f'fmu = "{fmus.path(name)}"']
    base.write_text("\n".join(lines) + "\n")
    path = child(tmp_path, base, '[[events]]\ntarget = "plant.dq[1]"\naction = "bias"\n'
                 "value = 0.1\n")
    found = errors(["check", str(path), "--fmu", f"plant={bad}"], capsys)
    assert found == [
        "child.toml: connection 'plant.dq' -> 'controller.dq': variable 'dq' not found in "
        "component 'plant' (BadPlant.fmu); did you mean 'dq0' or 'q'?",
        "child.toml: connection 'actuator.tau[1]' -> 'plant.tau[1]': unit mismatch: "
        "'actuator.tau[1]' [N.m] -> 'plant.tau[1]' [N]",
        "child.toml: signal 'plant.tau_ext': 'plant.tau_ext[1]' must be a Real input (is "
        "Real parameter)",
        "child.toml: event #1 on 'plant.dq[1]': variable 'dq[1]' not found in component "
        "'plant' (BadPlant.fmu); did you mean 'dq0[1]' or 'q[1]' or 'qd[1]'?",
        "child.toml: [record] variables: variable 'dq' not found in component 'plant' "
        "(BadPlant.fmu); did you mean 'dq0' or 'q'?",
    ]


def test_drop_removes_inherited_settings(loop, tmp_path, capsys):
    path = child(tmp_path, loop, '[components.plant]\ndrop = ["paper_eq50"]\n'
                 '[components.controller]\ndrop = ["paper_eq50"]\n')
    wiring = check(load_scenario(path))
    assert wiring.settings["plant"] == []
    assert {v.name for v, _ in wiring.settings["controller"]} == {"mode"}
    assert "drop" not in json.dumps(wiring.scenario.resolved["components"])
    assert errors(["check", str(child(tmp_path, loop, '[components.plant]\n'
                                      'drop = ["paper_eq5", 3]\n', "bad.toml"))], capsys) \
        == ["bad.toml: [components.plant] drop must be a list of parameter or start-value "
            "names"]
    assert errors(["check", str(child(tmp_path, loop, '[components.plant]\n'
                                      'drop = ["paper_eq5"]\n', "typo.toml"))], capsys) \
        == ["typo.toml: [components.plant] drop 'paper_eq5': no inherited parameter or start "
            "value of that name (inherited: paper_eq50)"]
    alone = tmp_path / "alone.toml"
    alone.write_text(loop.read_text().replace(f'extends = "{PAPER}"\n', "")
                     + 'drop = ["x"]\n')
    assert errors(["check", str(alone)], capsys) == [
        "alone.toml: [components.plant] drop removes inherited settings, but this file "
        "extends no other scenario"]


def test_drop_of_a_vector_name_drops_its_elements(loop, tmp_path):
    base = child(tmp_path, loop, '[components.plant]\nparameters = { "q0[1]" = 0.1, '
                 '"q0[2]" = 0.9 }\n', "base.toml")
    path = child(tmp_path, base, '[components.plant]\ndrop = ["q0"]\n')
    names = {v.name for v, _ in check(load_scenario(path)).settings["plant"]}
    assert names == {"paper_eq50"}


def test_bad_fmu_options(loop, tmp_path, capsys):
    assert errors(["check", str(loop), "--fmu", "plant"], capsys) == [
        "--fmu plant: expected component=path/to/Other.fmu"]
    assert errors(["check", str(loop), "--fmu", f"plnt={cplant_fmu()}"], capsys) == [
        f"paper.toml: --fmu plnt={cplant_fmu()}: unknown component 'plnt' (components: "
        "reference, controller, actuator, plant)"]
    assert errors(["check", str(loop), "--fmu", "plant=nothere.fmu"], capsys) == [
        f"paper.toml: component 'plant': FMU file not found: {Path('nothere.fmu').resolve()}"]


def test_python_flavour_keeps_the_swapped_file():
    # --fmus python redirects the other components to their twins (fmus/python/, built by
    # build_fmus.py), never the file --fmu names
    sc = load_scenario(PAPER, fmus="python", swap={"plant": cplant_fmu()})
    assert sc.components["plant"].fmu == cplant_fmu()
    assert sc.components["controller"].fmu.parent.name == "python"


def test_swapped_run_against_the_default_plant(loop, tmp_path, capsys):
    assert main(["run", str(loop), "--stop", "1", "--out", str(tmp_path / "default")]) == 0
    assert main(["run", str(loop), "--stop", "1", "--out", str(tmp_path / "swap"),
                 "--fmu", f"plant={cplant_fmu()}"]) == 0
    capsys.readouterr()
    meta = json.loads((tmp_path / "swap" / "paper.json").read_text())
    assert meta["fmus"]["plant"]["modelName"] == "CPlant"
    assert meta["scenario"]["components"]["plant"]["fmu"] == str(cplant_fmu())
    a = ftcosim.master.read_csv(tmp_path / "default" / "paper.csv")
    b = ftcosim.master.read_csv(tmp_path / "swap" / "paper.csv")
    for name in ("plant.q[1]", "plant.q[2]", "controller.v[1]"):
        assert np.max(np.abs(a[name] - b[name])) <= 1e-6, name


def test_export_ssp_with_a_swapped_fmu(loop, ext_plant, tmp_path, capsys):
    out = tmp_path / "ext.ssp"
    assert main(["export-ssp", str(loop), "-o", str(out), "--fmu",
                 f"plant={ext_plant}"]) == 0
    text = capsys.readouterr().out
    assert "note: paper.toml: component 'plant': ExtPlant.fmu (replacing Plant.fmu) has no " \
           "'paper_eq50'" in text
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        assert "resources/ExtPlant.fmu" in names
        assert "resources/Plant.fmu" not in names
        ssv = z.read("resources/plant.ssv").decode() if "resources/plant.ssv" in names else ""
    assert "paper_eq50" not in ssv
