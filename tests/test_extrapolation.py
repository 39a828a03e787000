"""Input extrapolation: the weights, and Jacobi runs on mock FMUs with analytic results."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ftcosim
from ftcosim.master.errors import ScenarioError
from ftcosim.master.extrapolation import History, weights


@pytest.mark.parametrize("order", [0, 1, 2])
def test_weights_exact_on_polynomials_of_their_order(order: int) -> None:
    # irregular past points (an adaptive history), a step of 3 grid units
    offsets = (-7, -2, 0)[-(order + 1):]
    w_avg, w_end = weights(offsets, 3)
    for degree in range(order + 1):
        coeffs = [0.3, -1.7, 0.45][: degree + 1]

        def f(x: float, c: list[float] = coeffs) -> float:
            return sum(ci * x ** p for p, ci in enumerate(c))

        mean = sum(ci * 3 ** (p + 1) / (p + 1) for p, ci in enumerate(coeffs)) / 3
        values = [f(x) for x in offsets]
        assert math.isclose(sum(w * v for w, v in zip(w_avg, values)), mean,
                            rel_tol=1e-14, abs_tol=1e-14)
        assert math.isclose(sum(w * v for w, v in zip(w_end, values)), f(3),
                            rel_tol=1e-14, abs_tol=1e-14)


def test_weights_of_a_quadratic_miss_a_cubic() -> None:
    # the test above can fail: order 2 is not exact one degree higher
    w_avg, _ = weights((-2, -1, 0), 1)
    values = [x ** 3 for x in (-2, -1, 0)]
    assert abs(sum(w * v for w, v in zip(w_avg, values)) - 0.25) > 0.1


def test_uniform_first_order_weights_are_the_midpoint_rule() -> None:
    assert weights((-1, 0), 1) == ((-0.5, 1.5), (-1.0, 2.0))


def test_history_uses_what_it_has_and_restarts() -> None:
    h = History()
    h.push(0, (1.0,))
    values, w_avg, _ = h.coefficients(2, 0, 1)
    assert values == [(1.0,)] and w_avg == (1.0,)  # one point: a hold
    h.push(2, (3.0,))
    h.push(2, (4.0,))  # republished at the same point: replaced
    h.push(3, (5.0,))
    h.push(4, (6.0,))
    assert [n for n, _ in h.points] == [2, 3, 4]
    h.restart()
    assert list(h.points) == [(4, (6.0,))]


def _scenario(tmp_path: Path, mocks: Path, body: str, name: str = "s.toml",
              int1: str = "", algorithm: str = "jacobi") -> Path:
    path = tmp_path / name
    path.write_text(f"""
[experiment]
stop = 1.0
step = 0.125
algorithm = "{algorithm}"
{body}

[components.src]
fmu = "{mocks / 'Source.fmu'}"
parameters = {{ slope = 2.0, offset = 1.0 }}

[components.int1]
fmu = "{mocks / 'Integrator.fmu'}"
{int1}

[components.int2]
fmu = "{mocks / 'Integrator.fmu'}"

[connections]
"src.y" = "int1.u"
"int1.x" = "int2.u"
""")
    return path


H = 0.125


def test_jacobi_extrapolation_integrates_linear_and_quadratic_inputs_exactly(
        tmp_path: Path, mocks: Path) -> None:
    # src.y = 1 + 2t. int1 integrates it (x += h u) with the step-average of its order-1
    # extrapolation: a hold of y(0) in the first step (one point known), exact from then
    # on, so x1 = t + t^2 - h^2 for t >= h. int2 integrates x1 with order 2: exact once
    # its three points lie on that quadratic (t_1, t_2, t_3: from the fourth step on).
    res = ftcosim.run(_scenario(tmp_path, mocks, "extrapolation = 2"))
    t = res["time"]
    x1 = res["int1.x"]
    assert x1[0] == 0.0 and x1[1] == H
    np.testing.assert_allclose(x1[1:], t[1:] + t[1:] ** 2 - H * H, rtol=0, atol=1e-14)
    a, b = t[3:-1], t[4:]
    integral = (b ** 2 - a ** 2) / 2 + (b ** 3 - a ** 3) / 3 - H * H * (b - a)
    np.testing.assert_allclose(np.diff(res["int2.x"])[3:], integral, rtol=0, atol=1e-14)
    # the step through the point t = 0 (off the quadratic) is not exact: the check bites
    early = np.diff(res["int2.x"])[2]
    assert abs(early - ((t[3] ** 2 - t[2] ** 2) / 2 + (t[3] ** 3 - t[2] ** 3) / 3
                        - H * H * (t[3] - t[2]))) > 1e-6
    sc = res.meta["step_control"]
    assert sc["fmu_do_steps"] == 3 * 8 and sc["accepted_steps"] == 8


def test_zero_order_is_todays_jacobi(tmp_path: Path, mocks: Path) -> None:
    plain = ftcosim.run(_scenario(tmp_path, mocks, "", "a.toml"))
    held = ftcosim.run(_scenario(tmp_path, mocks, "extrapolation = 0", "b.toml",
                                 int1="extrapolation = { u = 0 }"))
    assert "step_control" not in plain.meta and "step_control" in held.meta
    assert plain.data.tobytes() == held.data.tobytes()


def test_per_input_override_and_bad_names(tmp_path: Path, mocks: Path) -> None:
    res = ftcosim.run(_scenario(tmp_path, mocks, "extrapolation = 1", "g.toml",
                                int1="extrapolation = { u = 0 }"))
    # int1.u held (order 0): x1 is the left Riemann sum of 1 + 2t
    t = res["time"]
    np.testing.assert_allclose(res["int1.x"], t + t ** 2 - H * t, rtol=0, atol=1e-14)
    bad = _scenario(tmp_path, mocks, "", "bad.toml", int1="extrapolation = { u = 3 }")
    with pytest.raises(ScenarioError, match=r"bad.toml: \[components.int1\] "
                                            r"extrapolation.u = 3 must be 0, 1 or 2"):
        ftcosim.check_scenario(bad)
    bad = _scenario(tmp_path, mocks, "", "bad2.toml", int1="extrapolation = { w = 1 }")
    with pytest.raises(ScenarioError, match=r"bad2.toml: \[components.int1\] extrapolation.w: "
                                            r"no connection drives 'int1.w'"):
        ftcosim.load_scenario(bad)


def test_gauss_seidel_extrapolates_only_inputs_whose_producer_has_not_stepped(
        tmp_path: Path, mocks: Path) -> None:
    # src -> int1 -> int2 in step order: every producer has stepped when its consumer
    # steps, so nothing is extrapolated and the run is plain Gauss-Seidel, bit for bit
    plain = ftcosim.run(_scenario(tmp_path, mocks, "", "a.toml", algorithm="gauss-seidel"))
    extra = ftcosim.run(_scenario(tmp_path, mocks, "extrapolation = 2", "b.toml",
                                  algorithm="gauss-seidel"))
    assert plain.data.tobytes() == extra.data.tobytes()
    # with the order reversed every input lags (int2 steps before int1, int1 before src):
    # then Gauss-Seidel extrapolates them all, as Jacobi does
    order = 'order = ["int2", "int1", "src"]\nextrapolation = 2'
    rev = ftcosim.run(_scenario(tmp_path, mocks, order, "c.toml", algorithm="gauss-seidel"))
    jac = ftcosim.run(_scenario(tmp_path, mocks, "extrapolation = 2", "d.toml"))
    assert rev.data.tobytes() == jac.data.tobytes()
