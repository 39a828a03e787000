"""Step plans: the rules a plan follows, the plans of the two algorithms, and a new
algorithm added in a few lines running through all three executors bit for bit."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fixtures.scenarios import paper_loop, write_chain

from ftcosim.master import algorithms
from ftcosim.master.algorithms import GaussSeidel, Jacobi, get_algorithm, node_sequence
from ftcosim.master.errors import ScenarioError
from ftcosim.master.plan import (
    Algorithm,
    DoStep,
    GetOutputs,
    PlanError,
    Propagate,
    Publish,
    SetInputs,
)
from ftcosim.master.runner import check_scenario
from ftcosim.master.sampling import Recorder
from ftcosim.master.scenario import load_scenario
from ftcosim.master.stepcontrol import ControlledStepper
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import build_system

#: The chain src -> int -> gain with a signal, events on an input, an output and a
#: parameter: every branch of the exchange (tests/fixtures/scenarios.py).
EXTRA = """
[signals."int.w[1]"]
type = "sine"
amplitude = 0.5
omega = 2.0
[[events]]
target = "int.u"
action = "bias"
value = 2.0
start = 0.2
stop = 0.5
[[events]]
target = "gain.y"
action = "scale"
value = -2.0
start = 0.3
[[events]]
target = "gain.k"
action = "override"
value = 7.0
start = 0.4
stop = 0.8
"""


# ---- a new algorithm: one class each ------------------------------------------------------
class ReverseGaussSeidel(Algorithm):
    """Gauss-Seidel against the dependency order: each FMU steps before its producers."""

    name = "test-reverse-gauss-seidel"

    def ops(self, system):
        for node in reversed(system.order):
            yield from node_sequence(node)


class JacobiTwice(Jacobi):
    """Jacobi passing every output on twice (the second pass finds nothing new)."""

    name = "test-jacobi-twice"

    def ops(self, system):
        yield from super().ops(system)
        yield from (Propagate(node) for node in system.order if node.routes)


@pytest.fixture
def registered() -> Iterator[None]:
    for cls in (ReverseGaussSeidel, JacobiTwice):
        algorithms.register(cls)
    yield
    for cls in (ReverseGaussSeidel, JacobiTwice):
        algorithms.ALGORITHMS.pop(cls.name)


def run(path: Path, executor: str, **overrides: Any) -> np.ndarray:
    """The run's recorded rows through one executor: compiled, interpreted, controlled."""
    system = build_system(check_scenario(path, **overrides))
    if executor == "controlled":
        stepper: Stepper = ControlledStepper(system)
    else:
        stepper = Stepper(system, compiled=executor == "compiled")
    stepper.attach(Recorder(system, stepper.n_steps, 1, keep=True))
    try:
        stepper.initialise()
        stepper.advance()
        assert stepper.uses_compiled_loop() == (executor == "compiled")
        stepper.recorder.close()
        return stepper.recorder.array()
    finally:
        system.free()


def three_ways(path: Path, **overrides: Any) -> np.ndarray:
    compiled, interpreted, controlled = (run(path, e, **overrides)
                                         for e in ("compiled", "interpreted", "controlled"))
    assert compiled.tobytes() == interpreted.tobytes()
    assert compiled.tobytes() == controlled.tobytes()
    return compiled


@pytest.mark.usefixtures("registered")
def test_a_new_algorithm_runs_alike_through_every_executor(tmp_path, mocks):
    path = write_chain(tmp_path, mocks, "stop = 1.0\nstep = 0.1", EXTRA)
    gs = three_ways(path)
    reverse = three_ways(path, algorithm=ReverseGaussSeidel.name)
    # it is really another schedule: int steps before src has delivered u at t_k+1
    assert not np.array_equal(reverse["int.x"], gs["int.x"])
    jacobi = three_ways(path, algorithm="jacobi")
    assert three_ways(path, algorithm=JacobiTwice.name).tobytes() == jacobi.tobytes()


@pytest.mark.usefixtures("registered")
def test_a_new_algorithm_on_the_paper_loop(tmp_path, native_fmus):
    path = paper_loop(tmp_path, native_fmus, lines=["[experiment]", "stop = 0.2",
                                                     f'algorithm = "{ReverseGaussSeidel.name}"'])
    reverse = three_ways(path)
    gs = run(path, "compiled", algorithm="gauss-seidel")
    assert not np.array_equal(reverse["plant.q[1]"], gs["plant.q[1]"])
    assert np.isfinite(reverse.view((float, len(reverse.dtype.names)))).all()


@pytest.mark.usefixtures("registered")
def test_a_scenario_and_the_command_line_name_a_registered_algorithm(tmp_path, mocks):
    path = write_chain(tmp_path, mocks, f'stop = 0.2\nalgorithm = "{JacobiTwice.name}"')
    assert load_scenario(path).experiment.algorithm == JacobiTwice.name
    bad = write_chain(tmp_path, mocks, 'algorithm = "gauss"', name="bad.toml")
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad)
    assert ("[experiment] algorithm = 'gauss' unknown; allowed: gauss-seidel, gs, jacobi, "
            f"{ReverseGaussSeidel.name}, {JacobiTwice.name}") in str(err.value)


def test_an_unknown_algorithm_is_named_with_the_known_ones():
    with pytest.raises(KeyError) as err:
        get_algorithm("seidel")
    assert str(err.value) == "algorithm 'seidel' unknown; allowed: gauss-seidel, gs, jacobi"
    with pytest.raises(ValueError, match="'gs' is taken by GaussSeidel"):
        algorithms.register(type("Other", (Algorithm,), {"name": "gs"}))
    assert algorithms.ALGORITHMS["gs"] is GaussSeidel


# ---- the plans themselves -----------------------------------------------------------------
@pytest.fixture
def chain_system(tmp_path, mocks):
    path = write_chain(tmp_path, mocks, "stop = 0.2\nstep = 0.1", EXTRA)
    return build_system(check_scenario(path))


def test_the_gauss_seidel_plan(chain_system):
    plan = GaussSeidel().plan(chain_system)
    assert plan.describe().splitlines() == [
        "SetInputs src at START", "DoStep src", "GetOutputs src", "Publish src",
        "Propagate src (stepped: src)",
        # the sine drives int.w[1], which an output depends on directly: set at END too
        "SetInputs int at START", "DoStep int", "SetInputs int at END", "GetOutputs int",
        "Publish int", "Propagate int (stepped: int, src)",
        "SetInputs gain at START", "DoStep gain", "GetOutputs gain", "Publish gain",
        "Record"]


def test_the_jacobi_plan(chain_system):
    plan = Jacobi().plan(chain_system)
    assert plan.describe().splitlines() == [
        "SetInputs src at START", "SetInputs int at START", "SetInputs gain at START",
        "DoStep src", "DoStep int", "DoStep gain",
        "GetOutputs src", "SetInputs int at END", "GetOutputs int", "GetOutputs gain",
        "Publish src", "Publish int", "Publish gain",
        "Propagate src (stepped: gain, int, src)", "Propagate int (stepped: gain, int, src)",
        "Record"]


def _broken(ops_of):
    return type("Broken", (Algorithm,), {"name": "broken", "ops": lambda self, s: ops_of(s)})()


def _nodes(system):
    return {n.name: n for n in system.nodes}


@pytest.mark.parametrize("edit, rule, words", [
    (lambda ops, n: [op for op in ops if op.node.name != "gain" or isinstance(op, SetInputs)],
     1, "gain never steps"),
    (lambda ops, n: ops + [DoStep(n["gain"])], 1, "DoStep gain appears twice"),
    (lambda ops, n: [op for op in ops if op != SetInputs(n["int"])], 2,
     "int steps before its inputs are set at START"),
    (lambda ops, n: ops + [SetInputs(n["src"])], 2, "src's inputs at START are set after"),
    (lambda ops, n: [GetOutputs(n["gain"])] + ops, 4, "GetOutputs gain before its DoStep"),
    (lambda ops, n: [op for op in ops if op != GetOutputs(n["gain"])], 5,
     "gain is published before its GetOutputs"),
    (lambda ops, n: [op for op in ops if op != Publish(n["src"])], 5, "src is never published"),
    (lambda ops, n: [op for op in ops if not isinstance(op, Propagate)
                     or op.node.name != "int"], 6, "int's outputs never reach its consumers"),
    (lambda ops, n: ops + [Propagate(n["gain"])], 6, "gain has no consumers"),
    (lambda ops, n: [SetInputs(n["src"]), DoStep(n["src"]), Propagate(n["src"])] + ops[2:], 6,
     "src propagates before its GetOutputs"),
])
def test_a_plan_breaking_a_rule_is_refused_by_name(chain_system, edit, rule, words):
    nodes = _nodes(chain_system)
    base = list(GaussSeidel().ops(chain_system))
    with pytest.raises(PlanError) as err:
        _broken(lambda s: edit(base, nodes)).plan(chain_system)
    assert f"algorithm 'broken' breaks rule {rule} of a step plan" in str(err.value)
    assert words in str(err.value)


def test_publishing_after_propagating_means_no_refresh(chain_system):
    """Where Publish stands decides which consumers a Propagate refreshes."""
    order = chain_system.order

    def late(system):
        yield from (SetInputs(n) for n in order)
        yield from (DoStep(n) for n in order)
        yield from (GetOutputs(n) for n in order if n.out_names)
        yield from (Propagate(n) for n in order if n.routes)
        yield from (Publish(n) for n in order)

    plan = _broken(late).plan(chain_system)
    assert all(op.stepped == frozenset() for op in plan if isinstance(op, Propagate))


def test_check_prints_the_plan(tmp_path, mocks, capsys):
    from ftcosim.cli import main

    path = write_chain(tmp_path, mocks, 'stop = 0.2\nalgorithm = "jacobi"', EXTRA)
    assert main(["check", str(path), "--plan"]) == 0
    out = capsys.readouterr().out.splitlines()
    start = out.index("step plan (jacobi; START = t_k, END = t_k+1):")
    system = build_system(check_scenario(path))
    assert out[start + 1:] == ["  " + line for line in
                               Jacobi().plan(system).describe().splitlines()]
