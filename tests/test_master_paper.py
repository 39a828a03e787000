"""The paper loop (scenarios/paper.toml) on the real component FMUs, built for this session.

Short horizons: the full 20 s run is the benchmark's and reproduce's business.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.cplant.build_cplant import cplant_fmu

import ftcosim
from components.actuator import actuator_model as am
from ftcosim.cli import main
from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
NAMES = {"reference": "Reference", "controller": "Controller", "actuator": "Actuator",
         "plant": "Plant"}



def available(name: str) -> bool:
    comp = COMPONENTS[name]
    return (COMPONENTS_DIR / comp.folder / comp.script).is_file()


pytestmark = pytest.mark.skipif(not all(available(n) for n in NAMES.values()),
                                reason="a component wrapper does not exist yet")


@pytest.fixture(scope="module")
def paper(fmus, tmp_path_factory) -> Path:
    """paper.toml with every FMU replaced by this session's build (fmus/ may be stale)."""
    folder = tmp_path_factory.mktemp("paper")
    lines = [f'extends = "{PAPER}"']
    for comp, name in NAMES.items():
        lines += [f"[components.{comp}]", f'fmu = "{fmus.path(name)}"']
    path = folder / "paper.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_paper_scenario_is_valid(paper, capsys):
    assert main(["check", str(paper)]) == 0
    out = capsys.readouterr().out
    assert "18 scalar connections, 2 signals" in out
    assert "Gauss-Seidel order: reference -> actuator -> plant -> controller" in out


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_paper_loop_runs_and_tracks(paper, algorithm):
    res = ftcosim.run(paper, stop=1.0, algorithm=algorithm)
    assert res.status == "completed"
    assert res["time"][-1] == pytest.approx(1.0)
    t = res["time"]
    # Lambda = (0.5 sin t + 1, 0.5 cos t + 0.5) reaches the plant: the actuator cannot be
    # the only torque (checked through the recorded controller error staying bounded)
    assert np.all(np.abs(res["controller.e1[1]"]) < res["controller.b1[1]"])
    assert np.all(np.abs(res["controller.e1[2]"]) < res["controller.b1[2]"])
    np.testing.assert_allclose(res["reference.yd[1]"], np.sin(t), atol=1e-12)
    # Feedthrough refresh: the actuator steps before the controller, so when the
    # controller's new v arrives the master must set it and read the actuator again. The
    # recorded tau_sd is then eq. 11 (the actuator model, no FMI) of the recorded v at every
    # point; without the refresh it would be eq. 11 of the previous point's v.
    v = np.column_stack([res["controller.v[1]"], res["controller.v[2]"]])
    tau_sd = np.column_stack([res["actuator.tau_sd[1]"], res["actuator.tau_sd[2]"]])
    assert np.max(np.abs(np.diff(v, axis=0))) > 1e-3  # v moves: a stale v would show
    np.testing.assert_allclose(tau_sd, am.tau_sd(v, am.ActuatorParams()), rtol=1e-12,
                               atol=1e-12)
    for i in (1, 2):
        assert np.all(np.isfinite(res[f"actuator.tau[{i}]"]))


def test_paper_jacobi_converges_to_gauss_seidel(paper):
    # Jacobi adds one step of delay in the controller -> plant loop (the controller sees
    # q(t_k), not q(t_k+1)): a first-order difference, so halving h halves the gap.
    gap = {}
    for h in (5e-4, 2.5e-4):
        gs = ftcosim.run(paper, stop=0.5, step=h)
        jac = ftcosim.run(paper, stop=0.5, step=h, algorithm="jacobi")
        gap[h] = max(np.max(np.abs(gs[n] - jac[n])) for n in ("plant.q[1]", "plant.q[2]"))
    assert 0 < gap[2.5e-4] < 1e-3
    assert 1.5 < gap[5e-4] / gap[2.5e-4] < 3.0, gap  # measured 2.25 (1 would be no
    # convergence, 4 second order)


def test_paper_rerun_is_bit_identical(paper, tmp_path):
    for d in ("a", "b"):
        assert main(["run", str(paper), "--stop", "0.3", "--out", str(tmp_path / d)]) == 0
    a, b = ((tmp_path / d / "paper.csv").read_bytes() for d in "ab")
    assert a == b


def test_mode_by_name_or_value(paper):
    by_name = ftcosim.run(paper, stop=0.2, sets={"controller.mode": "fdsc"})
    by_value = ftcosim.run(paper, stop=0.2, sets={"controller.mode": 2})
    np.testing.assert_array_equal(by_name.data, by_value.data)
    ffdsc = ftcosim.run(paper, stop=0.2)
    assert not np.array_equal(ffdsc["controller.v[1]"], by_name["controller.v[1]"])


def test_c_plant_swapped_into_paper_loop(fmus, paper, tmp_path):
    swap = tmp_path / "paper_cplant.toml"
    swap.write_text(textwrap.dedent(f"""
        extends = "{paper}"
        [components.plant]
        fmu = "{cplant_fmu()}"
        """))
    py = ftcosim.run(paper, stop=2.0)
    c = ftcosim.run(swap, stop=2.0)
    assert c.meta["fmus"]["plant"]["modelName"] == "CPlant"
    tool = "PythonFMU" if fmus.flavour == "python" else "ftcosim native"
    assert py.meta["fmus"]["plant"]["generationTool"].startswith(tool)
    for name in ("plant.q[1]", "plant.q[2]"):
        assert np.max(np.abs(c[name] - py[name])) <= 1e-6
