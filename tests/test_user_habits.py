"""Issue 27, a new user's first hour: FMPy habits, the constraint summary of ``ftcosim run``,
settings that cannot act, and small accuracies of the command line.

Co-simulation scenario layer: short runs (0.3 s or less) of this session's native FMUs.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import ftcosim
from components.actuator import actuator_model as am
from ftcosim.cli import main
from ftcosim.results.constraints import WarningTally, broken_constraints

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"reference": "Reference", "controller": "Controller", "actuator": "Actuator",
         "plant": "Plant"}


@pytest.fixture(scope="module")
def paper(native_fmus, tmp_path_factory) -> Path:
    """scenarios/paper.toml on this session's native FMUs."""
    folder = tmp_path_factory.mktemp("paper")
    lines = [f'extends = "{ROOT / "scenarios" / "paper.toml"}"']
    for comp, name in NAMES.items():
        lines += [f"[components.{comp}]", f'fmu = "{native_fmus.path(name)}"']
    path = folder / "paper.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def err_lines(capsys) -> list[str]:
    return [x for x in capsys.readouterr().err.splitlines() if x.strip()]


# -- FMPy habits ------------------------------------------------------------------------


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"ftcosim {ftcosim.__version__}"


def test_run_one_fmu_with_its_default_experiment(native_fmus, tmp_path, capsys) -> None:
    fmu = native_fmus.path("Plant")
    assert main(["run", str(fmu), "--out", str(tmp_path), "--set", "q0=0.3"]) == 0
    data = ftcosim.read_result(tmp_path / "Plant.csv")
    de = read_model_description(str(fmu)).defaultExperiment  # every output recorded
    assert data["time"][0] == float(de.startTime)
    assert data["time"][-1] == pytest.approx(float(de.stopTime), abs=1e-12)
    assert len(data) == round((float(de.stopTime) - float(de.startTime))
                              / float(de.stepSize)) + 1
    assert data.dtype.names == ("time", "plant.q[1]", "plant.q[2]", "plant.dq[1]",
                                "plant.dq[2]")
    assert data["plant.q[1]"][0] == 0.3 and data["plant.q[2]"][0] == 0.3  # --set reached it
    assert ftcosim.run(fmu, stop=0.01, sets={"plant.q0": 0.5})["plant.q[1]"][0] == 0.5


def test_run_one_fmu_with_an_input_file(native_fmus, tmp_path, capsys) -> None:
    fmu = native_fmus.path("Actuator")
    table = tmp_path / "v.csv"
    table.write_text("time,v[1],v[2]\n0,0,0\n1,20,-5\n", encoding="utf-8")
    assert main(["run", str(fmu), "--out", str(tmp_path), "--stop", "1", "--step", "0.1",
                 "--input", str(table)]) == 0
    data = ftcosim.read_result(tmp_path / "Actuator.csv")
    # the table reached the inputs: tau_sd (direct feedthrough) at t = 0.5 s and 1 s is the
    # actuator model's of the interpolated v
    for k, v in ((5, [10.0, -2.5]), (10, [20.0, -5.0])):
        want = am.tau_sd(np.array(v), am.ActuatorParams())
        np.testing.assert_allclose([data["actuator.tau_sd[1]"][k],
                                    data["actuator.tau_sd[2]"][k]], want, rtol=1e-12)
    table.write_text("time,u\n0,0\n1,1\n", encoding="utf-8")
    assert main(["run", str(fmu), "--out", str(tmp_path), "--input", str(table)]) == 2
    (line,) = err_lines(capsys)
    assert line.startswith("ftcosim: error: Actuator.fmu: --input v.csv: column 'u' is no "
                           "input of Actuator (inputs: v[1], v[2])")


def test_input_file_needs_an_fmu(paper, tmp_path, capsys) -> None:
    table = tmp_path / "v.csv"
    table.write_text("time,v\n0,0\n", encoding="utf-8")
    assert main(["run", str(paper), "--input", str(table), "--out", str(tmp_path)]) == 2
    assert "--input applies to a run of one FMU" in capsys.readouterr().err


def test_info_shows_enumeration_names(native_fmus, capsys) -> None:
    assert main(["info", str(native_fmus.path("Controller")), "--width", "200"]) == 0
    (row,) = [x for x in capsys.readouterr().out.splitlines() if x.split()[:1] == ["mode"]]
    assert row.split()[:5] == ["mode", "parameter", "fixed", "ControlMode", "ffdsc"]


def test_record_interval_in_seconds(paper, tmp_path) -> None:
    child = tmp_path / "iv.toml"
    child.write_text(f'extends = "{paper}"\n[record]\ninterval = 0.02\n', encoding="utf-8")
    res = ftcosim.run(child, stop=0.1)
    np.testing.assert_allclose(res["time"], [0.0, 0.02, 0.04, 0.06, 0.08, 0.1], rtol=0,
                               atol=1e-12)
    assert res.meta["scenario"]["record"]["interval"] == 0.02
    child.write_text(f'extends = "{paper}"\n[record]\ninterval = 0.0025\n', encoding="utf-8")
    with pytest.raises(ftcosim.ScenarioError) as info:
        ftcosim.check_scenario(child)
    assert info.value.problems == ["iv.toml: [record] interval = 0.0025 s is not a whole "
                                   "number of steps (step = 0.001 s); e.g. interval = 0.002"]


def test_experiment_key_typo_is_suggested(paper, tmp_path) -> None:
    child = tmp_path / "typo.toml"
    child.write_text(f'extends = "{paper}"\n[experiment]\nstpo = 3\n', encoding="utf-8")
    with pytest.raises(ftcosim.ScenarioError) as info:
        ftcosim.check_scenario(child)
    assert info.value.problems[0].startswith(
        "typo.toml: unknown key 'stpo' in [experiment]; did you mean 'stop'? allowed: ")


# -- the constraint summary -----------------------------------------------------------------

#: A barrier of 0.1 mrad: broken within the first step, so that a 0.3 s run shows it.
TIGHT = ["--stop", "0.3", "--set", "controller.b_a=0.0", "--set", "controller.b_inf=1e-4"]


def test_run_ends_with_the_broken_constraints(paper, tmp_path, capsys) -> None:
    assert main(["run", str(paper), "--out", str(tmp_path), *TIGHT]) == 0
    lines = err_lines(capsys)
    head = lines.index("ftcosim: warning: constraint summary: 3 entries (--strict makes "
                       "this exit 3)")
    e11, e12, fmu = lines[head + 1:head + 4]
    assert e11.startswith("ftcosim: warning: controller: output constraint |e1[1]| < b1[1] "
                          "broken from t = 0.01 s (0.29 s of 0.3 s); max |e1[1]| = ")
    assert e11.endswith(" rad at t = 0.3 s, 1.22e+04 times b1 = 0.0001 rad")
    assert e12.startswith("ftcosim: warning: controller: output constraint |e1[2]| < b1[2] "
                          "broken from")
    assert fmu.startswith("ftcosim: warning: controller: FMU warning, once at t = 0.001 s: "
                          "Controller at t = 0.001: |e1| = ")
    assert main(["run", str(paper), "--out", str(tmp_path), *TIGHT, "--strict"]) == 3
    strict = tmp_path / "strict.toml"
    strict.write_text(f'extends = "{paper}"\n[experiment]\nstrict = true\n', encoding="utf-8")
    assert main(["run", str(strict), "--out", str(tmp_path), *TIGHT]) == 3
    assert "(--strict: exit 3)" in capsys.readouterr().err


def test_a_run_that_keeps_its_constraints_says_nothing(paper, tmp_path, capsys) -> None:
    assert main(["run", str(paper), "--out", str(tmp_path), "--stop", "0.3", "--strict"]) == 0
    assert "constraint summary" not in capsys.readouterr().err


def test_input_bound_and_nan_count_as_broken() -> None:
    t = np.linspace(0.0, 1.0, 11)
    data = {"time": t, "act.tau_sd[1]": np.where(t >= 0.5, 14.0, 1.0),
            "c.e1[1]": np.where(t >= 0.8, np.nan, 0.0), "c.b1[1]": np.ones(11)}
    lines = broken_constraints(data, {"act.tau_sd[1]": 13.0})
    assert lines == [
        "c: output constraint |e1[1]| < b1[1] broken from t = 0.8 s (0.2 s of 1 s); max "
        "|e1[1]| = 0 at t = 0 s, 0 times b1 = 1",
        "act: input bound |tau_sd[1]| <= u_M = 13 broken from t = 0.5 s (0.5 s); max 14 at "
        "t = 0.5 s"]


def test_repeated_fmu_warnings_are_held_back_and_counted() -> None:
    tally = WarningTally()
    shown: list[str] = []
    out = logging.Handler()
    out.emit = lambda record: shown.append(record.getMessage())  # type: ignore[method-assign]
    root = logging.getLogger()
    root.addHandler(out)
    handlers = tally.attach()
    log = logging.getLogger("ftcosim.fmu.ctl")
    try:
        for t, v in ((0.5, 1.25), (0.75, 2.5), (1.0, 7.0)):
            log.warning("[w] ctl at t = %s: value %s clamped", t, v)
        log.warning("another")
    finally:
        tally.detach(handlers)
        root.removeHandler(out)
    assert shown == ["[w] ctl at t = 0.5: value 1.25 clamped", "another"]
    assert tally.lines() == [
        "ctl: FMU warning, 3 times at t = 0.5 .. 1 s: ctl at t = 0.5: value 1.25 clamped",
        "ctl: FMU warning, once: another"]
    log.warning("after")  # detached: counted no more
    assert len(tally.lines()) == 2


# -- settings that cannot act ---------------------------------------------------------------


def test_a_window_that_is_not_enabled_is_warned(paper) -> None:
    wiring = ftcosim.check_scenario(paper, sets={"actuator.fault[3].start": 0.2,
                                                 "actuator.fault[3].stop": 0.6})
    assert [w for w in wiring.warnings if "cannot act" in w] == [
        "paper.toml: component 'actuator': fault[3].start, fault[3].stop cannot act: "
        "fault[3].enabled is false (the FMU's start value); set "
        "actuator.fault[3].enabled = true to use them"]
    off = ftcosim.check_scenario(paper, sets={"actuator.fault[1].enabled": False,
                                              "actuator.fault[1].D": 0.5})
    assert [w for w in off.warnings if "cannot act" in w] == [
        "paper.toml: component 'actuator': fault[1].D[1], fault[1].D[2] cannot act: "
        "fault[1].enabled is set false; set actuator.fault[1].enabled = true to use them"]
    one = ftcosim.check_scenario(paper, sets={"actuator.fault[3].kind": 2})
    assert [w for w in one.warnings if "cannot act" in w] == [
        "paper.toml: component 'actuator': fault[3].kind cannot act: fault[3].enabled is "
        "false (the FMU's start value); set actuator.fault[3].enabled = true to use it"]
    on = ftcosim.check_scenario(paper, sets={"actuator.fault[3].enabled": True,
                                             "actuator.fault[3].start": 0.2})
    assert not [w for w in on.warnings if "cannot act" in w]


def test_a_parallel_case_names_itself_and_holds_back_repeats(monkeypatch) -> None:
    """reproduce's worker log set-up, in this process: each line names its case, the
    repeats of a warning are counted and said once when the case ends."""
    import io

    from ftcosim.paper import reproduce as rp

    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(rp._WorkerLogFormat("%(levelname)s %(name)s: %(message)s"))
    handler.addFilter(rp._REPEATS)
    log = logging.getLogger("ftcosim")
    log.addHandler(handler)
    monkeypatch.setattr(rp, "_CASE", "paper_pd")
    try:
        for t in (15.438000000000001, 15.5, 16.0):
            logging.getLogger("ftcosim.fmu.controller").warning("[w] at t = %r: clamped", t)
        rp._REPEATS.flush_case()
    finally:
        log.removeHandler(handler)
    assert stream.getvalue().splitlines() == [
        "paper_pd: WARNING ftcosim.fmu.controller: [w] at t = 15.438: clamped",
        "paper_pd: WARNING ftcosim: 2 repeats of the warnings above held back"]


def test_every_command_has_a_description(capsys) -> None:
    from ftcosim.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    missing = sorted(name for name, p in sub.choices.items() if not p.description)
    assert missing == []


def test_table2_notes_write_the_windows_as_the_model_does() -> None:
    from ftcosim.paper.reports import _TABLE2_NOTES

    text = " ".join(_TABLE2_NOTES.split())
    assert "[5, 10), [13, 18) s: the fault acts from t_on up to, not at, t_off" in text
    assert "[5, 10]" not in text and "both ends included" not in text
