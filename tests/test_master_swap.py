"""Swapping: a plant FMU written in C (not pythonfmu) replaces Plant.fmu unchanged.

The paper-loop version is in test_master_paper.py."""
from __future__ import annotations

import numpy as np
import pytest
from fixtures.cplant.build_cplant import cplant_fmu

import ftcosim
from ftcosim.cli import main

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


def test_error_status_from_a_c_fmu_stops_the_run(tmp_path, fmus, capsys):
    # a huge (finite) torque from t = 0.5 s makes the C plant's state overflow: fmi2Error
    path = tmp_path / "blowup.toml"
    path.write_text(OPEN_LOOP.format(actuator=fmus.path("Actuator"), plant=cplant_fmu(),
                                     eq50="true")
                    + '[[events]]\ntarget = "plant.tau[1]"\naction = "scale"\nvalue = 1e300\n'
                    "start = 0.5\n")
    assert main(["run", str(path), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.splitlines()[0]
    assert err == ("ftcosim: error: component 'plant' failed at t = 0.5 s: fmi2DoStep "
                   "returned Error; last log: [Error] state (q, dq) is not finite at t = 0.501")
    rows = (tmp_path / "blowup.csv").read_text().splitlines()
    assert rows[-1].split(",")[0] == "0.5"


def test_inf_made_by_an_event_never_reaches_an_fmu(tmp_path, fmus):
    path = tmp_path / "inf.toml"
    path.write_text(OPEN_LOOP.format(actuator=fmus.path("Actuator"), plant=cplant_fmu(),
                                     eq50="true")
                    + 2 * ('[[events]]\ntarget = "plant.tau[1]"\naction = "scale"\n'
                           'value = 1e308\nstart = 0.25\n'))
    with pytest.raises(ftcosim.SimulationError, match=r"component 'plant' failed at "
                       r"t = 0.25 s: non-finite value in tau\[1\] \(input, after scale event\)"):
        ftcosim.run(path)


def test_error_status_in_initialisation(tmp_path, fmus):
    path = tmp_path / "init.toml"
    path.write_text(OPEN_LOOP.format(actuator=fmus.path("Actuator"), plant=cplant_fmu(),
                                     eq50="true").replace("paper_eq50 = true",
                                                          "paper_eq50 = true, h_max = -1.0"))
    with pytest.raises(ftcosim.SimulationError) as info:
        ftcosim.run(path)
    assert str(info.value) == (
        "component 'plant' failed at initialisation: fmi2ExitInitializationMode returned "
        "Error; last log: [Error] parameter h_max = -1 must be finite and > 0")
    assert len(info.value.result.data) == 0
