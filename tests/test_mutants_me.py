"""ME groups and their signals (issue 26): a group nothing of the co-simulation drives
integrates its signal sources as functions of time inside the ODE; a group driven by a
connection or an input event holds them over each step, as a CS FMU does. MeProbe
(x' = -x + u, x(0) = 1) as in tests/test_me_master.py. Written for the mutants of me.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from test_me_master import _lag, probe, ref, reffmus, scenario  # noqa: F401 - fixtures

import ftcosim

SINE = '[signals."p.u"]\ntype = "sine"\namplitude = 1.0\nomega = 1.0\n'
HELD_BY_EVENT = ('[[events]]\ntarget = "p.u"\naction = "bias"\nvalue = 0.0\n'
                 'start = 0.0\n')


def _run(tmp_path: Path, probe: Path, extra: str):  # noqa: F811
    return ftcosim.run(scenario(tmp_path, f"""
[experiment]
stop = 3.0
step = 0.1
me_rtol = 1e-10
me_atol = 1e-12
[components.p]
fmu = "{probe}"
{SINE}
{extra}
"""))


def test_a_closed_group_integrates_its_signal_in_time(tmp_path: Path, probe: Path,  # noqa: F811
                                                      mocks: Path) -> None:
    # a connection and an input event elsewhere (between CS components) leave it closed
    res = _run(tmp_path, probe, f"""
[components.src]
fmu = "{mocks}/Source.fmu"
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"src.y" = "int.u"
[[events]]
target = "int.u"
action = "bias"
value = 0.0
start = 0.0
""")
    t = res["time"]
    exact = solve_ivp(lambda tt, x: -x + np.sin(tt), (0, 3), [1.0], rtol=1e-12,
                      atol=1e-12, t_eval=t).y[0]
    assert np.abs(res["p.x"] - exact).max() < 1e-7
    # held over the steps of 0.1 s it would be about 0.05 off
    assert np.abs(_lag(t, np.sin(t[:-1])) - exact).max() > 1e-2


def test_an_input_event_makes_the_group_hold_its_signal(tmp_path: Path,
                                                        probe: Path) -> None:  # noqa: F811
    res = _run(tmp_path, probe, HELD_BY_EVENT)
    t = res["time"]
    assert np.abs(res["p.x"] - _lag(t, np.sin(t[:-1]))).max() < 1e-7


def test_an_order_naming_the_members_of_a_group(tmp_path: Path, probe: Path) -> None:  # noqa: F811
    """Two connected ME FMUs form one group: [experiment] order names them one by one,
    and the group takes their place in it."""
    def run(order: str):
        return ftcosim.run(scenario(tmp_path, f"""
[experiment]
stop = 1.0
step = 0.1
{order}
[components.p1]
fmu = "{probe}"
[components.p2]
fmu = "{probe}"
[connections]
"p1.x" = "p2.u"
"""))

    free, ordered = run(""), run('order = ["p2", "p1"]')
    assert ordered.meta["step_order"] == free.meta["step_order"] == ["p1+p2"]
    assert ordered.data.tobytes() == free.data.tobytes()


def test_a_group_output_fed_through_from_its_input(tmp_path: Path, mocks: Path,
                                                   reffmus: Path) -> None:  # noqa: F811
    """The Reference Feedthrough FMU as ME (output = input, no states) between two CS
    mocks under Jacobi: the group's feedthrough makes its output follow the input set in
    the same step, as a CS feedthrough FMU's does (without it: one step late)."""
    res = ftcosim.run(scenario(tmp_path, f"""
[experiment]
stop = 0.5
step = 0.1
algorithm = "jacobi"
[components.src]
fmu = "{mocks}/Source.fmu"
[components.ft]
fmu = "{ref(reffmus, 2, 'Feedthrough')}"
interface = "me"
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"src.y" = "ft.Float64_continuous_input"
"ft.Float64_continuous_output" = "int.u"
"""))
    assert np.array_equal(res["ft.Float64_continuous_output"], res["src.y"])
    assert res["src.y"][-1] > 0.0
