"""The crash and hang keys of the schema (ftcosim.master.guardspec) at their edges:
defaults, good values kept as floats, each bad value refused with its line. Written for the
mutants of guardspec.py (issue 26); schema only, no FMU is loaded."""
from __future__ import annotations

from pathlib import Path

import pytest

from ftcosim.master import ScenarioError, load_scenario


def _load(tmp_path: Path, experiment: str = "", component: str = ""):
    path = tmp_path / "guard.toml"
    path.write_text(f'[experiment]\nstop = 1.0\nstep = 0.1\n{experiment}\n'
                    f'[components.a]\nfmu = "A.fmu"\n{component}\n', encoding="utf-8")
    return load_scenario(path)


def test_defaults(tmp_path: Path) -> None:
    sc = _load(tmp_path)
    assert (sc.experiment.call_timeout, sc.experiment.run_timeout) == (None, None)
    assert (sc.components["a"].process, sc.components["a"].call_timeout) == ("same", None)


def test_good_values_are_kept_as_floats(tmp_path: Path) -> None:
    sc = _load(tmp_path, "call_timeout = 2\nrun_timeout = 0.5",
               'process = "separate"\ncall_timeout = 1e-3')
    assert (sc.experiment.call_timeout, sc.experiment.run_timeout) == (2.0, 0.5)
    assert type(sc.experiment.call_timeout) is float
    assert (sc.components["a"].process, sc.components["a"].call_timeout) == ("separate", 1e-3)


@pytest.mark.parametrize(("value", "shown"), [("0", "0"), ("-1.5", "-1.5"), ("inf", "inf"),
                                              ("nan", "nan"), ("false", "False")])
def test_a_bad_timeout_is_refused(tmp_path: Path, value: str, shown: str) -> None:
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, f"call_timeout = {value}\nrun_timeout = {value}",
              f"call_timeout = {value}")
    assert [line.removeprefix("guard.toml: ") for line in info.value.problems] == [
        f"[experiment] call_timeout = {shown} must be a number of seconds > 0",
        f"[experiment] run_timeout = {shown} must be a number of seconds > 0",
        f"[components.a] call_timeout = {shown} must be a number of seconds > 0"]
