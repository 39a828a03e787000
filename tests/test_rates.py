"""Per-component communication periods: who sees what, when (ftcosim/master/rates.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ftcosim
from ftcosim.master.errors import ScenarioError

H = 0.125


def _scenario(tmp_path: Path, mocks: Path, algorithm: str, period: str = "period = 0.5",
              extra: str = "") -> Path:
    # src: y = t (base rate); slow: integrator x += P u with u held for its period;
    # gain: y = 2 x of the slow integrator (base rate, feedthrough).
    path = tmp_path / f"{algorithm}.toml"
    path.write_text(f"""
[experiment]
stop = 2.0
step = {H}
algorithm = "{algorithm}"
{extra}
[components.src]
fmu = "{mocks / 'Source.fmu'}"
[components.slow]
fmu = "{mocks / 'Integrator.fmu'}"
{period}
[components.gain]
fmu = "{mocks / 'Gain.fmu'}"
[connections]
"src.y" = "slow.u"
"slow.x" = "gain.u"
""")
    return path


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slow_component_holds_inputs_and_outputs(tmp_path: Path, mocks: Path,
                                                 algorithm: str) -> None:
    res = ftcosim.run(_scenario(tmp_path, mocks, algorithm))
    t = res["time"]
    r, period = 4, 4 * H
    k = np.arange(len(t))
    starts = (k // r) * r  # the slow component's last communication point at or before k
    # Its input is sampled once per period: Gauss-Seidel delivers src.y at the end of the
    # base step in which it steps (src steps first), Jacobi at its start.
    seen = (starts + (1 if algorithm == "gauss-seidel" else 0)) * H
    # x at its point n is the sum of P * u over its earlier periods; consumers and the
    # recorder see that value until its next point
    x_at_points = np.concatenate([[0.0], np.cumsum(period * seen[::r])])
    expect_x = x_at_points[k // r]
    np.testing.assert_array_equal(res["slow.x"], expect_x)
    np.testing.assert_array_equal(res["gain.y"], 2.0 * expect_x)
    assert np.array_equal(res["src.y"], t)  # the base-rate producer is not held
    sc = res.meta["step_control"]
    assert sc["periods_s"] == {"src": H, "slow": period, "gain": H}
    assert sc["fmu_do_steps"] == 2 * 16 + 16 // r  # src and gain every step, slow 4 times


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_period_equal_to_step_changes_nothing(tmp_path: Path, mocks: Path,
                                              algorithm: str) -> None:
    plain = ftcosim.run(_scenario(tmp_path, mocks, algorithm, period=""))
    same = ftcosim.run(_scenario(tmp_path, mocks, algorithm, period=f"period = {H}"))
    assert "step_control" not in plain.meta and "step_control" in same.meta
    assert plain.data.tobytes() == same.data.tobytes()


@pytest.mark.parametrize(("period", "extra", "message"), [
    ("period = 0.3", "", "[components.slow] period = 0.3 must be an integer multiple of "
                         "[experiment] step = 0.125 (ratio 2.4)"),
    ("period = -1", "", "[components.slow] period = -1 must be a number > 0 [s]"),
    ("period = 0.5", 'step_control = "adaptive"',
     "[components.slow] period = 0.5: component periods need step_control = \"fixed\""),
])
def test_bad_periods(tmp_path: Path, mocks: Path, period: str, extra: str,
                     message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        ftcosim.load_scenario(_scenario(tmp_path, mocks, "jacobi", period, extra))
    hits = [p for p in err.value.problems if message in p]
    assert len(hits) == 1 and hits[0].startswith("jacobi.toml: ")
