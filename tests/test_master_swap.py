"""Swapping: a plant FMU written in C (not pythonfmu) replaces Plant.fmu unchanged.

The paper-loop version is in test_master_paper.py."""
from __future__ import annotations

import numpy as np
import pytest
from fixtures.cplant.build_cplant import cplant_fmu

import ftcosim

STATES = ["plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]"]


OPEN_LOOP = """
[experiment]
stop = 2.0
step = 1e-3
[components.actuator]
fmu = "{actuator}"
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
def test_c_plant_matches_python_plant_open_loop(tmp_path, fmus, eq50):
    results = []
    for plant in (fmus.path("Plant"), cplant_fmu()):
        path = tmp_path / f"{plant.stem}.toml"
        path.write_text(OPEN_LOOP.format(actuator=fmus.path("Actuator"), plant=plant,
                                         eq50=eq50))
        results.append(ftcosim.run(path))
    py, c = results
    assert c.meta["fmus"]["plant"]["generationTool"].startswith("gcc")
    for name in STATES:
        np.testing.assert_allclose(c[name], py[name], rtol=0, atol=1e-9)
