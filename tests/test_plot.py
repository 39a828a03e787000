"""``ftcosim plot`` (issue 27): CSV, npy and npz; vector shorthand and bare names; several
files overlaid or their difference; titles from the run's JSON; fault windows shaded; a
grid for many columns. Built-FMU layer: one 1 s run of the paper loop, plotted many ways.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ftcosim.cli import main
from ftcosim.results.plot import fault_windows, load
from tests.fixtures.figures import capture_figures

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"reference": "Reference", "controller": "Controller", "actuator": "Actuator",
         "plant": "Plant"}


@pytest.fixture(scope="module")
def runs(native_fmus, tmp_path_factory) -> Path:
    """Two short runs of the paper loop (F-FDSC and PD), CSV and npz, fault window 1 at
    0.4 .. 0.7 s so that it falls inside them."""
    folder = tmp_path_factory.mktemp("plots")
    lines = [f'extends = "{ROOT / "scenarios" / "paper.toml"}"']
    for comp, name in NAMES.items():
        lines += [f"[components.{comp}]", f'fmu = "{native_fmus.path(name)}"']
    path = folder / "paper.toml"
    path.write_text("\n".join(lines) + "\n")
    window = ["--set", "actuator.fault[1].start=0.4", "--set", "actuator.fault[1].stop=0.7"]
    for mode in ("ffdsc", "pd"):
        assert main(["run", str(path), "--stop", "1", "--out", str(folder / mode),
                     "--format", "csv,npz", "--set", f"controller.mode={mode}", *window]) == 0
    return folder


def test_npz_and_csv_give_the_same_figure(runs, tmp_path, monkeypatch) -> None:
    shots = capture_figures(monkeypatch)
    for suffix in ("csv", "npz"):
        assert main(["plot", str(runs / "ffdsc" / f"paper.{suffix}"), "controller.e1",
                     "--png", str(tmp_path / f"{suffix}.png")]) == 0
    a, b = shots["csv.png"], shots["npz.png"]
    assert [ax["ylabel"] for ax in a] == ["controller.e1[1] [rad]", "controller.e1[2] [rad]"]
    for x, y in zip(a, b, strict=True):
        assert x["ylabel"] == y["ylabel"]
        np.testing.assert_array_equal(x["lines"][0]["y"], y["lines"][0]["y"])


def test_bare_names_and_elements(runs, tmp_path, monkeypatch, capsys) -> None:
    shots = capture_figures(monkeypatch)
    csv = runs / "ffdsc" / "paper.csv"
    assert main(["plot", str(csv), "e1", "q[2]", "--png", str(tmp_path / "p.png")]) == 0
    assert [ax["ylabel"].split()[0] for ax in shots["p.png"]] == [
        "controller.e1[1]", "controller.e1[2]", "plant.q[2]"]
    assert main(["plot", str(csv), "e11", "--png", str(tmp_path / "x.png")]) == 2
    assert "no column 'e11' (did you mean 'e1'" in capsys.readouterr().err


def test_title_from_the_json_and_fault_window_shaded(runs, tmp_path, monkeypatch) -> None:
    shots = capture_figures(monkeypatch)
    assert main(["plot", str(runs / "ffdsc" / "paper.csv"), "plant.q[1]",
                 "--png", str(tmp_path / "t.png")]) == 0
    (ax,) = shots["t.png"]
    assert ax["title"] == ("paper.csv: paper.toml; FMUs reference=Reference.fmu, "
                           "controller=Controller.fmu, actuator=Actuator.fmu, plant=Plant.fmu")
    # recorded every 10 ms: the window [0.4, 0.7) shows as 0.4 .. 0.7
    assert fault_windows(load(runs / "ffdsc" / "paper.csv")) == [(pytest.approx(0.4),
                                                                  pytest.approx(0.7), 1)]


def test_two_files_overlaid_and_their_difference(runs, tmp_path, monkeypatch) -> None:
    shots = capture_figures(monkeypatch)
    a, b = runs / "ffdsc" / "paper.csv", runs / "pd" / "paper.npz"
    assert main(["plot", str(a), str(b), "--vars", "plant.q[1]", "--diff",
                 "--png", str(tmp_path / "d.png")]) == 0
    top, diff = shots["d.png"]
    assert [ln["label"] for ln in top["lines"]] == ["ffdsc/paper.csv", "pd/paper.npz"]
    ya, yb = (ln["y"] for ln in top["lines"])
    assert not np.array_equal(ya, yb)
    np.testing.assert_array_equal(diff["lines"][0]["y"], yb - ya)
    assert diff["ylabel"] == "Δ plant.q[1] [rad]"
    assert main(["plot", str(a), "--diff", "--png", str(tmp_path / "e.png")]) == 2


def test_every_column_is_a_grid_not_a_strip(runs, tmp_path) -> None:
    import matplotlib.image

    assert main(["plot", str(runs / "ffdsc" / "paper.csv"), "--png",
                 str(tmp_path / "all.png")]) == 0
    h, w = matplotlib.image.imread(str(tmp_path / "all.png")).shape[:2]
    assert len(load(runs / "ffdsc" / "paper.csv").names) == 34
    assert (w, h) == (2400, 1728)  # 4 columns of 9 panels (was 960 x 4224, one column)


def test_campaign_distributions_show_typical_runs_beside_lost_arms(tmp_path, monkeypatch) -> None:
    """A hand-written campaign folder: six runs near 0.01 rad, two lost arms at 1200 and
    2000 rad. The distributions go on a log scale (symlog for the signed margin), every
    run is a dot, the broken ones red; report.md gives units and lists the broken runs."""
    import json

    import matplotlib.figure

    from ftcosim.campaign.metrics import MetricSpec, metric_columns
    from ftcosim.campaign.report import write_report
    from ftcosim.campaign.table import Table

    scales: dict[str, list[str]] = {}
    original = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        scales[Path(fname).name] = [ax.get_yscale() for ax in self.axes]
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    spec = MetricSpec(keep=("e1_fault_max", "margin_min", "sat_time"))
    manifest = {"campaign": "c.toml", "description": "d", "experiment": {}, "seed": None,
                "scenario": str(ROOT / "scenarios" / "paper.toml"), "runs": 8,
                "variables": [{"name": "m2", "kind": "grid", "targets": ["plant.m2"]}],
                "metrics": {"keep": list(spec.keep), "saturation": 0.95, "settle_time": 1.0},
                "report": {}}
    (tmp_path / "campaign.json").write_text(json.dumps(manifest))
    table = Table(tmp_path / "results.csv", ["id", "index", "m2", "status", "error", "t_end",
                                             *metric_columns(spec)])
    table.open()
    plan = []
    e1 = [0.010, 0.011, 0.012, 0.013, 0.014, 0.015, 1200.0, 2000.0]
    for k, e in enumerate(e1):
        rid = f"000{k}-x"
        plan.append({"index": k, "id": rid, "values": {"m2": 0.8 + k / 100},
                     "sets": {"plant.m2": 0.8 + k / 100}})
        values = {"e1_fault_max": e, "margin_min": 0.2 - e, "sat_time": 0.5 + k / 10}
        table.append({"id": rid, "index": k, "m2": 0.8 + k / 100,
                      "status": "violated" if e > 1 else "ok", "error": "", "t_end": 20.0,
                      **{c: values[c.split("[")[0]] for c in metric_columns(spec)}})
    table.close()
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    write_report(tmp_path)
    assert scales["distributions.png"] == ["log", "symlog", "linear"]
    report = (tmp_path / "report.md").read_text()
    assert "| rank | id | status | e1_fault_max [rad] | m2 [kg] | reproduce |" in report
    broken = report.split("## Runs that broke the output constraint |e1| < b1")[1]
    rows = [x for x in broken.split("## Failed runs")[0].splitlines() if x.startswith("| 000")]
    assert [r.split(" | ")[0] for r in rows] == ["| 0007-x", "| 0006-x"]  # lowest margin first
    assert "| 0007-x | -2000 | 2000 |" in rows[0]
    assert "`margin_min` [rad] (min over joints)" in report
