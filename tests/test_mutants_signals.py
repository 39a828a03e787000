"""Table signals whose value column shares its name with the time column (issue 26)."""
from __future__ import annotations

from pathlib import Path

import pytest

from ftcosim.master.signals import make_sources


@pytest.mark.parametrize("params", [{}, {"column": "x"}, {"column": 1}])
def test_a_value_column_named_like_the_time_column_is_the_value(tmp_path: Path,
                                                                params: dict) -> None:
    """Header ``x,x``: the default column, or ``column = "x"``, is the second column (5),
    never the time column itself."""
    path = tmp_path / "t.csv"
    path.write_text("x,x\n0,5\n1,5\n")
    (source,) = make_sources("table", {"file": str(path), **params}, 1)
    assert [source(t) for t in (0.0, 0.5, 1.0, 2.0)] == [5.0] * 4


def test_two_elements_take_the_value_columns_in_order(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("t,t,b\n0,5,7\n1,6,8\n")
    a, b = make_sources("table", {"file": str(path)}, 2)
    assert (a(0.5), b(0.5)) == (5.5, 7.5)
    a, b = make_sources("table", {"file": str(path), "column": "t"}, 2)
    assert (a(0.5), b(0.5)) == (5.5, 5.5)
