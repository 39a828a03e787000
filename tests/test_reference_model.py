"""Pure reference model: the sine, its analytic derivatives, and the two routes agree."""
from __future__ import annotations

import math

import numpy as np
import pytest

from components.reference import reference_interface as itf
from components.reference import reference_model as rm

P = rm.ReferenceParams()


@pytest.mark.parametrize("t", [0.0, 0.5, math.pi / 2, 5.0, 13.0, 20.0, -3.0, 1e6])
def test_default_is_sin_cos(t: float) -> None:
    yd, dyd, ddyd = rm.reference(t, P)
    np.testing.assert_allclose(yd, [math.sin(t), math.cos(t)], rtol=0, atol=1e-9 * max(1, t))
    np.testing.assert_allclose(dyd, [math.cos(t), -math.sin(t)], rtol=0, atol=1e-9 * max(1, t))
    np.testing.assert_allclose(ddyd, [-math.sin(t), -math.cos(t)], rtol=0,
                               atol=1e-9 * max(1, t))


# (id, params, t, yd, dyd, ddyd) for one joint, written out by hand
TABLE = [
    ("offset-only", dict(amp=(0.0,), omega=(3.0,), phase=(1.0,), offset=(0.7,)), 2.0,
     0.7, 0.0, 0.0),
    ("zero-crossing", dict(amp=(2.0,), omega=(0.5,), phase=(0.0,), offset=(0.0,)), 0.0,
     0.0, 1.0, 0.0),
    ("peak", dict(amp=(2.0,), omega=(0.5,), phase=(0.0,), offset=(1.0,)), math.pi,
     3.0, 0.0, -0.5),
    ("negative-amp", dict(amp=(-1.0,), omega=(2.0,), phase=(math.pi / 2,), offset=(0.0,)), 0.0,
     -1.0, 0.0, 4.0),
    ("static", dict(amp=(1.0,), omega=(0.0,), phase=(0.3,), offset=(0.0,)), 100.0,
     math.sin(0.3), 0.0, 0.0),
]


@pytest.mark.parametrize("kw, t, yd, dyd, ddyd", [c[1:] for c in TABLE],
                         ids=[c[0] for c in TABLE])
def test_table(kw: dict, t: float, yd: float, dyd: float, ddyd: float) -> None:
    p = rm.ReferenceParams(**kw)
    for route in (rm.reference, rm.reference_scalar):
        got = [float(x[0]) for x in route(t, p)]
        np.testing.assert_allclose(got, [yd, dyd, ddyd], rtol=0, atol=1e-15)


def test_derivatives_match_finite_differences() -> None:
    p = rm.ReferenceParams(amp=(0.8, 1.3), omega=(2.0, 0.7), phase=(0.1, -2.0), offset=(0.2, -1.0))
    t = np.linspace(0.0, 20.0, 201)
    d = 1e-5
    yd_p, dyd_p, _ = rm.reference(t + d, p)
    yd_m, dyd_m, _ = rm.reference(t - d, p)
    _, dyd, ddyd = rm.reference(t, p)
    np.testing.assert_allclose((yd_p - yd_m) / (2 * d), dyd, rtol=0, atol=1e-9)
    np.testing.assert_allclose((dyd_p - dyd_m) / (2 * d), ddyd, rtol=0, atol=1e-9)


def test_array_and_scalar_routes_agree() -> None:
    p = rm.ReferenceParams(amp=(0.8, 1.3), omega=(2.0, 0.7), phase=(0.1, -2.0), offset=(0.2, -1.0))
    t = np.linspace(-5.0, 25.0, 301)
    arrays = rm.reference(t, p)
    assert all(a.shape == (2, t.size) for a in arrays)
    for k, tk in enumerate(t):
        for a, s in zip(arrays, rm.reference_scalar(float(tk), p)):
            np.testing.assert_allclose(a[:, k], s, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("field, value, fragment", [
    ("amp", (math.nan, 1.0), "amp[1] = nan must be finite"),
    ("omega", (1.0, math.inf), "omega[2] = inf must be finite"),
    ("phase", (-math.inf, 0.0), "phase[1] = -inf must be finite"),
    ("offset", (0.0, math.nan), "offset[2] = nan must be finite"),
])
def test_non_finite_parameter_named(field: str, value: tuple, fragment: str) -> None:
    p = rm.ReferenceParams(**{field: value})
    assert p.problems() == [f"parameter {fragment}"]
    with pytest.raises(ValueError):
        p.check()


def test_every_problem_at_once_and_defaults_valid() -> None:
    assert rm.ReferenceParams(amp=(math.nan, math.nan), omega=(1.0,)).problems() == [
        "parameter amp[1] = nan must be finite", "parameter amp[2] = nan must be finite",
        "parameters amp, omega, phase and offset must have one entry per joint"]
    assert P.problems() == []


def test_interface_defaults_equal_model_defaults() -> None:
    rows = {r["name"]: r for r in itf.VARIABLES}
    for name in itf.PARAMS:
        assert tuple(rows[n]["start"] for n in itf.param_names(name)) == getattr(P, name)
