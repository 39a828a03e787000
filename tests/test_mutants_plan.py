"""Rules of a step plan that the mutation run found unpinned (issue 26)."""
from __future__ import annotations

from pathlib import Path

import pytest
from fixtures.scenarios import write_chain

from ftcosim.master import check_scenario
from ftcosim.master.algorithms import GaussSeidel
from ftcosim.master.plan import Algorithm, GetOutputs, PlanError, Publish, Record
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
