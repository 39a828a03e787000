"""benchmarks/mutation/equivalent.txt against today's code: every entry names one mutant.

Seconds: the mutants are only listed (the AST of each module walked), no test runs. An
entry that names no mutant (its line changed or went) or several (its line and neighbours
are not unique) fails here, so a reviewed reason never silently drops out or moves onto
another mutant.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MUTATE = ROOT / "benchmarks" / "mutation" / "mutate.py"


@pytest.fixture(scope="module")
def mutate():
    spec = importlib.util.spec_from_file_location("ftcosim_mutate", MUTATE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


def test_every_entry_names_exactly_one_mutant_of_todays_code(mutate) -> None:
    entries = mutate.load_equivalent()
    modules = sorted(set(mutate.DEFAULT_MODULES) | {e.key[0] for e in entries})
    missing = [m for m in modules if not (ROOT / m).is_file()]
    assert not missing, f"equivalent.txt names modules that do not exist: {missing}"
    mutants, _ = mutate.enumerate_mutants(ROOT, modules)
    found, problems = mutate.match_entries(mutants, entries, modules)
    assert not problems, "\n".join(problems)
    assert len(found) == len(entries)


def test_a_stale_entry_is_refused_with_its_line(mutate, tmp_path: Path) -> None:
    """An entry whose line is gone, and one whose text appears twice with the same
    neighbours, are each named with their line of the list; a good one matches."""
    module = tmp_path / "m.py"
    module.write_text("def f(x):\n    y = x + 1\n    return y\n\n\n"
                      "def g(x):\n    if x:\n        x = 0\n    if x:\n        x = 0\n"
                      "    return x\n")
    mutants, _ = mutate.enumerate_mutants(tmp_path, ["m.py"])
    plus = next(m for m in mutants if m.function == "f" and m.operator == "binop")
    twice = [m for m in mutants if m.function == "g" and m.operator == "if_false"]
    assert len(twice) == 2 and twice[0].context != twice[1].context  # neighbours differ
    gone = mutate.entry_text(plus, "reason").replace("y = x + 1", "y = x + 2")
    listing = tmp_path / "equivalent.txt"
    listing.write_text("# comment\n" + mutate.entry_text(plus, "reason") + "\n" + gone + "\n"
                       + mutate.entry_text(plus, "again") + "\n")
    found, problems = mutate.match_entries(mutants, mutate.load_equivalent(listing), ["m.py"],
                                           listing)
    assert list(found) == [("m.py", plus.index)]
    assert problems[0].startswith("equivalent.txt:3: matches no mutant of today's code: m.py | f")
    assert problems[1].startswith("equivalent.txt:4: names the same mutant as line 2")
    # one function holding the same line with the same neighbours twice: ambiguous
    module.write_text("def h(x):\n    x = x + 1\n    x = x + 1\n    x = x + 1\n"
                      "    x = x + 1\n    return x\n")
    mutants, _ = mutate.enumerate_mutants(tmp_path, ["m.py"])
    middle = [m for m in mutants if m.operator == "binop" and m.line in (3, 4)]
    assert middle[0].context == middle[1].context
    listing.write_text(mutate.entry_text(middle[0], "reason") + "\n")
    _, problems = mutate.match_entries(mutants, mutate.load_equivalent(listing), ["m.py"],
                                       listing)
    assert problems == [f"equivalent.txt:1: matches 2 mutants (lines 3, 4): "
                        f"{mutate.load_equivalent(listing)[0].describe()}"]
    with pytest.raises(SystemExit, match="1 stale entries"):
        mutate.checked_entries(mutants, ["m.py"], listing)
