"""Swapping: a plant FMU written in C (not pythonfmu) replaces Plant.fmu unchanged."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from fixtures.cplant.build_cplant import cplant_fmu

import ftcosim

ROOT = Path(__file__).resolve().parents[1]
FMUS = ROOT / "fmus"
STATES = ["plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]"]


def need(*names: str) -> None:
    missing = [n for n in names if not (FMUS / n).is_file()]
    if missing:
        pytest.skip(f"not built yet (python build_fmus.py): {', '.join(missing)}")


OPEN_LOOP = """
[experiment]
stop = 2.0
step = 1e-3
[components.actuator]
fmu = "{fmus}/Actuator.fmu"
[components.plant]
fmu = "{plant}"
parameters = {{ paper_eq50 = {eq50} }}
[connections]
"actuator.tau" = "plant.tau"
[signals."actuator.v"]
type = "sine"
amplitude = [3.0, 2.0]
omega = [2.0, 3.0]
[signals."plant.tau_ext"]
type = "sine"
amplitude = 0.5
phase = [0.0, 1.5707963267948966]
offset = [1.0, 0.5]
"""


@pytest.mark.parametrize("eq50", ["true", "false"])
def test_c_plant_matches_python_plant_open_loop(tmp_path, eq50):
    need("Actuator.fmu", "Plant.fmu")
    results = []
    for plant in (FMUS / "Plant.fmu", cplant_fmu()):
        path = tmp_path / f"{plant.stem}.toml"
        path.write_text(OPEN_LOOP.format(fmus=FMUS, plant=plant, eq50=eq50))
        results.append(ftcosim.run(path))
    py, c = results
    assert c.meta["fmus"]["plant"]["generationTool"].startswith("gcc")
    for name in STATES:
        np.testing.assert_allclose(c[name], py[name], rtol=0, atol=1e-9)


def test_c_plant_in_the_paper_loop(tmp_path):
    need("Reference.fmu", "Controller.fmu", "Actuator.fmu", "Plant.fmu")
    swap = tmp_path / "paper_cplant.toml"
    swap.write_text(textwrap.dedent(f"""
        extends = "{ROOT / 'scenarios' / 'paper.toml'}"
        [components.plant]
        fmu = "{cplant_fmu()}"
        """))
    py = ftcosim.run(ROOT / "scenarios" / "paper.toml", stop=2.0)
    c = ftcosim.run(swap, stop=2.0)
    assert c.meta["fmus"]["plant"]["modelName"] == "CPlant"
    for name in STATES[:2]:
        assert np.max(np.abs(c[name] - py[name])) <= 1e-6
