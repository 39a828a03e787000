"""Paths of the compiled loop that the mock chain of test_master_speed_semantics.py does not
reach, each run with the compiled loop and with the reference methods and compared FMI call
by FMI call (tests/fixtures/traces.py), and checked against values known in closed form:

- feedthrough refreshes deeper than the loop writes out inline (``INLINE_DEPTH``), where
  the loop hands over to ``Stepper.propagate`` and needs the stepped flags kept per step;
- a route of two connections where only one input is feedthrough;
- set, get and doStep calls that fail, and FMI 3 doStep flags (terminateSimulation,
  earlyReturn): the error names the FMI function and the component;
- which loop runs (compiled by default, the methods when asked or when a step is
  overridden), and the progress calls of both.
"""
from __future__ import annotations

import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fixtures.scenarios import write_chain
from fixtures.traces import assert_same, run_both

from ftcosim.master.loopgen import INLINE_DEPTH
from ftcosim.master.runner import check_scenario, run_wiring
from ftcosim.master.sampling import Recorder
from ftcosim.master.slaves import Slave
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import build_system

# ---- scenarios ------------------------------------------------------------------------------
N_GAINS = INLINE_DEPTH + 4  # a refresh chain that outgrows the inline depth


def gains_chain(folder: Path, order: list[str], algorithm: str, mocks: Path) -> Path:
    """ramp t -> g1 -> g2 -> ... -> gN, every gain y = 2 u (feedthrough)."""
    lines = ["[experiment]", "stop = 0.5", "step = 0.1", f'algorithm = "{algorithm}"',
             f"order = {order!r}".replace("'", '"')]
    for i in range(1, N_GAINS + 1):
        lines += [f"[components.g{i}]", f'fmu = "{mocks}/Gain.fmu"']
    lines += ["[connections]"] + [f'"g{i}.y" = "g{i + 1}.u"' for i in range(1, N_GAINS)]
    lines += ['[signals."g1.u"]', 'type = "ramp"', "slope = 1.0"]
    path = folder / f"gains_{algorithm}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


# Gauss-Seidel: every gain but the last steps before g1, so g1's outputs refresh g2 ... g7
# (deeper than INLINE_DEPTH: the loop calls Stepper.propagate for the last ones); g8 steps
# after g1 and must not be refreshed before its step.
GS_ORDER = [f"g{i}" for i in range(N_GAINS - 1, 0, -1)] + [f"g{N_GAINS}"]
JACOBI_ORDER = [f"g{i}" for i in range(1, N_GAINS + 1)]


@pytest.mark.parametrize("algorithm,order", [("gauss-seidel", GS_ORDER),
                                             ("jacobi", JACOBI_ORDER)])
def test_refresh_chains_deeper_than_the_inline_depth(tmp_path, mocks, algorithm, order):
    path = gains_chain(tmp_path, order, algorithm, mocks)
    compiled, reference = run_both(path)
    assert_same(compiled, reference)
    res = run_wiring(check_scenario(path))
    # g1 sees the ramp at t_j after its step, and its refresh runs down the whole chain:
    # at every point the chain is consistent with the ramp at that point.
    t = res["time"]
    assert list(t) == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], abs=1e-15)
    for i in range(1, N_GAINS + 1):
        np.testing.assert_array_equal(res[f"g{i}.y"], 2.0 ** i * t)


TWO_PAIRS = """
[experiment]
stop = 0.5
step = 0.1
order = ["b", "a", "src"]
[components.src]
fmu = "{m}/Source.fmu"
[components.a]
fmu = "{m}/Integrator.fmu"
[components.b]
fmu = "{m}/Integrator.fmu"
[connections]
"src.y" = "a.{driven}"
{pairs}
[record]
variables = ["src.y", "a.x", "a.z[1]", "b.x", "b.z[1]"]
"""


@pytest.mark.parametrize("x_first", [True, False])
@pytest.mark.parametrize("driven", ["u", "w[1]"])
def test_a_route_with_one_feedthrough_input_of_two(tmp_path, mocks, driven, x_first):
    """b.w[1] -> b.z[1] is feedthrough, b.u is not: b (stepped first) is refreshed when
    a.z[1] changes, never when only a.x does (whichever of the two comes last)."""
    pairs = ['"a.x" = "b.u"', '"a.z[1]" = "b.w[1]"']
    path = tmp_path / "two.toml"
    path.write_text(TWO_PAIRS.format(m=mocks, driven=driven,
                                     pairs="\n".join(pairs if x_first else pairs[::-1])))
    compiled, reference = run_both(path)
    assert_same(compiled, reference)
    res = run_wiring(check_scenario(path))
    t = res["time"]
    if driven == "u":  # a.x integrates src.y = t, a.z stays 0: b is never refreshed
        np.testing.assert_allclose(res["a.x"], [0.1 * np.sum(np.arange(k) * 0.1)
                                                for k in range(len(t))], atol=1e-15)
        assert not np.any(res["b.z[1]"])
    else:  # src's refresh of a reaches b through a.z[1]
        np.testing.assert_array_equal(res["b.z[1]"], res["src.y"])
        assert not np.any(res["a.x"])


# ---- failing calls -----------------------------------------------------------------------
@contextmanager
def failing(component: str, what: str, at_call: int,
            effect: str = "status") -> Iterator[list[int]]:
    """Make ``component``'s ``at_call``-th raw ``what`` call (set, get or step; counted per
    run from binding) fail: return fmi2Error/fmi3Error, or, for FMI 3 steps, leave the
    terminateSimulation or earlyReturn flag set (``effect`` "terminate", "early")."""
    fired: list[int] = []
    original = Slave.__dict__["use_clock"]

    def use_clock(self: Slave, t_arg: Any, h_arg: Any) -> None:
        original(self, t_arg, h_arg)
        if self.name != component:
            return
        attr = f"{what}_call"
        fn, args, name = getattr(self, attr)
        count = [0]

        def call(*a: Any) -> int:
            status = fn(*a)
            count[0] += 1
            if count[0] != at_call:
                return status
            fired.append(count[0])
            if effect == "terminate":
                self.step_flags[0].value = True
            elif effect == "early":
                self.step_flags[1].value = True
            else:
                return 3
            return status
        setattr(self, attr, (call, args, name))

    Slave.use_clock = use_clock
    try:
        yield fired
    finally:
        Slave.use_clock = original


def cycle_chain(folder: Path, mocks: Path, algorithm: str, stop: float = 1.0,
                step: float = 0.1) -> Path:
    """The mock chain src -> int -> gain, with gain.y fed back into int.w[1]."""
    return write_chain(folder, mocks, f'stop = {stop}\nstep = {step}\nalgorithm = "{algorithm}"',
                       '"gain.y" = "int.w[1]"\n')  # (before any table: in [connections])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("component,what,function", [
    ("int", "set", "fmi2SetReal"), ("gain", "set", "fmi2SetReal"),
    ("int", "get", "fmi2GetReal"), ("gain", "get", "fmi2GetReal"),
    ("gain", "step", "fmi2DoStep")])
def test_a_failing_call_is_named_and_fails_where_the_reference_fails(
        tmp_path, mocks, algorithm, component, what, function):
    path = cycle_chain(tmp_path, mocks, algorithm)
    with failing(component, what, at_call=9) as fired:
        compiled, reference = run_both(path)
    assert fired == [9, 9], "the failure was not injected in both runs"
    assert_same(compiled, reference)
    error = compiled[3]
    assert error is not None and error.startswith(f"component '{component}' failed at t = ")
    assert f"{function} returned Error" in error


@pytest.fixture(scope="module")
def reference_fmi3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ftcosim.fmubuild.native import build_native

    return build_native("Reference", tmp_path_factory.mktemp("ref3"), fmi=3)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("effect,words", [("terminate", "terminateSimulation"),
                                          ("early", "early return at t = ")])
def test_fmi3_step_flags_end_the_run_with_the_reason(tmp_path, reference_fmi3, algorithm,
                                                     effect, words):
    path = tmp_path / "ref3.toml"
    path.write_text(textwrap.dedent(f"""
        [experiment]
        stop = 0.05
        step = 0.01
        algorithm = "{algorithm}"
        [components.ref]
        fmu = "{reference_fmi3}"
        """))
    with failing("ref", "step", at_call=3, effect=effect) as fired:
        compiled, reference = run_both(path)
    assert fired == [3, 3]
    assert_same(compiled, reference)
    assert compiled[3].startswith("component 'ref' failed at t = 0.02")
    assert f"fmi3DoStep returned {words}" in compiled[3]


# ---- which loop runs, and progress --------------------------------------------------------
class OwnJacobi(Stepper):
    def step(self, k: int) -> None:
        super().step(k)


def run_stepper(path: Path, cls: type[Stepper] = Stepper, **kw: Any) -> tuple[Stepper, Any]:
    wiring = check_scenario(path)
    system = build_system(wiring)
    stepper = cls(system, **kw)
    stepper.attach(Recorder(system, stepper.n_steps, 1, keep=True))
    try:
        stepper.initialise()
        stepper.advance()
        stepper.recorder.close()
        return stepper, stepper.recorder.array()
    finally:
        system.free()


def test_the_compiled_loop_runs_by_default_and_only_then(tmp_path, mocks):
    path = cycle_chain(tmp_path, mocks, "jacobi")
    default, data = run_stepper(path)
    assert default.uses_compiled_loop()
    assert default.loop_source.startswith("def loop(k0, k1):")
    for stepper, other in (run_stepper(path, compiled=False),
                           run_stepper(path, OwnJacobi)):
        assert not stepper.uses_compiled_loop() and stepper.loop_source == ""
        assert other.tobytes() == data.tobytes()
    assert not OwnJacobi(build_system(check_scenario(path))).uses_compiled_loop()


def test_a_recorder_given_to_the_constructor_is_attached(tmp_path, mocks):
    system = build_system(check_scenario(cycle_chain(tmp_path, mocks, "jacobi")))
    rec = Recorder(system, 10, 1)
    stepper = Stepper(system, rec)
    assert stepper.recorder is rec and rec.sync == stepper.sync_inputs
    assert Stepper(system).recorder is None  # attach() comes later


@pytest.mark.parametrize("n", [1000, 1030, 150])
@pytest.mark.parametrize("compiled", [True, False])
def test_progress_is_called_every_n_over_200_steps(tmp_path, mocks, n, compiled):
    path = cycle_chain(tmp_path, mocks, "gauss-seidel", stop=n / 1000, step=0.001)
    calls: list[tuple[int, int]] = []
    stepper, _ = run_stepper(path, progress=lambda k, total: calls.append((k, total)),
                             compiled=compiled)
    assert stepper.n_steps == n
    tick = max(1, n // 200)
    assert calls == [(k + 1, n) for k in range(n) if k % tick == 0]


@pytest.mark.parametrize("status", [3, 1])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("every", [1, 3])
def test_a_failing_read_of_a_recorded_variable_is_named(tmp_path, mocks, monkeypatch,
                                                        algorithm, every, status):
    """Recorded variables that are not exchanged outputs (an input, a parameter) are read
    by the recorder's own typed readers: their failure ends the run like any call."""
    from ftcosim.master.fmi2 import Fmi2Slave

    original = Fmi2Slave.typed_readers
    fired: list[int] = []

    def typed_readers(self: Slave, kind: str, vrs: list[int]) -> list[Any]:
        readers = original(self, kind, vrs)
        if self.name != "gain":
            return readers
        count = [0]
        out = []
        for fn, args, name, buf, positions in readers:
            def read(*a: Any, _fn: Any = fn) -> int:
                count[0] += 1
                if count[0] == 6:
                    fired.append(6)
                    return status if status > 1 else _fn(*a) or status
                return _fn(*a)
            out.append((read, args, name, buf, positions))
        return out

    monkeypatch.setattr(Fmi2Slave, "typed_readers", typed_readers)
    path = write_chain(tmp_path, mocks, f'stop = 1.0\nstep = 0.1\nalgorithm = "{algorithm}"',
                       f'[record]\nevery = {every}\nvariables = ["gain.y", "gain.k", "gain.u"]\n')
    compiled, reference = run_both(path)
    assert fired == [6, 6]
    assert_same(compiled, reference)
    if status == 1:  # fmi2Warning: the values are good, the run goes on
        assert compiled[3] is None
        return
    assert compiled[3].startswith("component 'gain' failed at t = 0.5")
    assert "fmi2GetReal returned Error" in compiled[3]


def test_the_recorder_needs_the_slaves_bound(tmp_path, mocks):
    system = build_system(check_scenario(cycle_chain(tmp_path, mocks, "jacobi")))
    with pytest.raises(RuntimeError, match="^Recorder.bind: the system's slaves are not "
                                           "bound$"):
        Recorder(system, 10, 1).bind()
