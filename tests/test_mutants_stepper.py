"""The executors' exchange contract on mock FMUs (issue 26): no FMI call when nothing
changed, no read of a component whose outputs nobody uses, and consistent initial values
when the initialisation order has to cut a cycle of feedthrough connections.

Each test runs the compiled loop and the reference interpreter (``compiled=False``).
"""
from __future__ import annotations

from pathlib import Path

import pytest
from fixtures.traces import traced

from ftcosim.master import check_scenario
from ftcosim.master.runner import run_wiring


def write(folder: Path, body: str) -> Path:
    path = folder / "s.toml"
    path.write_text("[experiment]\nstop = 0.5\nstep = 0.1\n" + body)
    return path


def calls(trace: list, component: str, function: str) -> int:
    return sum(1 for entry in trace if entry[0] == component and entry[1] == function)


@pytest.mark.parametrize("compiled", [True, False])
def test_an_input_that_never_changes_is_set_once(tmp_path: Path, mocks: Path,
                                                 compiled: bool) -> None:
    """src.y = 5 at every point: gain.u is set when it first differs from its start (in
    initialisation), never again; gain.y is read at every exchange."""
    path = write(tmp_path, f"""
[components.src]
fmu = "{mocks}/Source.fmu"
parameters = {{ offset = 5.0, slope = 0.0 }}
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"src.y" = "int.w[1]"
[record]
variables = ["int.z[1]"]
""")
    with traced() as trace:
        res = run_wiring(check_scenario(path), compiled=compiled)
    assert list(res["int.z[1]"]) == [5.0] * 6
    assert calls(trace, "int", "fmi2SetReal") == 1


@pytest.mark.parametrize("compiled", [True, False])
def test_a_component_whose_outputs_nobody_uses_is_never_read(tmp_path: Path, mocks: Path,
                                                             compiled: bool) -> None:
    """int's outputs are neither connected nor recorded: no fmi2GetReal for it at all."""
    path = write(tmp_path, f"""
[components.src]
fmu = "{mocks}/Source.fmu"
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"src.y" = "int.u"
[record]
variables = ["src.y"]
""")
    with traced() as trace:
        run_wiring(check_scenario(path), compiled=compiled)
    assert calls(trace, "int", "fmi2GetReal") == 0
    assert calls(trace, "int", "fmi2DoStep") == 5
    assert calls(trace, "src", "fmi2GetReal") == 2 + 5  # two settles, then every step


@pytest.mark.parametrize("compiled", [True, False])
def test_initial_values_are_consistent_when_initialisation_cuts_a_cycle(
        tmp_path: Path, mocks: Path, compiled: bool) -> None:
    """int.z[1] -> gain.u and gain.y -> int.w[2] (both feedthrough, no loop between
    variables). Initialisation takes gain first (declared first) with u = 0, then int,
    whose z[1] = w[1] = 1 reaches gain, already read: gain is read again (y = 2), and its
    new y reaches int.w[2], so z[2] = 2 at t = 0 as at every later point."""
    path = write(tmp_path, f"""
[components.gain]
fmu = "{mocks}/Gain.fmu"
[components.int]
fmu = "{mocks}/Integrator.fmu"
start = {{ "w[1]" = 1.0 }}
[connections]
"int.z[1]" = "gain.u"
"gain.y" = "int.w[2]"
[record]
variables = ["gain.y", "int.z[2]"]
""")
    res = run_wiring(check_scenario(path), compiled=compiled)
    assert list(res["gain.y"]) == [2.0] * 6
    assert list(res["int.z[2]"]) == [2.0] * 6


@pytest.mark.parametrize("compiled", [True, False])
def test_initialisation_follows_a_value_twice_around_a_cycle_of_components(
        tmp_path: Path, mocks: Path, compiled: bool) -> None:
    """Three integrators a -> b -> c -> a (z[i] = w[i], feedthrough), no loop between
    variables: c.w[1] = 1 reaches a.w[1], b.w[1], c.w[2], a.w[2] and b.w[2] in turn, back
    past the cut (a, declared first, initialised first) twice. Every value is 1 at t = 0."""
    path = write(tmp_path, f"""
[components.a]
fmu = "{mocks}/Integrator.fmu"
[components.b]
fmu = "{mocks}/Integrator.fmu"
[components.c]
fmu = "{mocks}/Integrator.fmu"
start = {{ "w[1]" = 1.0 }}
[connections]
"c.z[1]" = "a.w[1]"
"a.z[1]" = "b.w[1]"
"b.z[1]" = "c.w[2]"
"c.z[2]" = "a.w[2]"
"a.z[2]" = "b.w[2]"
[record]
variables = ["a.z[1]", "b.z[1]", "c.z[2]", "a.z[2]", "b.z[2]"]
""")
    res = run_wiring(check_scenario(path), compiled=compiled)
    for name in ("a.z[1]", "b.z[1]", "c.z[2]", "a.z[2]", "b.z[2]"):
        assert list(res[name]) == [1.0] * 6, name


def test_the_reference_interpreter_is_paced(tmp_path: Path, mocks: Path) -> None:
    """--real-time with compiled=False: every point waits for its wall-clock time (1 s of
    simulation at factor 10 is not over before 0.1 s), none is skipped, same results."""
    import time

    from fixtures.scenarios import write_chain

    wiring = check_scenario(write_chain(tmp_path, mocks, "stop = 1.0\nstep = 0.05"))
    plain = run_wiring(wiring, compiled=False)
    began = time.perf_counter()
    paced = run_wiring(wiring, compiled=False, real_time=10)
    assert time.perf_counter() - began >= 0.1
    assert paced.meta["real_time"]["points"] == 20
    assert paced.data.tobytes() == plain.data.tobytes()
