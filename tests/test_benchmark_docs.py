"""The benchmark scripts say what they compute, and their report lists every goal they set.

No benchmark runs here (no test depends on the machine's speed): these read the sources.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OVERHEAD = ROOT / "benchmarks" / "master_overhead.py"


def _overhead_minuend(source: str) -> str:
    """The wall time the script subtracts the FMU time from: ``overhead = <name> - fmu``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign) and [ast.unparse(t) for t in node.targets] == \
                ["overhead"] and isinstance(node.value, ast.BinOp):
            return ast.unparse(node.value.left)
    raise AssertionError("no 'overhead = ... - ...' in master_overhead.py")


def test_master_overhead_docstring_names_the_wall_it_uses() -> None:
    source = OVERHEAD.read_text(encoding="utf-8")
    doc = " ".join(ast.get_docstring(ast.parse(source)).split())
    said = re.search(r"master overhead = (.*?) wall time - FMU time", doc)
    assert said, doc
    uses = _overhead_minuend(source)
    assert uses in ("wall", "timed_wall")
    assert said.group(1) == ("plain" if uses == "wall" else "the timed run's")


def test_results_report_every_goal_of_master_overhead() -> None:
    doc = " ".join(ast.get_docstring(ast.parse(OVERHEAD.read_text(encoding="utf-8"))).split())
    assert "the whole 20 s run <= 3 s" in doc  # the goal the script sets
    results = (ROOT / "benchmarks" / "RESULTS.md").read_text(encoding="utf-8")
    assert re.search(r"<= 3 s: (met|not met)", results), "RESULTS.md omits the 3 s goal"
