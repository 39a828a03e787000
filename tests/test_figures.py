"""The paper figures as a reader needs them, the Table 2 report and the campaign units.

Figures are checked on their matplotlib objects (captured before saving) with synthetic
data shaped like a run: what is on which panel, where the legend is, which limits.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ftcosim.paper.figures as F
from ftcosim.paper.analysis import CASES, case_metrics
from ftcosim.paper.casedata import U_M
from ftcosim.paper.feasibility import feasibility_markdown
from ftcosim.paper.reports import horizon_warning, table2_report

ROOT = Path(__file__).resolve().parents[1]


def fake_case(mode: str, n: int = 2001, t_end: float = 20.0, scale: float = 1.0):
    t = np.linspace(0.0, t_end, n)
    b = 0.2 + 0.8 * np.exp(-5 * t)  # wide at t = 0, b_inf = 0.2: the Figs. 3-4 barrier
    e = scale * 0.02 * np.sin(3 * t)
    data = {"t": t, "q1": np.sin(t) + e, "q2": np.cos(t) + e, "yd1": np.sin(t),
            "yd2": np.cos(t), "e11": e, "e12": 0.5 * e, "b11": b, "b12": b,
            "tau_sd1": 12.0 * np.tanh(np.sin(40 * t)), "tau_sd2": 9.0 * np.sin(40 * t),
            "v1": 800.0 * np.sin(40 * t), "v2": 300.0 * np.sin(40 * t),
            "norm_W": t / 10, "norm_Wtau": t / 5}
    return data


@pytest.fixture
def captured(monkeypatch):
    figs = []

    def finish(fig, axes, title, context, path):
        figs.append((fig, axes, title, context, path))

    monkeypatch.setattr(F, "_finish", finish)
    yield figs
    import matplotlib.pyplot as plt

    for fig, *_ in figs:
        plt.close(fig)


def test_every_title_names_plant_model_scenario_and_fmus(captured, tmp_path):
    cases = {mode: fake_case(mode, scale=10 if mode == "pd" else 1) for _s, mode, _l in CASES}
    F.paper_figures(cases, tmp_path, plant_model="corrected", fmus="python",
                    horizon="t in [0, 6] s")
    assert len(captured) == 12
    for _fig, _axes, title, context, path in captured:
        assert title.startswith(f"Fig. {int(path.name[3:5])}:"), path.name
        assert context.startswith("plant: corrected Euler-Lagrange model (paper_eq50 = false)")
        assert "python FMUs" in context and "t in [0, 6] s" in context
        scenario = {"fig03": "paper_mb", "fig08": "paper_ffdsc", "fig14": "paper_<mode>"}
        for prefix, stem in scenario.items():
            if path.name.startswith(prefix):
                assert f"scenarios/{stem}" in context, path.name
    assert F.figure_context("mb") == ("plant: eq. 50 as printed (paper_eq50 = true); "
                                      "scenarios/paper_mb.toml; native FMUs")


def test_legends_are_outside_the_data(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    cases = {mode: fake_case(mode, n=401) for _s, mode, _l in CASES}
    saved = []
    real_close = plt.close
    # let _finish place the legends and save, but keep the figures to inspect
    monkeypatch.setattr(plt, "close", lambda fig=None: saved.append(fig))
    F._tracking(cases["mb"], 1, "Fig. 3", "ctx", tmp_path / "a.png")
    F._inputs(cases["ffdsc"], 1, "Fig. 10", "ctx", tmp_path / "b.png")
    F._norm(cases["ffdsc"], "norm_W", "W", "Fig. 12", "ctx", tmp_path / "c.png")
    F._comparison(cases, 1, "Fig. 14", "ctx", tmp_path / "d.png")
    monkeypatch.undo()
    assert len(saved) == 4
    for fig in saved:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            legend = ax.get_legend()
            assert legend is not None
            box, frame = legend.get_window_extent(renderer), ax.get_window_extent(renderer)
            assert box.x0 >= frame.x1, "legend overlaps the axes"
            assert box.x1 <= fig.bbox.x1 + 1, "legend cut off at the figure's edge"
        real_close(fig)


def test_barrier_is_visible_from_t0(captured, tmp_path):
    F._tracking(fake_case("mb"), 1, "Fig. 3", "ctx", tmp_path / "f.png")
    _fig, (_ax1, ax2, _ax3), *_ = captured[0]
    assert ax2.get_ylim()[1] >= 1.0  # b1(0) = 1.0 inside the panel, not clipped


def test_inputs_show_tau_sd_on_its_own_axis_with_u_m(captured, tmp_path):
    F._inputs(fake_case("mb"), 1, "Fig. 5", "ctx", tmp_path / "f.png")
    _fig, (ax1, ax2), *_ = captured[0]
    assert ax1.get_ylim()[1] >= 800.0  # the command on its own scale
    low, high = ax2.get_ylim()
    assert (low, high) == pytest.approx((-1.2 * U_M[0], 1.2 * U_M[0]))
    levels = sorted(line.get_ydata()[0] for line in ax2.get_lines() if line.get_ls() == "--")
    assert levels == [-U_M[0], U_M[0]]
    _handles, labels = ax2.get_legend_handles_labels()
    assert any("u_{M1}" in label for label in labels)


def test_comparison_gives_pd_its_own_panel_and_each_controller_a_style(captured, tmp_path):
    cases = {mode: fake_case(mode, scale=10 if mode == "pd" else 1) for _s, mode, _l in CASES}
    F._comparison(cases, 1, "Fig. 14", "ctx", tmp_path / "f.png")
    _fig, (top, bottom), *_ = captured[0]
    assert [line.get_label() for line in bottom.get_lines()] == ["PD"]
    assert [line.get_label() for line in top.get_lines()] == [
        "Uncompensated", "MB", "F-DSC", "F-FDSC"]
    styles = {(line.get_color(), line.get_ls(), line.get_lw()) for line in top.get_lines()}
    assert len(styles) == 4
    fdsc, ffdsc = top.get_lines()[2], top.get_lines()[3]
    assert fdsc.get_lw() > 2 * ffdsc.get_lw() and ffdsc.get_ls() != "-"  # both visible
    assert ffdsc.get_zorder() > fdsc.get_zorder()
    assert top.get_ylim()[1] < 0.1  # PD's tenfold errors do not set this scale


def test_full_runs_are_drawn_unthinned():
    run = fake_case("mb", n=20001)
    assert len(F.thin(run)["t"]) == 20001
    assert len(F.thin(fake_case("mb", n=100001))["t"]) <= F.MAX_POINTS


def test_table2_report_defines_its_columns_and_drops_ratios_for_short_runs():
    t = np.linspace(0, 6, 6001)
    e = [np.full_like(t, 0.01), np.full_like(t, 0.02)]
    b = [np.full_like(t, 0.2)] * 2
    tau = [np.zeros_like(t)] * 2
    metrics = {m: case_metrics(m, t, e, b, tau, U_M) for _s, m, _l in CASES}
    short = table2_report(metrics, stop=6.0)
    assert "| Uncompensated | 0.0100 | 0.0936 | - | 0.0200 | 0.0738 | - |" in short
    assert "No ratio: --stop 6: the fault window [5, 10) is cut at 6 s and [13, 18) is " \
           "never reached" in short
    for words in ('"recovery [s]"', "0.000:", '"-": still outside'):
        assert words in short
    full = table2_report(metrics, stop=None)
    assert "| Uncompensated | 0.0100 | 0.0936 | 0.11 |" in full and "No ratio" not in full
    assert horizon_warning(18.0) is None and horizon_warning(None) is None
    assert "[13, 18) is cut at 15 s" in horizon_warning(15.0)


def test_feasibility_lists_the_plant_of_the_run_first():
    printed = feasibility_markdown(t_end=1.0, plant_model="printed")
    corrected = feasibility_markdown(t_end=1.0, plant_model="corrected")
    headings = [line for line in printed.splitlines() if line.startswith("## Plant")]
    assert headings == ["## Plant: eq. 50 as printed (paper_eq50 = true) (the plant of this "
                        "run)", "## Plant: corrected Euler-Lagrange model (paper_eq50 = "
                        "false) (for comparison)"]
    assert corrected.index("corrected Euler-Lagrange model (paper_eq50 = false) (the plant") \
        < corrected.index("eq. 50 as printed")


def test_campaign_axes_get_the_units_the_fmus_declare(tmp_path):
    from ftcosim.campaign.report import _label, report_units

    if not (ROOT / "fmus" / "Actuator.fmu").is_file():
        pytest.skip("fmus/ not built (build_fmus.py)")
    campaign = tmp_path / "c.toml"
    campaign.write_text(f'scenario = "{ROOT / "scenarios" / "paper.toml"}"\n'
                        '[[axes]]\nname = "bias"\ntarget = "actuator.fault[2].offset[2]"\n'
                        "values = [1.0]\n")
    manifest = {"scenario": str(ROOT / "scenarios" / "paper.toml"), "campaign": str(campaign),
                "variables": [
                    {"name": "D", "targets": ["actuator.fault[1].D[1]"]},
                    {"name": "bias", "targets": ["actuator.fault[2].offset[2]"]},
                    {"name": "m2", "targets": ["plant.m2"]},
                    {"name": "mode", "targets": ["controller.mode"]}]}
    units = report_units(manifest)
    assert (units["D"], units["bias"], units["m2"]) == ("-", "N.m", "kg")
    assert "mode" not in units  # an Enumeration axis has categories, not a unit
    assert units["e1_fault_max"] == units["margin_min"] == "rad"
    assert units["sat_time"] == "s" and units["energy"] == "(N.m)^2 s"
    assert _label("e1_fault_max[2]", units) == "e1_fault_max[2] [rad]"
    assert _label("nothing", units) == "nothing"
    manifest["scenario"] = str(tmp_path / "moved.toml")
    assert report_units(manifest) == {}  # moved base scenario: no units, no crash
