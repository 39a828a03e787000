"""The ODE solvers of the Model Exchange group where no other test goes (issue 26): state
events under a scipy solver (the root located and stepped past, ScipySolver._past_root),
and ``me_max_step`` reaching both CVode and solve_ivp. Reference FMUs, as in
tests/test_me_master.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_me_master import _ball, ref, reffmus, scenario  # noqa: F401 - reffmus: a fixture

import ftcosim


@pytest.mark.parametrize("solver", ["RK45", "DOP853"])
def test_bouncing_ball_under_a_scipy_solver(tmp_path: Path, reffmus: Path,  # noqa: F811
                                            solver: str) -> None:
    path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.01
me_solver = "{solver}"
me_rtol = 1e-10
me_atol = 1e-10
[components.ball]
fmu = "{ref(reffmus, 2, 'BouncingBall')}"
interface = "me"
""")
    res = ftcosim.run(path)
    t = res["time"]
    h, t4 = _ball(t, 3)  # valid up to the 4th bounce, at 1.84 s
    upto = t < t4
    assert np.abs(res["ball.h"][upto] - h[upto]).max() < 1e-6
    assert res["ball.h"].min() > -1e-6  # every bounce found: the ball never falls through
    assert res.meta["model_exchange"]["ball"]["events"] >= 5  # initial one + 4 bounces


@pytest.mark.parametrize("solver", ["cvode-bdf", "RK45"])
def test_max_step_bounds_the_internal_steps(tmp_path: Path, reffmus: Path,  # noqa: F811
                                            solver: str) -> None:
    def evaluations(max_step: str) -> int:
        path = scenario(tmp_path, f"""
[experiment]
stop = 2.0
step = 0.5
me_solver = "{solver}"
{max_step}
[components.vdp]
fmu = "{ref(reffmus, 2, 'VanDerPol')}"
interface = "me"
""")
        return ftcosim.run(path).meta["model_exchange"]["vdp"]["rhs_evaluations"]

    free, bounded = evaluations(""), evaluations("me_max_step = 1e-3")
    # 2 s in steps of at most 1 ms: at least 2000 steps, each one evaluation or more
    assert bounded >= 2000 > free


def test_a_solver_failure_reads_as_its_message() -> None:
    from ftcosim.master.odesolvers import SolverFailed

    exc = SolverFailed("CV_CONV_FAILURE (-4)", "the corrector failed", 0.25)
    assert str(exc) == "CV_CONV_FAILURE (-4) at t = 0.25 s: the corrector failed"
    assert (exc.flag, exc.message, exc.t) == ("CV_CONV_FAILURE (-4)", "the corrector failed",
                                             0.25)
