"""Closed-loop runs of the pure models (ftcosim/paper/monolithic.py): short, every mode."""
from __future__ import annotations

import numpy as np
import pytest

from components.controller import controller_model as cm
from ftcosim.paper import monolithic as mono

#: max |e1_i| over t in [1, 2] s (RK4, h = 1 ms) with 50 % margin; measured ffdsc
#: 0.0017 / 0.00049, fdsc 0.0018 / 0.00066, uncompensated 0.0049 / 0.0015, mb 0.018 /
#: 0.0038, pd 0.090 / 0.056.
E1_LATE = {"ffdsc": (0.0026, 0.00075), "fdsc": (0.0027, 0.001),
           "uncompensated": (0.0075, 0.0022), "mb": (0.027, 0.006), "pd": (0.135, 0.085)}


@pytest.mark.parametrize("mode", cm.MODES)
@pytest.mark.parametrize("paper_eq50", [True, False])
def test_each_mode_two_seconds_finite_inside_barrier(mode, paper_eq50) -> None:
    rec = mono.simulate(mode, 2.0, paper_eq50, method="rk4", h=1e-3)
    for key in ("q", "dq", "v", "tau_sd", "e1", "norm_W", "norm_Wtau", "chi"):
        assert np.all(np.isfinite(rec[key])), key
    if mode != "pd":  # the backstepping modes keep |e1| < b1 (PD knows no barrier)
        assert rec["margin"].min() > 0.5
    # (|tau_sd| <= u_M needs no test: tanh saturates by construction.) What the loop does:
    # no fault before t = 5 s, and each mode's tracking over t in [1, 2] s within 1.5 times
    # what it measures (both plant models), so a regression of one mode or joint shows.
    assert np.all(rec["phi"] == 0.0)
    late = np.abs(rec["e1"][rec["t"] >= 1.0]).max(axis=0)
    assert np.all(late < E1_LATE[mode]), (mode, late)


@pytest.mark.parametrize("mode", ["ffdsc", "pd"])
def test_solve_ivp_and_fixed_step_rk4_agree(mode) -> None:
    t = np.linspace(0.0, 2.0, 2001)
    ref = mono.simulate(mode, 2.0, True, t_eval=t, method="solve_ivp", rtol=1e-7, atol=1e-9)
    rk4 = mono.simulate(mode, 2.0, True, t_eval=t, method="rk4")
    np.testing.assert_allclose(rk4["q"], ref["q"], atol=1e-5)
    np.testing.assert_allclose(rk4["v"], ref["v"], atol=1e-2 * np.abs(ref["v"]).max())


def test_fault_window_metric() -> None:
    t = np.linspace(0.0, 20.0, 2001)
    e1 = np.zeros((t.size, 2))
    e1[t == 7.0] = (0.1, -0.2)
    e1[t == 12.0] = (5.0, 5.0)  # outside both windows: ignored
    e1[t == 15.0] = (-0.3, 0.05)
    m = mono.fault_windows_max({"t": t, "e1": e1})
    np.testing.assert_array_equal(m, [[0.3, 0.2], [0.1, 0.2], [0.3, 0.05]])


def test_barrier_reach_in_closed_loop_stays_finite_and_flags() -> None:
    # A barrier far too tight to hold: |e1| crosses it within the first 0.2 s.
    rec = mono.simulate("ffdsc", 0.5, True, method="rk4", h=1e-3,
                        controller_overrides={"b_a": 0.0, "b_inf": 1e-4})
    assert rec["margin"].min() <= 0.0
    assert np.all(np.isfinite(rec["y"]))
