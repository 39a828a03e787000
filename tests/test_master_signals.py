"""Signal sources (ftcosim.master.signals) on their own: defaults, edges, table files."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from ftcosim.master.signals import Constant, Ramp, Sine, Step, make_sources, read_table


def test_defaults_of_each_kind() -> None:
    (sine,) = make_sources("sine", {"amplitude": 2.0}, 1)
    assert sine(0.0) == 0.0 and sine(math.pi / 2) == pytest.approx(2.0, abs=1e-15)  # omega 1
    assert sine(1.0) == 2.0 * math.sin(1.0)  # no phase, no offset
    (step,) = make_sources("step", {"time": 1.0, "after": 5.0}, 1)
    assert (step(0.5), step(1.0), step(2.0)) == (0.0, 5.0, 5.0)  # before = 0, on at time
    (ramp,) = make_sources("ramp", {"slope": 2.0}, 1)
    assert (ramp(-1.0), ramp(0.0), ramp(3.0)) == (0.0, 0.0, 6.0)  # from 0, offset 0, no stop
    (const,) = make_sources("constant", {"value": -1.5}, 1)
    assert const(123.0) == -1.5 and isinstance(const, Constant)


def test_step_switches_exactly_at_its_time_and_ramp_holds_outside() -> None:
    s = Step(time=0.3, after=1.0, before=-1.0)
    assert s(np.nextafter(0.3, 0.0)) == -1.0 and s(0.3) == 1.0
    r = Ramp(slope=-2.0, start=1.0, offset=0.5, stop=2.0)
    assert (r(0.0), r(1.0), r(1.5), r(2.0), r(9.0)) == (0.5, 0.5, -0.5, -1.5, -1.5)
    assert Sine(1.0, omega=2.0, phase=0.5, offset=3.0)(0.25) == 3.0 + math.sin(1.0)


def test_list_parameters_give_one_source_per_element() -> None:
    a, b = make_sources("step", {"time": [0.1, 0.2], "after": 1.0, "before": [2.0, 3.0]}, 2)
    assert (a(0.15), b(0.15)) == (1.0, 3.0)
    with pytest.raises(ValueError, match="list has 3 entries, the target has 2 elements"):
        make_sources("constant", {"value": [1.0, 2.0, 3.0]}, 2)


def write(tmp_path, text: str):
    path = tmp_path / "t.csv"
    path.write_text(text)
    return path


def test_table_interpolates_and_holds_its_end_values(tmp_path) -> None:
    (src,) = make_sources("table", {"file": str(write(tmp_path, "t,a\n0,1\n1,3\n2,0\n"))}, 1)
    assert [src(t) for t in (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 5.0)] == \
        [1.0, 1.0, 2.0, 3.0, 1.5, 0.0, 0.0]


def test_table_columns_by_name_index_list_or_in_order(tmp_path) -> None:
    path = str(write(tmp_path, "time,a,b,c\n0,1,10,100\n1,2,20,200\n"))
    at1 = [s(1.0) for s in make_sources("table", {"file": path}, 3)]
    assert at1 == [2.0, 20.0, 200.0]  # a vector target takes the columns in order
    assert [s(1.0) for s in make_sources("table", {"file": path}, 1)] == [2.0]  # first
    assert [s(1.0) for s in make_sources("table", {"file": path, "column": "c"}, 2)] == \
        [200.0, 200.0]  # one named column for every element
    assert [s(1.0) for s in make_sources("table", {"file": path, "column": 2}, 1)] == [20.0]
    assert [s(1.0) for s in make_sources("table", {"file": path, "column": ["c", 1]}, 2)] \
        == [200.0, 2.0]
    with pytest.raises(ValueError, match=r"table column index 4 out of range 1\.\.3"):
        make_sources("table", {"file": path, "column": 4}, 1)
    with pytest.raises(ValueError, match=r"table column index 0 out of range 1\.\.3"):
        make_sources("table", {"file": path, "column": 0}, 1)
    with pytest.raises(ValueError, match=r"table column 'time' not in \['a', 'b', 'c'\]"):
        make_sources("table", {"file": path, "column": "time"}, 1)
    with pytest.raises(ValueError, match=r"table column True not in"):
        make_sources("table", {"file": path, "column": True}, 1)  # a bool is no index
    narrow = str(write(tmp_path, "time,a\n0,1\n1,2\n"))
    assert [s(1.0) for s in make_sources("table", {"file": narrow}, 2)] == [2.0, 2.0]


@pytest.mark.parametrize(("text", "message"), [
    ("time,a\n", "needs a header row and at least one data row"),
    ("", "needs a header row and at least one data row"),
    ("time,a\n0,x\n", "non-numeric cell"),
    ("time,a,b\n0,1\n", "every row must have 3 columns"),
    ("time,a\n0,nan\n", "contains NaN or Inf"),
    ("time,a\n0,1\n1,inf\n", "contains NaN or Inf"),
    ("time,a\n0,1\n0,2\n", "time column must be strictly increasing"),
    ("time,a\n1,1\n0,2\n", "time column must be strictly increasing"),
])
def test_bad_tables_are_refused_with_the_reason(tmp_path, text, message) -> None:
    with pytest.raises(ValueError, match=f"table t.csv: {message}"):
        read_table(write(tmp_path, text))


def test_ragged_table_row_is_named_as_such(tmp_path) -> None:
    with pytest.raises(ValueError, match=re.escape(
            "table t.csv: every row must have 2 columns (data row 2 has 3)")):
        read_table(write(tmp_path, "time,a\n0,1\n1,2,3\n"))
    with pytest.raises(ValueError, match=re.escape(
            "table t.csv: every row must have 2 columns (data row 1 has 1)")):
        read_table(write(tmp_path, "time,a\n0\n1,2\n"))


def test_table_with_one_row_and_blank_lines(tmp_path) -> None:
    header, data = read_table(write(tmp_path, "time, a \n\n0,4\n , \n"))
    assert header == ["time", "a"]
    np.testing.assert_array_equal(data, [[0.0, 4.0]])
