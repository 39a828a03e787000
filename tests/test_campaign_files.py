"""Campaign files without FMUs: expansion, seeded draws, ids, schema errors, metrics, table.

Also checks the shipped campaigns/*.toml against the components' interface tables, so a
renamed parameter breaks a test rather than a 200-run campaign an hour in.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ftcosim.campaign.campaign import CampaignError, load_campaign, read_results
from ftcosim.campaign.metrics import MetricSpec, compute_metrics, metric_columns
from ftcosim.campaign.table import Table, repair_tail

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, body: str, name: str = "c.toml") -> Path:
    (tmp_path / "base.toml").write_text("[components.plant]\nfmu = \"Plant.fmu\"\n")
    path = tmp_path / name
    path.write_text('scenario = "base.toml"\n' + textwrap.dedent(body))
    return path


def test_grid_is_a_product_in_declaration_order_with_tied_targets(tmp_path: Path) -> None:
    c = load_campaign(write(tmp_path, """
        [set]
        "plant.g" = 9.81
        [[axes]]
        name = "mode"
        target = "controller.mode"
        values = ["ffdsc", "pd"]
        [[axes]]
        name = "D"
        targets = ["actuator.fault[1].D[1]", "actuator.fault[1].D[2]"]
        range = { start = 0.0, stop = 0.8, step = 0.1 }
    """))
    assert len(c.runs) == 18
    assert c.grid[1].values == (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
    assert [r.values["mode"] for r in c.runs[:2]] == ["ffdsc", "ffdsc"]
    r = c.runs[12]
    assert r.values == {"mode": "pd", "D": 0.3}
    assert r.sets == {"plant.g": 9.81, "controller.mode": "pd", "actuator.fault[1].D[1]": 0.3,
                      "actuator.fault[1].D[2]": 0.3}
    assert r.id.startswith("0012-")
    assert len({x.id for x in c.runs}) == 18


def test_range_with_num_includes_both_ends(tmp_path: Path) -> None:
    c = load_campaign(write(tmp_path, """
        [[axes]]
        target = "plant.m2"
        range = { start = 0.5, stop = 1.0, num = 3 }
    """))
    assert [r.values["plant.m2"] for r in c.runs] == [0.5, 0.75, 1.0]


RANDOM = """
    seed = {seed}
    samples = 5
    [[axes]]
    name = "mode"
    target = "controller.mode"
    values = ["ffdsc", "pd"]
    [[random]]
    name = "start"
    target = "actuator.fault[1].start"
    dist = "uniform"
    low = 2.0
    high = 6.0
    [[random]]
    name = "length"
    target = "actuator.fault[1].stop"
    plus = "start"
    dist = "uniform"
    low = 1.0
    high = 4.0
    [[random]]
    name = "kind"
    target = "actuator.fault[1].kind"
    dist = "choice"
    values = ["abrupt", "incipient"]
"""


def test_random_draws_are_seeded_shared_across_the_grid_and_plus_adds(tmp_path: Path) -> None:
    a = load_campaign(write(tmp_path, RANDOM.format(seed=7)))
    b = load_campaign(write(tmp_path, RANDOM.format(seed=7), "again.toml"))
    other = load_campaign(write(tmp_path, RANDOM.format(seed=8), "other.toml"))
    assert [r.id for r in a.runs] == [r.id for r in b.runs]
    assert [r.sets for r in a.runs] != [r.sets for r in other.runs]
    assert len(a.runs) == 10
    # Common random numbers: both modes see the same five draws.
    first, second = a.runs[:5], a.runs[5:]
    assert [r.values["start"] for r in first] == [r.values["start"] for r in second]
    rng = np.random.default_rng(7)
    assert [r.values["start"] for r in first] == list(rng.uniform(2.0, 6.0, 5))
    for r in a.runs:
        s = r.sets
        assert 2.0 <= s["actuator.fault[1].start"] < 6.0
        assert s["actuator.fault[1].stop"] == r.values["start"] + r.values["length"]
        assert s["actuator.fault[1].kind"] in ("abrupt", "incipient")


def test_a_variable_added_last_leaves_earlier_draws_alone(tmp_path: Path) -> None:
    a = load_campaign(write(tmp_path, RANDOM.format(seed=3)))
    extra = RANDOM.format(seed=3) + textwrap.dedent("""
        [[random]]
        name = "m1"
        target = "plant.m1"
        dist = "normal"
        mean = 2.0
        std = 0.2
        clip = [1.8, 2.2]
    """)
    b = load_campaign(write(tmp_path, extra, "b.toml"))
    assert [r.values["start"] for r in a.runs] == [r.values["start"] for r in b.runs]
    assert all(1.8 <= r.values["m1"] <= 2.2 for r in b.runs)


def test_every_schema_problem_is_reported_at_once(tmp_path: Path) -> None:
    path = write(tmp_path, """
        colour = "red"
        samples = 3
        [[axes]]
        target = "m1"
        values = [1]
        [[axes]]
        target = "plant.m2"
        values = [1]
        range = { start = 0, stop = 1, num = 2 }
        [[random]]
        target = "plant.m1"
        dist = "gamma"
        [[random]]
        target = "plant.g"
        dist = "uniform"
        low = 1.0
        [metrics]
        keep = ["e1_rms", "happiness"]
    """)
    with pytest.raises(CampaignError) as info:
        load_campaign(path)
    text = "\n".join(info.value.problems)
    for needle in ("unknown key 'colour'", "[[axes]] #1: 'target' must be", "[[axes]] #2: give "
                   "exactly one of", "dist = 'gamma' unknown", "takes low, high; missing high",
                   "random variables need a seed", "happiness"):
        assert needle in text, text
    assert all(p.startswith("c.toml: ") for p in info.value.problems)


def test_dates_and_tables_are_no_values_to_set(tmp_path: Path) -> None:
    """TOML dates, times and inline tables reached the run ids' JSON as a TypeError
    traceback (found by tests/test_fuzz_inputs.py); they are refused by name."""
    with pytest.raises(CampaignError) as info:
        load_campaign(write(tmp_path, """
            seed = 1
            samples = 2
            [set]
            "plant.g" = 1979-05-27
            [[axes]]
            target = "plant.m2"
            values = [1.0, 07:32:00]
            [[random]]
            target = "plant.m1"
            dist = "choice"
            values = [1.0, { a = 1 }]
            [report]
            metric = 1979-05-27
        """))
    problems = info.value.problems
    assert problems == [
        "c.toml: [set] 'plant.g': datetime.date(1979, 5, 27) is not a value a variable can "
        "take (a number, boolean or string, or an array of them)",
        "c.toml: [[axes]] #1 values: datetime.time(7, 32) is not a value a variable can take "
        "(a number, boolean or string, or an array of them)",
        "c.toml: [[random]] #1 values: {'a': 1} is not a value a variable can take (a number, "
        "boolean or string, or an array of them)",
        "c.toml: [report] metric = datetime.date(1979, 5, 27) must be one of e1_fault_max, "
        "e1_max_settled, e1_rms, margin_min, sat_time, energy"], problems
    c = load_campaign(write(tmp_path, """
        [set]
        "plant.g" = [9.81, 9.81]
        [[axes]]
        target = "plant.m2"
        values = [1.0, true, "x"]
    """, "ok.toml"))  # arrays and the three scalar kinds pass (the FMU check judges them)
    assert len(c.runs) == 3


def test_plus_must_name_another_variable(tmp_path: Path) -> None:
    with pytest.raises(CampaignError, match="plus = 'nope' must name another axis"):
        load_campaign(write(tmp_path, """
            [[axes]]
            target = "plant.m2"
            plus = "nope"
            values = [1.0]
        """))


def _data(t: np.ndarray, **cols: np.ndarray) -> np.ndarray:
    names = ["time", *cols]
    out = np.zeros(t.size, dtype=[(n, "f8") for n in names])
    out["time"] = t
    for k, v in cols.items():
        out[k] = v
    return out


def test_metrics_on_signals_with_known_answers() -> None:
    t = np.linspace(0.0, 2.0, 2001)  # h = 1 ms
    e1 = np.where((t >= 0.5) & (t < 1.5), 0.1, 0.01)
    e2 = -0.5 * np.sin(np.pi * t)
    tau1 = np.full(t.size, 12.5)  # >= 0.95 * 13 = 12.35: saturated all the time
    tau2 = np.where(t < 1.0, 9.6, 1.0)  # >= 9.5 until t = 1
    active = ((t >= 0.5) & (t < 1.0)).astype(float)
    data = _data(t, **{"c.e1[1]": e1, "c.e1[2]": e2, "c.b1[1]": np.full(t.size, 0.2),
                       "c.b1[2]": np.full(t.size, 0.4), "a.tau_sd[1]": tau1,
                       "a.tau_sd[2]": tau2, "a.fault_active": active})
    spec = MetricSpec(error="c.e1[{i}]", barrier="c.b1[{i}]", torque="a.tau_sd[{i}]",
                      fault_active="a.fault_active", settle_time=1.0)
    m = compute_metrics(data, spec, limits=(13.0, 10.0))
    assert list(m) == metric_columns(spec)
    assert m["e1_fault_max[1]"] == 0.1
    assert m["e1_fault_max[2]"] == pytest.approx(0.5)  # |e2| peaks at t = 0.5, inside
    assert m["e1_max_settled[1]"] == 0.1 and m["e1_max_settled[2]"] == pytest.approx(0.5)
    assert m["margin_min[2]"] == pytest.approx(-0.1)  # 0.4 - 0.5 < 0: violated
    assert m["margin_min"] == m["margin_min[2]"]
    assert m["sat_time[1]"] == pytest.approx(2.0)
    assert m["sat_time[2]"] == pytest.approx(1.0)
    assert m["energy[1]"] == pytest.approx(12.5**2 * 2.0)
    assert m["energy"] == pytest.approx(m["energy[1]"] + m["energy[2]"])
    assert m["e1_rms[2]"] == pytest.approx(0.5 / math.sqrt(2), rel=1e-3)
    # Without fault_active, the configured windows decide.
    spec2 = MetricSpec(error="c.e1[{i}]", barrier="c.b1[{i}]", torque="a.tau_sd[{i}]",
                       fault_active="", windows=((1.6, 2.0),))
    assert compute_metrics(data, spec2, (13.0, 10.0))["e1_fault_max[1]"] == 0.01


def test_table_drops_a_half_written_last_line_and_keeps_the_last_row_per_id(
        tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    table = Table(path, ["id", "index", "status", "x"])
    assert table.open() == {}
    table.append({"id": "a", "index": 0, "status": "failed", "x": math.nan})
    table.append({"id": "a", "index": 0, "status": "ok", "x": 0.1})
    table.close()
    with open(path, "a") as fh:
        fh.write("b,1,o")  # killed inside a write
    repair_tail(path)
    cols, rows = read_results(tmp_path)
    assert cols == ["id", "index", "status", "x"]
    assert rows == [{"id": "a", "index": "0", "status": "ok", "x": "0.1"}]
    with pytest.raises(CampaignError, match="columns differ"):
        Table(path, ["id", "other"]).open()


def _interface_names() -> dict[str, set[str]]:
    from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR, load_interface

    out = {}
    for name, comp in COMPONENTS.items():
        if (COMPONENTS_DIR / comp.folder / f"{comp.interface_module}.py").is_file():
            itf = load_interface(name)
            out[name] = {v["name"] for v in itf.VARIABLES}
    return out


@pytest.mark.parametrize(("file", "runs"), [("fault_severity.toml", 225),
                                            ("monte_carlo.toml", 200), ("smoke.toml", 8)])
def test_shipped_campaigns_expand_and_name_real_parameters(file: str, runs: int) -> None:
    c = load_campaign(ROOT / "campaigns" / file)
    assert len(c.runs) == runs
    base = tomllib.loads(c.scenario.read_text())
    fmu_of = {k: Path(v["fmu"]).stem for k, v in base["components"].items()}
    names = _interface_names()
    for target in {t for r in c.runs for t in r.sets}:
        comp, _, var = target.partition(".")
        fmu = fmu_of[comp]
        if fmu not in names:
            pytest.skip(f"{fmu} interface table missing")
        assert var in names[fmu], f"{file}: {target} is no variable of {fmu}"


def test_monte_carlo_windows_never_overlap_and_close_before_the_end() -> None:
    c = load_campaign(ROOT / "campaigns" / "monte_carlo.toml")
    for r in c.runs:
        s = r.sets
        assert s["actuator.fault[1].start"] < s["actuator.fault[1].stop"] \
            < s["actuator.fault[2].start"] < s["actuator.fault[2].stop"] < 20.0


def _die_on_three(x: int) -> dict:
    import os
    import signal

    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)  # a segfaulting FMU, as the pool sees it
    return {"x": x}


def test_pool_reruns_the_victims_of_a_dead_worker_and_records_only_the_culprit() -> None:
    from ftcosim.campaign.executors import ProcessPoolExecutorBackend

    pool = ProcessPoolExecutorBackend(2, recycle=2)  # pools of 4 runs: also tests recycling
    with pool:
        rows = dict(pool.run(_die_on_three, range(6), lambda t, msg: {"x": t, "error": msg}))
    assert sorted(rows) == [0, 1, 2, 3, 4, 5]
    assert rows[3]["error"].startswith("worker process died while running this run")
    assert all("error" not in rows[k] for k in (0, 1, 2, 4, 5))


def test_sets_reach_event_values_and_times(tmp_path: Path) -> None:
    from ftcosim.master.errors import ScenarioError
    from ftcosim.master.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent("""
        [components.plant]
        fmu = "Plant.fmu"
        [[events]]
        target = "plant.tau[1]"
        action = "bias"
        value = 1.0
        start = 1.0
        [[events]]
        target = "plant.tau[2]"
        action = "override"
        value = 0.0
        start = 2.0
        stop = 3.0
    """))
    s = load_scenario(path, sets={"events[2].value": 4.5, "events[2].stop": 2.5,
                                  "events[1].start": 0.5, "plant.m1": 2.2})
    assert (s.events[1].value, s.events[1].start, s.events[1].stop) == (4.5, 2.0, 2.5)
    assert s.events[0].start == 0.5 and s.components["plant"].parameters == {"m1": 2.2}
    with pytest.raises(ScenarioError, match=r"--set events\[3\]\.value: no event 3 \(the "
                       r"scenario has 2 events\)"):
        load_scenario(path, sets={"events[3].value": 1.0})


def test_ftcosim_cli_has_both_subcommands_with_examples(tmp_path: Path, capsys) -> None:
    from ftcosim.cli import main as cli_main

    for command in ("campaign", "campaign-report"):
        with pytest.raises(SystemExit) as info:
            cli_main([command, "--help"])
        assert info.value.code == 0
        assert "ftcosim campaign-report out/fault_severity" in capsys.readouterr().out
    assert cli_main(["campaign", str(tmp_path / "missing.toml")]) == 2
    assert capsys.readouterr().err.strip() == \
        f"ftcosim: error: {tmp_path / 'missing.toml'}: campaign file not found"
    assert cli_main(["campaign-report", str(tmp_path)]) == 2


@pytest.mark.parametrize(("params", "expected"), [
    ({}, [13.0, 10.0]), ({"u_M[2]": 8.0}, [13.0, 8.0]), ({"u_M": [11.0, 9.0]}, [11.0, 9.0]),
    ({"u_M": 12.0}, [12.0, 12.0])])
def test_saturation_limit_follows_the_runs_parameters(params: dict, expected: list) -> None:
    from ftcosim.campaign.metrics import RunTask, _limits

    task = RunTask("0000-x", 0, "s.toml", {}, MetricSpec(), limits=(13.0, 10.0))
    meta = {"scenario": {"components": {"actuator": {"parameters": params}}}}
    assert _limits(task, meta) == expected


def test_unreachable_scheduler_is_bad_input() -> None:
    pytest.importorskip("distributed")
    from ftcosim.campaign.executors import DaskExecutor, ExecutorError

    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler at "
                                            "tcp://127.0.0.1:9"):
        DaskExecutor("tcp://127.0.0.1:9", timeout=1.0)
    assert issubclass(ExecutorError, ValueError)  # ftcosim exits 2 on it


def test_a_target_has_one_owner(tmp_path: Path) -> None:
    with pytest.raises(CampaignError) as info:
        load_campaign(write(tmp_path, """
            [set]
            "plant.m1" = 2.0
            [[axes]]
            name = "a"
            targets = ["plant.m1", "plant.m2"]
            values = [1.0]
            [[axes]]
            name = "b"
            target = "plant.m2"
            values = [1.0]
        """))
    assert info.value.problems == [
        "c.toml: plant.m1 is set by both [set] and variable 'a'",
        "c.toml: plant.m2 is set by both variable 'a' and variable 'b'"]


def test_report_of_a_random_campaign_scatters_and_lists_failures(tmp_path: Path) -> None:
    """A hand-written results folder: random variables (scatter maps), no mode axis."""
    import json

    from ftcosim.campaign.report import write_report
    from ftcosim.campaign.table import Table

    spec = MetricSpec(keep=("e1_fault_max", "margin_min"))
    manifest = {"campaign": "mc.toml", "description": "d", "scenario": str(tmp_path / "s.toml"),
                "experiment": {"stop": 2.0}, "seed": 1, "runs": 6,
                "variables": [{"name": "m1", "kind": "random", "targets": ["plant.m1"]},
                              {"name": "D", "kind": "random", "targets": ["actuator.D"]}],
                "metrics": {"keep": list(spec.keep), "saturation": 0.95, "settle_time": 1.0},
                "report": {}}
    (tmp_path / "campaign.json").write_text(json.dumps(manifest))
    plan, columns = [], ["id", "index", "m1", "D", "status", "error", "t_end",
                         *metric_columns(spec)]
    table = Table(tmp_path / "results.csv", columns)
    table.open()
    for k in range(6):
        rid = f"000{k}-abc"
        plan.append({"index": k, "id": rid, "values": {"m1": 2 + k / 10, "D": k / 10},
                     "sets": {"plant.m1": 2 + k / 10, "actuator.D": k / 10}})
        failed = k == 5
        margin = 0.1 - k / 20
        table.append({"id": rid, "index": k, "m1": 2 + k / 10, "D": k / 10,
                      "status": "failed" if failed else "violated" if margin < 0 else "ok",
                      "error": "component 'plant' failed | boom" if failed else "",
                      "t_end": 0.7 if failed else 2.0,
                      **{c: math.nan if failed else (k / 100 if "e1" in c else margin)
                         for c in metric_columns(spec)}})
    table.close()
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    written = {p.name for p in write_report(tmp_path, metric="margin_min", worst=2)}
    assert written == {"distributions.png", "heatmap.png", "violations.png", "report.md"}
    report = (tmp_path / "report.md").read_text()
    assert "| all | 6 | 3 | 2 | 1 |" in report
    assert "## Worst 2 runs by margin_min" in report  # ascending: the most violated first
    first = next(line for line in report.splitlines() if line.startswith("| 1 |"))
    assert "0004-abc" in first and "--stop 2.0" in first and "plant.m1=2.4" in first
    assert "| 0005-abc | 0.7 | component 'plant' failed \\| boom |" in report
    with pytest.raises(CampaignError, match="--x nope: no such axis"):
        write_report(tmp_path, x="nope")
