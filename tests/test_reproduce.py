"""Scenario layer: the paper reproduction on a short horizon covering the first fault.

One ``reproduce(stop=6)`` run (the five Table 2 cases as co-simulations in two spawned
processes) serves most tests here. It runs hermetically: on a copy of scenarios/ beside
this session's native FMUs in a temporary folder (the stored references hold for the
compiled models), never on the repository's fmus/, which it would rebuild when stale.
"""
from __future__ import annotations

import csv

import numpy as np
import pytest
from fixtures.figures import capture_figures, plotted, saturated_pixels, shows
from fixtures.hermetic import InlinePool, paper_tree, patched

from ftcosim.cli import main
from ftcosim.master.results import read_csv
from ftcosim.paper import monolithic
from ftcosim.paper import reproduce as reproduce_module
from ftcosim.paper.analysis import CASES
from ftcosim.paper.casedata import case_data
from ftcosim.paper.figures import paper_figures
from ftcosim.paper.references import SCENARIOS, STOP, compare
from ftcosim.paper.reproduce import reproduce

FIGURES = ("fig03_mb_q1_e11.png", "fig04_mb_q2_e12.png", "fig05_mb_tau_v1.png",
           "fig06_mb_tau_v2.png", "fig08_nn_q1_e11.png", "fig09_nn_q2_e12.png",
           "fig10_nn_tau_v1.png", "fig11_nn_tau_v2.png", "fig12_nn_norm_W.png",
           "fig13_nn_norm_Wtau.png", "fig14_compare_e11.png", "fig15_compare_e12.png")


@pytest.fixture(scope="module")
def tree(native_fmus, tmp_path_factory: pytest.TempPathFactory):
    """A temporary scenarios/ + fmus/ tree on this session's native FMUs."""
    return paper_tree(tmp_path_factory.mktemp("paper_tree"), native_fmus)


@pytest.fixture(scope="module")
def repro(tree, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("reproduce")
    built: list[str] = []
    with patched(tree, out / "worker_tmp"):
        metrics = reproduce(out, jobs=2, stop=STOP, log=built.append)
    # The FMUs of the tree are up to date: nothing was rebuilt, in the tree or elsewhere.
    assert not [m for m in built if m.startswith("built ")], built
    assert (out / "runs" / "paper_ffdsc.csv").is_file()
    return out, metrics


def test_reproduce_writes_every_report(repro) -> None:
    out, metrics = repro
    assert sorted(metrics) == sorted(mode for _s, mode, _l in CASES)
    for name in ("table2.md", "table2.csv", "constraints.md", "feasibility.md", *FIGURES):
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    # Drawn in the workers: check each PNG shows curves (coloured ink, not only axes).
    for name in FIGURES:
        assert saturated_pixels(out / name) > 300, name
    table = (out / "table2.md").read_text()
    for _stem, _mode, label in CASES:
        assert f"| {label} |" in table
    csv_lines = (out / "table2.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(CASES)
    assert csv_lines[0].startswith('"case","mode","e11_max_fault"')
    assert "VIOLATED" not in (out / "constraints.md").read_text()
    # The reports carry the numbers of the runs: Table 2's max |e1| over the fault windows
    # recomputed here from each run's CSV, and the constraint ratios as the metrics say.
    with open(out / "table2.csv", newline="") as fh:
        rows = {r["mode"]: r for r in csv.DictReader(fh)}
    constraints = (out / "constraints.md").read_text()
    for _stem, mode, label in CASES:
        data = case_data(out / "runs" / f"paper_{mode}.csv")
        m = metrics[mode]
        for i, key in enumerate(("e11", "e12")):
            t, e = data["t"], np.abs(data[key])
            inside = ((t >= 5.0) & (t <= 10.0)) | ((t >= 13.0) & (t <= 18.0))
            assert m.fault_max[i] == np.max(e[inside]), (mode, key)
            assert float(rows[mode][f"{key}_max_fault"]) == m.fault_max[i]
            assert m.barrier_ratio[i] == np.max(e / np.abs(data[f"b1{i + 1}"]))
        row = f"| {label} | {m.barrier_ratio[0]:.3f} | {m.barrier_ratio[1]:.3f} | holds | " \
              f"{m.saturation_ratio[0]:.3f} | {m.saturation_ratio[1]:.3f} |"
        assert row in constraints.splitlines(), row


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


def test_fault_free_matches_stored_reference(tree) -> None:
    from ftcosim.master.runner import run

    result = run(tree / "fault_free.toml", stop=STOP)
    assert result.meta["fmus"]["plant"]["path"] == str(tree.parent / "fmus" / "Plant.fmu")
    assert compare("fault_free", result.data) == []
    assert np.all(result.data["actuator.fault_active"] == 0)


def test_figures_plot_the_case_data(tmp_path, monkeypatch) -> None:
    """Each axes of each figure shows the signals it names (read back from the figure)."""
    shots = capture_figures(monkeypatch)
    t = np.linspace(0.0, 6.0, 601)
    cases = {}
    for n, (_stem, mode, _label) in enumerate(CASES):
        ramp = (n + 1) * t
        cases[mode] = {"t": t, **{k: np.sin(ramp + i) for i, k in enumerate(
            ("q1", "q2", "yd1", "yd2", "e11", "e12", "tau_sd1", "tau_sd2", "v1", "v2",
             "norm_W", "norm_Wtau"))}, "b11": 2.0 + 0 * t, "b12": 3.0 + 0 * t}
    written = paper_figures(cases, tmp_path)
    assert sorted(p.name for p in written) == sorted(FIGURES)

    # Whatever the layout, every signal a figure is about is one of its lines, exactly.
    wanted = {}
    for prefix, mode in (("fig03", "mb"), ("fig08", "ffdsc")):
        for j, fig in ((1, prefix), (2, f"fig0{int(prefix[-1]) + 1}")):
            wanted[fig, mode] = [f"yd{j}", f"q{j}", f"e1{j}", f"b1{j}"]
    for first, mode in (("fig05", "mb"), ("fig10", "ffdsc")):
        for j in (1, 2):
            wanted[f"fig{int(first[3:]) + j - 1:02d}", mode] = [f"v{j}", f"tau_sd{j}"]
    wanted["fig12", "ffdsc"], wanted["fig13", "ffdsc"] = ["norm_W"], ["norm_Wtau"]
    names = {n[:5]: n for n in FIGURES}
    for (fig, mode), keys in wanted.items():
        for key in keys:
            assert shows(shots[names[fig]], t, cases[mode][key]), (fig, key)
    assert shows(shots[names["fig03"]], t, -cases["mb"]["b11"])  # the barrier's lower edge
    for fig, j in (("fig14", 1), ("fig15", 2)):
        lines = {ln["label"]: ln for ln in plotted(shots[names[fig]])}
        for _s, mode, label in CASES:
            np.testing.assert_array_equal(lines[label]["x"], t)
            np.testing.assert_array_equal(lines[label]["y"], cases[mode][f"e1{j}"])
    for name in FIGURES:
        assert saturated_pixels(tmp_path / name) > 300, name


def test_saturation_ratio_uses_the_scenarios_u_m(tree, tmp_path, monkeypatch) -> None:
    import shutil

    other = tmp_path / "tree" / "scenarios"
    shutil.copytree(tree.parent, other.parent)
    (other / "paper_base.toml").rename(other / "paper_base_0.toml")
    (other / "paper_base.toml").write_text('extends = "paper_base_0.toml"\n'
                                           "[components.actuator.parameters]\n"
                                           "u_M = [20.0, 5.0]\n")
    monkeypatch.setattr(reproduce_module, "ProcessPoolExecutor", InlinePool)
    monkeypatch.setattr(reproduce_module, "paper_figures", lambda *a, **k: [])
    with patched(other, tmp_path / "worker_tmp"):
        metrics = reproduce(tmp_path / "out", stop=0.2, log=lambda _m: None)
    for _stem, mode, _label in CASES:
        data = case_data(tmp_path / "out" / "runs" / f"paper_{mode}.csv")
        want = (np.max(np.abs(data["tau_sd1"])) / 20.0, np.max(np.abs(data["tau_sd2"])) / 5.0)
        assert metrics[mode].saturation_ratio == pytest.approx(want, rel=1e-12), mode


def test_reproduce_cli_rejects_unknown_plant_model(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--plant-model", "exact"])
    assert exc.value.code == 2
    assert "invalid choice: 'exact'" in capsys.readouterr().err
