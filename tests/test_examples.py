"""The README's swap example and examples/, run as written (paths moved to tmp_path).

The README's commands write to out/swap; here every path under out/ is redirected to
pytest's temporary folder, so that the test leaves the work tree as it was.
"""
from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import pytest

from ftcosim.cli import main
from ftcosim.master.scenario import load_scenario
from ftcosim.master.validate import check

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
sys.path.insert(0, str(ROOT / "examples"))
import compare_runs  # noqa: E402

pytestmark = pytest.mark.skipif(not (ROOT / "fmus" / "Plant.fmu").is_file(),
                                reason="fmus/ not built (build_fmus.py)")


def swap_block() -> list[str]:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("### Swapping a block for another tool's FMU"):]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the README's swap section has no bash block"
    return [line for line in block[1].splitlines() if line.strip()]


def test_readme_swap_example_runs_as_written(tmp_path, capsys):
    lines = swap_block()
    assert lines == [
        "mkdir -p out/swap && .venv/bin/python tests/fixtures/cplant/build_cplant.py out/swap",
        ".venv/bin/ftcosim run scenarios/paper.toml --out out/swap/default",
        ".venv/bin/ftcosim run scenarios/paper.toml --out out/swap/cplant --fmu "
        "plant=out/swap/CPlant.fmu",
        ".venv/bin/python examples/compare_runs.py out/swap/default/paper.csv "
        "out/swap/cplant/paper.csv",
    ]
    out = tmp_path / "out"
    # 1: the documented build command, as a script (it is run as one)
    import runpy

    (out / "swap").mkdir(parents=True)
    argv = sys.argv
    sys.argv = ["build_cplant.py", str(out / "swap")]
    try:
        runpy.run_path(str(ROOT / "tests/fixtures/cplant/build_cplant.py"),
                       run_name="__main__")
    finally:
        sys.argv = argv
    assert (out / "swap" / "CPlant.fmu").is_file()
    # 2-3: the two runs (2 s instead of 20 s)
    paper = str(ROOT / "scenarios" / "paper.toml")
    assert main(["run", paper, "--out", str(out / "swap/default"), "--stop", "2"]) == 0
    assert main(["run", paper, "--out", str(out / "swap/cplant"), "--stop", "2",
                 "--fmu", f"plant={out / 'swap/CPlant.fmu'}"]) == 0
    capsys.readouterr()
    # 4: the comparison
    assert compare_runs.main([str(out / "swap/default/paper.csv"),
                              str(out / "swap/cplant/paper.csv")]) == 0
    text = capsys.readouterr().out
    assert "plant: Plant.fmu (Plant, " in text and "-> CPlant.fmu (CPlant, gcc" in text
    assert re.search(r"plant\.q\[1\] +max \|difference\| = ", text)
    assert "Table 2, reference: e11 = " in text and "within --tol 1e-06" in text


def test_compare_runs_fails_above_the_tolerance(tmp_path, capsys):
    paper = str(ROOT / "scenarios" / "paper.toml")
    for mode in ("ffdsc", "pd"):
        assert main(["run", paper, "--out", str(tmp_path / mode), "--stop", "0.2",
                     "--set", f"controller.mode={mode}"]) == 0
    capsys.readouterr()
    assert compare_runs.main([str(tmp_path / "ffdsc/paper.csv"),
                              str(tmp_path / "pd/paper.csv")]) == 1
    assert "ABOVE --tol" in capsys.readouterr().out


def test_example_scenario_swaps_only_the_plant(tmp_path):
    from fixtures.cplant.build_cplant import build

    (tmp_path / "examples").mkdir()
    (tmp_path / "out" / "swap").mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "paper_cplant.toml", tmp_path / "examples")
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    fmu = build(tmp_path / "out" / "swap")
    scenario = load_scenario(tmp_path / "examples" / "paper_cplant.toml")
    assert scenario.components["plant"].fmu == fmu.resolve()
    assert scenario.components["plant"].replaces == "Plant.fmu"
    wiring = check(scenario)
    assert wiring.dropped == {}  # CPlant.fmu has paper_eq50: kept
    assert [v.name for v, _ in wiring.settings["plant"]] == ["paper_eq50"]
    assert {n: s.fmu.name for n, s in scenario.components.items()} == {
        "reference": "Reference.fmu", "controller": "Controller.fmu",
        "actuator": "Actuator.fmu", "plant": "CPlant.fmu"}


def test_docs_point_at_nothing_outside_the_project():
    for path in [*ROOT.glob("docs/*.md"), *ROOT.glob("scenarios/*.toml"), README]:
        assert "shared/design.md" not in path.read_text(encoding="utf-8"), path.name
    interop = (ROOT / "docs" / "interop.md").read_text(encoding="utf-8")
    assert "README section (to link or copy)" not in interop


def test_readme_commands_use_the_venv():
    text = README.read_text(encoding="utf-8")
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            command = line.split("&&")[-1].strip()
            assert not re.match(r"(python3?|ftcosim|pip) ", command) or \
                command.startswith("python3 -m venv"), line
