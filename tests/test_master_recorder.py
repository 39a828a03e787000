"""Result files: the CSV header and every double survive write_csv -> read_csv unchanged."""
from __future__ import annotations

import csv

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftcosim.master.results import read_csv
from ftcosim.master.sinks import write_csv

ODD = ["time", "A[1,2]", 'q"x', "b, c", "tau_sd[1]", "ü ∑", "'single'", " lead", "semi;colon"]


def structured(names: list[str], rows: np.ndarray) -> np.ndarray:
    dtype = np.dtype([(n, "f8") for n in names])
    return np.ascontiguousarray(rows, dtype=float).view(dtype).reshape(-1)


def test_header_with_commas_and_quotes_round_trips(tmp_path) -> None:
    rows = np.array([[0.0, -0.0, 5e-324, 1.7976931348623157e308, 0.1, -1e-300, 2.0**-1074 * 3,
                      np.inf, -np.inf],
                     [1e-3, 1.0 / 3.0, -2.5, np.pi, 1e16 + 1, 123456789.0125, -7.0, 0.5,
                      np.nextafter(1.0, 2.0)]])
    data = structured(ODD, rows)
    path = tmp_path / "odd.csv"
    write_csv(path, data)
    with open(path, newline="", encoding="utf-8") as fh:
        assert next(csv.reader(fh)) == ODD  # any CSV reader sees the same names
    assert path.read_text(encoding="utf-8").splitlines()[0] == ",".join(
        '"' + n.replace('"', '""') + '"' for n in ODD)
    back = read_csv(path)
    assert list(back.dtype.names) == ODD
    assert back.tobytes() == data.tobytes()  # bit for bit, -0.0 and subnormals included


def test_nan_and_empty_results_round_trip(tmp_path) -> None:
    data = structured(["time", "x"], np.array([[0.0, np.nan], [0.1, 1.0]]))
    write_csv(tmp_path / "nan.csv", data)
    back = read_csv(tmp_path / "nan.csv")
    assert np.isnan(back["x"][0]) and back["x"][1] == 1.0
    empty = structured(["time", 'a"b'], np.empty((0, 2)))
    write_csv(tmp_path / "empty.csv", empty)
    assert (tmp_path / "empty.csv").read_text().splitlines() == ['"time","a""b"']


names = st.text(st.characters(exclude_categories=["Cc", "Cs", "Zl", "Zp"]), min_size=1,
                max_size=12)
doubles = st.floats(allow_nan=False, width=64)


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cols=st.lists(names, min_size=1, max_size=6, unique=True),
       data=st.data())
def test_any_names_and_doubles_round_trip(tmp_path, cols: list[str], data) -> None:
    all_names = ["time", *[c for c in cols if c != "time"]]
    n_rows = data.draw(st.integers(1, 4))
    values = np.array([[data.draw(doubles) for _ in all_names] for _ in range(n_rows)])
    arr = structured(all_names, values)
    path = tmp_path / "r.csv"
    write_csv(path, arr)
    back = read_csv(path)
    assert list(back.dtype.names) == all_names
    assert back.tobytes() == arr.tobytes()


def test_json_meta_is_valid_json_whatever_the_values(tmp_path) -> None:
    import json
    from pathlib import Path

    from ftcosim.master.results import write_json

    meta = {"inf": np.inf, "pair": (1, 2.5), "none": None, "path": Path("a/b.fmu"),
            "nested": {3: -np.inf, "ok": [np.nan, True, "s"]}}
    write_json(tmp_path / "m.json", meta)
    text = (tmp_path / "m.json").read_text()
    assert json.loads(text) == {"inf": "inf", "pair": [1, 2.5], "none": None,
                                "path": str(Path("a/b.fmu")),
                                "nested": {"3": "-inf", "ok": ["nan", True, "s"]}}
    assert text.startswith('{\n  "inf": "inf",\n  "pair": [\n    1,') and text.endswith("}\n")
