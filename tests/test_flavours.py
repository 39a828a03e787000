"""``fmus = "python"`` / ``--fmus python``: a scenario runs on the pythonfmu twins."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from ftcosim.cli import main
from ftcosim.master import ScenarioError, load_scenario


def scenario(tmp_path: Path, extra: str = "") -> Path:
    for folder in (tmp_path / "fmus", tmp_path / "fmus" / "python"):
        folder.mkdir(parents=True, exist_ok=True)
    for name in ("A", "B"):
        (tmp_path / "fmus" / f"{name}.fmu").write_bytes(b"")
    (tmp_path / "fmus" / "python" / "A.fmu").write_bytes(b"")
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.1
        {extra}
        [components.a]
        fmu = "fmus/A.fmu"
        [components.b]
        fmu = "fmus/B.fmu"
    """))
    return path


def test_native_is_the_default(tmp_path: Path) -> None:
    sc = load_scenario(scenario(tmp_path))
    assert sc.experiment.fmus == "native"
    assert sc.components["a"].fmu == (tmp_path / "fmus" / "A.fmu").resolve()


def test_python_flavour_looks_one_folder_down_and_names_missing_twins(tmp_path: Path) -> None:
    path = scenario(tmp_path)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, fmus="python")
    assert info.value.problems == [
        f"s.toml: [components.b]: fmus = 'python': no python twin of B.fmu at "
        f"{(tmp_path / 'fmus' / 'python' / 'B.fmu').resolve()} (build it with: python "
        "build_fmus.py --flavour python)"]
    (tmp_path / "fmus" / "python" / "B.fmu").write_bytes(b"")
    sc = load_scenario(path, fmus="python")
    assert sc.components["a"].fmu == (tmp_path / "fmus" / "python" / "A.fmu").resolve()
    assert sc.components["b"].fmu == (tmp_path / "fmus" / "python" / "B.fmu").resolve()
    assert sc.resolved["experiment"]["fmus"] == "python"  # recorded with the run


def test_scenario_key_and_unknown_flavour(tmp_path: Path) -> None:
    (tmp_path / "fmus" / "python").mkdir(parents=True)
    (tmp_path / "fmus" / "python" / "B.fmu").write_bytes(b"")
    path = scenario(tmp_path, 'fmus = "python"')
    assert load_scenario(path).components["b"].fmu.parent.name == "python"
    assert load_scenario(path, fmus="native").components["b"].fmu.parent.name == "fmus"
    bad = scenario(tmp_path / "bad", 'fmus = "julia"')
    with pytest.raises(ScenarioError, match="fmus = 'julia' unknown; allowed: native, python"):
        load_scenario(bad)


def test_cli_reports_a_missing_twin_as_bad_input(tmp_path: Path, capsys) -> None:
    assert main(["check", str(scenario(tmp_path)), "--fmus", "python"]) == 2
    err = capsys.readouterr().err
    assert "no python twin of B.fmu" in err and "Traceback" not in err
