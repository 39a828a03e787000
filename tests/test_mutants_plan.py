"""Rules of a step plan that the mutation run found unpinned (issue 26)."""
from __future__ import annotations

from pathlib import Path

import pytest
from fixtures.scenarios import write_chain

from ftcosim.master import check_scenario
from ftcosim.master.algorithms import GaussSeidel
from ftcosim.master.plan import (
    Algorithm,
    At,
    DoStep,
    GetOutputs,
    PlanError,
    Publish,
    Record,
    SetInputs,
)
from ftcosim.master.system import build_system


@pytest.fixture
def chain(tmp_path: Path, mocks: Path):
    return build_system(check_scenario(write_chain(tmp_path, mocks, "stop = 0.2\nstep = 0.1")))


def _plan_of(ops_of, system):
    return type("Broken", (Algorithm,), {"name": "broken",
                                          "ops": lambda self, s: ops_of(s)})().plan(system)


def test_an_algorithm_yielding_record_itself_is_told_plan_appends_it(chain) -> None:
    ops = [*GaussSeidel().ops(chain), Record()]
    with pytest.raises(PlanError, match=r"^algorithm 'broken': Record is appended by plan\(\), "
                                        r"not part of ops\(\)$"):
        _plan_of(lambda s: ops, chain)


def test_outputs_never_read_and_never_published_break_rule_4_first(chain) -> None:
    """gain has an output (y) but neither GetOutputs nor Publish: the first rule broken,
    in the order of the rules, is 4."""
    ops = [op for op in GaussSeidel().ops(chain)
           if not (isinstance(op, (GetOutputs, Publish)) and op.node.name == "gain")]
    with pytest.raises(PlanError) as err:
        _plan_of(lambda s: ops, chain)
    assert str(err.value) == ("algorithm 'broken' breaks rule 4 of a step plan: gain's outputs "
                              "are never read")


def _ops(system):
    return list(GaussSeidel().ops(system))


def _refused(system, ops, rule: int, words: str) -> None:
    with pytest.raises(PlanError) as err:
        _plan_of(lambda s: ops, system)
    assert str(err.value) == f"algorithm 'broken' breaks rule {rule} of a step plan: {words}"


def test_inputs_at_end_belong_between_the_step_and_the_read(chain) -> None:
    n = {node.name: node for node in chain.nodes}
    ops = _ops(chain)
    after_read = ops[:ops.index(GetOutputs(n["int"])) + 1] + [SetInputs(n["int"], At.END)] \
        + ops[ops.index(GetOutputs(n["int"])) + 1:]
    _refused(chain, after_read, 3, "SetInputs(int, END) must come between its DoStep and its "
                                   "GetOutputs")
    before_step = [SetInputs(n["int"], At.END)] + ops
    _refused(chain, before_step, 3, "SetInputs(int, END) must come between its DoStep and its "
                                    "GetOutputs")
    ok = ops[:ops.index(DoStep(n["int"])) + 1] + [SetInputs(n["int"], At.END)] \
        + ops[ops.index(DoStep(n["int"])) + 1:]
    assert len(_plan_of(lambda s: ok, chain)) == len(ok) + 1


def test_inputs_at_start_set_twice_break_rule_2(chain) -> None:
    n = {node.name: node for node in chain.nodes}
    _refused(chain, [SetInputs(n["src"])] + _ops(chain), 2, "SetInputs@START src appears twice")


def test_a_node_without_outputs_has_nothing_to_get(tmp_path: Path, mocks: Path) -> None:
    """gain.y is neither connected nor recorded: gain has no outputs to read."""
    system = build_system(check_scenario(write_chain(
        tmp_path, mocks, "stop = 0.2\nstep = 0.1", '[record]\nvariables = ["int.x"]\n')))
    gain = next(node for node in system.nodes if node.name == "gain")
    assert gain.out_names == []
    ops = _ops(system)
    ops.insert(ops.index(DoStep(gain)) + 1, GetOutputs(gain))
    _refused(system, ops, 4, "gain has no outputs to get")


def test_publishing_early_or_twice_breaks_rule_5(chain) -> None:
    n = {node.name: node for node in chain.nodes}
    _refused(chain, [Publish(n["gain"])] + _ops(chain), 5, "Publish gain before its DoStep")
    _refused(chain, _ops(chain) + [Publish(n["src"])], 5, "Publish src appears twice")


def test_an_algorithm_without_a_name_is_not_registered() -> None:
    from ftcosim.master import algorithms

    before = dict(algorithms.ALGORITHMS)
    with pytest.raises(ValueError, match=r"^Nameless: an algorithm needs a name$"):
        algorithms.register(type("Nameless", (Algorithm,), {}))
    assert algorithms.ALGORITHMS == before
