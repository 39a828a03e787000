"""Scenario layer: the paper reproduction on a short horizon covering the first fault.

One ``ftcosim reproduce --stop 6`` run (the five Table 2 cases as co-simulations of the
FMUs in fmus/, rebuilt when stale) serves every test here.
"""
from __future__ import annotations

import numpy as np
import pytest

from ftcosim.cli import main
from ftcosim.master.recorder import read_csv
from ftcosim.paper import monolithic
from ftcosim.paper.analysis import CASES
from ftcosim.paper.references import SCENARIOS, STOP, compare
from ftcosim.paper.reproduce import case_data, reproduce

FIGURES = ("fig03_mb_q1_e11.png", "fig04_mb_q2_e12.png", "fig05_mb_tau_v1.png",
           "fig06_mb_tau_v2.png", "fig08_nn_q1_e11.png", "fig09_nn_q2_e12.png",
           "fig10_nn_tau_v1.png", "fig11_nn_tau_v2.png", "fig12_nn_norm_W.png",
           "fig13_nn_norm_Wtau.png", "fig14_compare_e11.png", "fig15_compare_e12.png")


@pytest.fixture(scope="module")
def repro(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("reproduce")
    metrics = reproduce(out, jobs=2, stop=STOP, log=lambda _msg: None)
    return out, metrics


def test_reproduce_writes_every_report(repro) -> None:
    out, metrics = repro
    assert sorted(metrics) == sorted(mode for _s, mode, _l in CASES)
    for name in ("table2.md", "table2.csv", "constraints.md", "feasibility.md", *FIGURES):
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    table = (out / "table2.md").read_text()
    for _stem, _mode, label in CASES:
        assert f"| {label} |" in table
    csv_lines = (out / "table2.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(CASES)
    assert csv_lines[0].startswith('"case","mode","e11_max_fault"')
    assert "VIOLATED" not in (out / "constraints.md").read_text()


def test_output_constraint_holds_for_ffdsc(repro) -> None:
    out, metrics = repro
    assert max(metrics["ffdsc"].barrier_ratio) < 1.0
    data = case_data(out / "runs" / "paper_ffdsc.csv")
    assert np.all(np.abs(data["e11"]) < data["b11"])
    assert np.all(np.abs(data["e12"]) < data["b12"])


@pytest.mark.parametrize("mode", ["ffdsc", "pd"])
def test_cosimulation_matches_monolithic_reference(repro, mode: str) -> None:
    """h = 1 ms Gauss-Seidel co-simulation against the one-ODE solve_ivp run, t in [0, 6]."""
    out, _metrics = repro
    cs = case_data(out / "runs" / f"paper_{mode}.csv")
    ref = monolithic.simulate(mode, t_end=STOP, paper_eq50=True, t_eval=cs["t"],
                              rtol=1e-9, atol=1e-11)
    dq = np.max(np.abs(np.column_stack([cs["q1"], cs["q2"]]) - ref["q"]))
    assert dq <= 1e-3  # the goal of issue 4 at h = 1 ms
    # Table 2's quantity on the first fault window, normalised by its size.
    for i, key in enumerate(("e11", "e12")):
        window = (cs["t"] >= 5.0) & (cs["t"] <= STOP)
        ours = np.max(np.abs(cs[key][window]))
        theirs = np.max(np.abs(ref["e1"][window, i]))
        assert abs(ours - theirs) <= 0.02 * theirs, key


@pytest.mark.parametrize("stem", [s for s in SCENARIOS if s != "fault_free"])
def test_case_matches_stored_reference(repro, stem: str) -> None:
    out, _metrics = repro
    data = read_csv(out / "runs" / f"{stem}.csv")
    assert compare(stem, data) == []


def test_fault_free_matches_stored_reference() -> None:
    from ftcosim.master.runner import run
    from ftcosim.paper.reproduce import SCENARIOS_DIR

    result = run(SCENARIOS_DIR / "fault_free.toml", stop=STOP)
    assert compare("fault_free", result.data) == []
    assert np.all(result.data["actuator.fault_active"] == 0)


def test_reproduce_cli_rejects_unknown_plant_model(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--plant-model", "exact"])
    assert exc.value.code == 2
    assert "invalid choice: 'exact'" in capsys.readouterr().err
