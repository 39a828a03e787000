"""Property-based tests (hypothesis): time grid, event windows, ``extends`` merging, ``--set``.

The examples are derived from each test's name (the conftest profile: derandomize, no
database), so every run checks the same cases, in any test order.
"""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ftcosim.master.errors import ScenarioError
from ftcosim.master.events import Event, to_index
from ftcosim.master.overrides import parse_sets, parse_value
from ftcosim.master.scenario import load_scenario
from ftcosim.master.stepper import Stepper

steps = st.floats(min_value=1e-4, max_value=2.0, allow_nan=False, allow_infinity=False)
starts = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)
counts = st.integers(min_value=0, max_value=100_000)


def n_steps(start: float, stop: float, step: float) -> int:
    """The number of steps the master takes (its Stepper, on a stand-in system)."""
    exp = SimpleNamespace(start=start, stop=stop, step=step, algorithm="jacobi")
    system = SimpleNamespace(wiring=SimpleNamespace(scenario=SimpleNamespace(experiment=exp)))
    return Stepper(system).n_steps  # type: ignore[arg-type]


# ---- time grid ----------------------------------------------------------------------
@given(t0=starts, h=steps, n=counts)
def test_every_grid_point_maps_to_its_index(t0: float, h: float, n: int) -> None:
    assert to_index(t0 + n * h, t0, h) == n


@given(t0=starts, h=steps, t=st.floats(min_value=-1e3, max_value=1e3, allow_nan=False))
def test_index_is_the_first_grid_point_at_or_after_t(t0: float, h: float, t: float) -> None:
    j = to_index(t, t0, h)
    slack = 1e-9 * h + 1e-12 * max(1.0, abs(t), abs(t0))  # the tolerance plus rounding
    assert t0 + j * h >= t - slack
    assert t0 + (j - 1) * h < t + slack


@given(t0=starts, h=steps, n=st.integers(min_value=1, max_value=100_000),
       frac=st.floats(min_value=0.0, max_value=0.999))
def test_grid_ends_at_the_last_point_at_or_before_stop(t0: float, h: float, n: int,
                                                        frac: float) -> None:
    stop = t0 + (n + frac) * h
    assume(stop > t0)
    got = n_steps(t0, stop, h)
    # n steps fit; n + 1 would pass stop (frac < 1 - 1e-9 up to rounding of stop itself)
    assert got == n or (got == n + 1 and frac > 1 - 1e-6)
    assert t0 + got * h <= stop + 1e-6 * h


# ---- event windows ------------------------------------------------------------------
@given(t0=starts, h=steps, a=st.integers(-50, 400), length=st.integers(1, 400),
       da=st.floats(min_value=-0.49, max_value=0.49), db=st.floats(min_value=-0.49, max_value=0.49))
def test_event_is_active_exactly_on_the_points_of_its_window(t0, h, a, length, da, db) -> None:
    """Active at t_j iff t1 <= t_j < t2, for window edges anywhere between grid points."""
    t1, t2 = t0 + (a + da) * h, t0 + (a + length + db) * h
    ev = Event("c", "v", 0, True, "bias", 1.0, to_index(t1, t0, h), to_index(t2, t0, h))
    for j in range(a - 3, a + length + 4):
        tj = t0 + j * h
        inside = t1 <= tj < t2 if min(abs(tj - t1), abs(tj - t2)) > 1e-6 * h else None
        if inside is not None:
            assert ev.active(j) == inside, (j, tj, t1, t2)


@given(x=st.floats(allow_nan=False, allow_infinity=False, width=32),
       value=st.floats(allow_nan=False, allow_infinity=False, width=32),
       action=st.sampled_from(["override", "bias", "scale"]))
def test_event_actions(x: float, value: float, action: str) -> None:
    ev = Event("c", "v", 0, False, action, value, 0, 1)
    want = {"override": value, "bias": x + value, "scale": x * value}[action]
    assert ev.apply(x) == want


# ---- extends ------------------------------------------------------------------------
names = st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True)
scalars = st.one_of(st.integers(-10**6, 10**6), st.booleans(),
                    st.floats(allow_nan=False, allow_infinity=False),
                    st.text(st.characters(codec="ascii", exclude_categories=["Cc"]), max_size=8))
values = st.one_of(scalars, st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=3))
tables = st.dictionaries(names, values, max_size=5)


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def inline(table: dict[str, object]) -> str:
    return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in table.items()) + " }"


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(base=tables, middle=tables, child=tables, base_stop=st.floats(1.0, 100.0),
       child_step=st.one_of(st.none(), st.floats(1e-3, 0.5)))
def test_extends_merges_tables_key_by_key(tmp_path: Path, base, middle, child, base_stop,
                                          child_step) -> None:
    """grandparent <- parent <- child: a parameter table is the union, the nearer file
    winning each key; arrays and scalars replace; untouched keys are inherited."""
    (tmp_path / "sub").mkdir(exist_ok=True)
    (tmp_path / "base.toml").write_text(
        f"[experiment]\nstop = {base_stop!r}\nstep = 0.01\n"
        f'[components.a]\nfmu = "A.fmu"\nparameters = {inline(base)}\n'
        f'[components.b]\nfmu = "B.fmu"\n')
    (tmp_path / "sub" / "middle.toml").write_text(
        f'extends = "../base.toml"\n[components.a]\nparameters = {inline(middle)}\n')
    step = f"[experiment]\nstep = {child_step!r}\n" if child_step is not None else ""
    (tmp_path / "sub" / "child.toml").write_text(
        f'extends = "middle.toml"\n{step}[components.a]\nparameters = {inline(child)}\n')
    s = load_scenario(tmp_path / "sub" / "child.toml")
    assert s.components["a"].parameters == {**base, **middle, **child}
    assert s.components["b"].parameters == {}
    # paths are relative to the file that declares them, not to the child
    assert s.components["a"].fmu == (tmp_path / "A.fmu").resolve()
    assert s.experiment.stop == base_stop
    assert s.experiment.step == (child_step if child_step is not None else 0.01)


# ---- --set --------------------------------------------------------------------------
keys = st.builds(lambda c, v: f"{c}.{v}", names, st.from_regex(r"[a-zA-Z_][\w\[\].]{0,10}",
                                                                fullmatch=True))


@given(key=keys, value=st.one_of(st.integers(-10**9, 10**9), st.booleans(),
                                 st.floats(allow_nan=False),
                                 st.lists(st.integers(-5, 5), max_size=3)),
       pad=st.sampled_from(["", " ", "  "]))
def test_set_parses_toml_values(key: str, value: object, pad: str) -> None:
    assert parse_sets([f"{pad}{key}{pad}={pad}{toml_value(value)}{pad}"]) == {key: value}


@given(key=keys, word=st.from_regex(r"[A-Za-z][A-Za-z0-9_\-=]{0,12}", fullmatch=True))
def test_set_keeps_a_bare_word_as_a_string(key: str, word: str) -> None:
    assume(word not in ("true", "false", "inf", "nan"))
    assert parse_value(word) == word
    assert parse_sets([f"{key}={word}"]) == {key: word}  # '=' inside the value is kept


@given(item=st.text(st.characters(codec="ascii", exclude_categories=["Cc"]), max_size=20))
def test_set_without_key_or_dot_is_refused(item: str) -> None:
    key, eq, _ = item.partition("=")
    assume(not eq or "." not in key)
    with pytest.raises(ScenarioError, match="expected comp.var=value"):
        parse_sets([item])


@given(items=st.lists(st.tuples(keys, st.integers(-100, 100)), max_size=6))
def test_later_set_wins(items: list[tuple[str, int]]) -> None:
    assert parse_sets([f"{k}={v}" for k, v in items]) == dict(items)
