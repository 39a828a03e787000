"""The Model Exchange keys of the schema (ftcosim.master.mespec) at their edges: defaults
as documented (docs/scenarios.md), each bad value refused with its line, good values
kept. Written for the mutants of mespec.py (issue 26); schema only, no FMU is loaded."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from ftcosim.master import ScenarioError, load_scenario


def _load(tmp_path: Path, experiment: str = "", component: str = ""):
    path = tmp_path / "me.toml"
    path.write_text(f'[experiment]\nstop = 1.0\nstep = 0.1\n{experiment}\n'
                    f'[components.a]\nfmu = "A.fmu"\n{component}\n', encoding="utf-8")
    return load_scenario(path)


def _problems(tmp_path: Path, experiment: str = "", component: str = "") -> list[str]:
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, experiment, component)
    return [line.removeprefix("me.toml: ") for line in info.value.problems]


def test_defaults_are_the_documented_ones(tmp_path: Path) -> None:
    sc = _load(tmp_path)
    me = sc.experiment.model_exchange
    assert (me.interface, me.solver, me.rtol, me.atol) == (None, "cvode-bdf", 1e-6, 1e-8)
    assert me.max_step == math.inf
    assert sc.components["a"].interface is None


def test_good_values_are_kept_as_floats(tmp_path: Path) -> None:
    sc = _load(tmp_path, 'interface = "me"\nme_solver = "Radau"\nme_rtol = 1\n'
               "me_atol = 2e-9\nme_max_step = inf", 'interface = "cs"')
    me = sc.experiment.model_exchange
    assert (me.interface, me.solver, me.rtol, me.atol, me.max_step) == \
        ("me", "Radau", 1.0, 2e-9, math.inf)
    assert type(me.rtol) is float
    assert sc.components["a"].interface == "cs"
    assert _load(tmp_path, "me_max_step = 0.5").experiment.model_exchange.max_step == 0.5


@pytest.mark.parametrize(("value", "shown"), [("0", "0"), ("-1e-6", "-1e-06"), ("nan", "nan"),
                                              ("inf", "inf"), ("true", "True"),
                                              ('"1e-6"', "'1e-6'")])
def test_a_bad_tolerance_is_refused(tmp_path: Path, value: str, shown: str) -> None:
    for key in ("me_rtol", "me_atol"):
        assert _problems(tmp_path, f"{key} = {value}") == \
            [f"[experiment] {key} = {shown} must be a number > 0"]


@pytest.mark.parametrize(("value", "shown"), [("0", "0"), ("-1.0", "-1.0"), ("nan", "nan"),
                                              ("false", "False")])
def test_a_bad_max_step_is_refused(tmp_path: Path, value: str, shown: str) -> None:
    assert _problems(tmp_path, f"me_max_step = {value}") == \
        [f"[experiment] me_max_step = {shown} must be a number > 0"]


def test_unknown_interface_and_solver_are_refused(tmp_path: Path) -> None:
    assert _problems(tmp_path, 'interface = "co"\nme_solver = "euler"', 'interface = 2') == [
        "[experiment] interface = 'co' unknown; allowed: cs, me",
        "[experiment] me_solver = 'euler' unknown; allowed: cvode-bdf, cvode-adams, RK45, "
        "RK23, DOP853, Radau, BDF, LSODA",
        "[components.a] interface = 2 unknown; allowed: cs, me"]
