"""System building on mock FMUs: step and initialisation order, start values, NonFinite.

Each test pins a behaviour a user can reach with an ordinary scenario, which the mutation
run once listed as "equivalent" (issue 26): the order when a self-connection comes first
or when components form a cycle without an algebraic loop, the initialisation order guard,
a scenario start value of 0.0, the first set of inputs whose declared start is not the
FMU's own initial value, and the message of a non-finite output.
"""
from __future__ import annotations

import copy
import pickle
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import ftcosim
from ftcosim.master import check_scenario
from ftcosim.master.system import NonFinite, init_order, step_order


def write(folder: Path, body: str, name: str = "s.toml") -> Path:
    path = folder / name
    path.write_text("[experiment]\nstop = 0.3\nstep = 0.1\n" + body)
    return path


def test_a_self_connection_listed_first_keeps_the_other_connections_in_the_order(
        tmp_path: Path, mocks: Path) -> None:
    """A component may feed one of its own inputs (int.x -> int.w[1]); the connections
    after it still order the components: src before int before gain, not as declared."""
    path = write(tmp_path, f"""
[components.gain]
fmu = "{mocks}/Gain.fmu"
[components.int]
fmu = "{mocks}/Integrator.fmu"
[components.src]
fmu = "{mocks}/Source.fmu"
[connections]
"int.x" = "int.w[1]"
"src.y" = "int.u"
"int.z[1]" = "gain.u"
""")
    wiring = check_scenario(path)
    assert step_order(wiring) == ["src", "int", "gain"]
    res = ftcosim.run(path, out=tmp_path / "out")
    assert res.meta["step_order"] == ["src", "int", "gain"]
    # int sees src's new value over every step (Gauss-Seidel): x_n = h^2 n (n + 1) / 2, and
    # z[1] = w[1] = x of the previous point; gain doubles it (its default k)
    n = np.arange(4)
    np.testing.assert_allclose(res["int.x"], 0.01 * n * (n + 1) / 2, rtol=1e-12, atol=1e-15)


def test_a_component_cycle_without_an_algebraic_loop_steps_in_declaration_order(
        tmp_path: Path, mocks: Path) -> None:
    """int.z[1] -> gain.u and gain.y -> int.w[2]: a cycle of components whose connections
    all leave feedthrough outputs, but no loop between variables (z[1] depends on w[1],
    not on w[2]). Nothing can be cut at a state output: the first declared goes first."""
    path = write(tmp_path, f"""
[components.gain]
fmu = "{mocks}/Gain.fmu"
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"int.z[1]" = "gain.u"
"gain.y" = "int.w[2]"
""")
    assert step_order(check_scenario(path)) == ["gain", "int"]
    path.write_text(path.read_text().replace("[components.gain]\nfmu", "[components.g0]\nfmu")
                    .replace('"gain.', '"g0.'))  # the same, gain declared under another name
    assert step_order(check_scenario(path)) == ["g0", "int"]


def test_initialisation_reads_producers_before_their_feedthrough_consumers(
        tmp_path: Path, mocks: Path) -> None:
    """gain (declared first, y = k u with k = 1e308, u starting at 10) is fed by int.x = 0
    and feeds int.u (no feedthrough: a loop cut at the state x). Initialised in the order
    int, gain it starts from u = 0; initialised as declared (or with the loop through
    int.u counted), its first output would be 1e309 = inf."""
    path = write(tmp_path, f"""
[components.gain]
fmu = "{mocks}/Gain.fmu"
parameters = {{ k = 1e308 }}
start = {{ u = 10.0 }}
[components.int]
fmu = "{mocks}/Integrator.fmu"
[connections]
"int.x" = "gain.u"
"gain.y" = "int.u"
""")
    wiring = check_scenario(path)
    assert init_order(wiring) == ["int", "gain"]
    res = ftcosim.run(path, out=tmp_path / "out")
    assert res.status == "completed", res.error
    assert list(res["gain.y"]) == [0.0] * 4


def test_a_start_value_of_zero_is_the_value_an_event_starts_from(tmp_path: Path,
                                                                   mocks: Path) -> None:
    """start = { u = 0.0 } (falsy, but given): before the bias event gain.u is 0, after it
    1 (k = 3)."""
    path = write(tmp_path, f"""
[components.gain]
fmu = "{mocks}/Gain.fmu"
parameters = {{ k = 3.0 }}
start = {{ u = 0.0 }}
[[events]]
target = "gain.u"
action = "bias"
value = 1.0
start = 0.05
""")
    res = ftcosim.run(path, out=tmp_path / "out")
    assert list(res["gain.y"]) == [0.0, 0.0, 3.0, 3.0]


def _with_start(fmu: Path, dest: Path, var: str, start: str) -> Path:
    """A copy of ``fmu`` whose model description declares ``start`` for ``var``."""
    with zipfile.ZipFile(fmu) as zin:
        files = {n: zin.read(n) for n in zin.namelist()}
    text = files["modelDescription.xml"].decode()
    head, sep, tail = text.partition(f'name="{var}"')
    old = tail[:tail.index("/>")]
    files["modelDescription.xml"] = (head + sep + tail.replace(
        old, old.replace('start="0"', f'start="{start}"'), 1)).encode()
    assert files["modelDescription.xml"] != text.encode()
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for name, data in files.items():
            zout.writestr(name, data)
    return dest


def test_inputs_are_set_once_even_when_delivered_values_equal_the_declared_start(
        tmp_path: Path, mocks: Path) -> None:
    """int.w[1] declares start 5 but the FMU starts from 0 internally; src delivers 5 at
    every point, so the delivered value never differs from the declared start. The master
    still sets it once: z[1] (= w[1]) is 5 throughout, never 0."""
    integrator = _with_start(mocks / "Integrator.fmu", tmp_path / "Int5.fmu", "w[1]", "5.0")
    path = write(tmp_path, f"""
[components.src]
fmu = "{mocks}/Source.fmu"
parameters = {{ offset = 5.0, slope = 0.0 }}
[components.int]
fmu = "{integrator}"
[connections]
"src.y" = "int.w[1]"
[record]
variables = ["int.z[1]"]
""")
    res = ftcosim.run(path, out=tmp_path / "out")
    assert list(res["int.z[1]"]) == [5.0] * 4


def test_non_finite_says_its_message_and_survives_pickling() -> None:
    exc = NonFinite(SimpleNamespace(name="gain"), ["y", "z"])  # type: ignore[arg-type]
    assert str(exc) == "gain: non-finite output y, z"
    for again in (pickle.loads(pickle.dumps(exc)), copy.copy(exc)):
        assert isinstance(again, NonFinite)
        assert str(again) == "gain: non-finite output y, z"
        assert again.node.name == "gain" and again.names == ["y", "z"]
    with pytest.raises(NonFinite, match=r"^gain: non-finite output y, z$"):
        raise exc
