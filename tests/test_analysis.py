"""Metrics of Table 2 and the feasibility report, on signals with known answers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from components.actuator import actuator_model as am
from components.plant import plant_model as pm
from ftcosim.paper.analysis import (
    PAPER_TABLE2,
    case_metrics,
    recovery_time,
    table2_csv,
    table2_markdown,
    window_max,
)
from ftcosim.paper.feasibility import feasibility, required_torque

T = np.arange(20001) * 1e-3  # t_k = k h


def test_window_max_is_inclusive_and_nan_outside_the_run() -> None:
    e = np.where(np.isclose(T, 10.0), -0.5, 0.01)
    assert window_max(T, e, 5.0, 10.0) == 0.5
    assert window_max(T, e, 10.001, 12.0) == 0.01
    assert math.isnan(window_max(T, e, 30.0, 40.0))


@pytest.mark.parametrize(("excursions", "expected"), [
    ([], 0.0),                               # never leaves the band
    ([(5.0, 5.3)], 0.3),                     # back inside at 5.3 s
    ([(5.0, 5.3), (6.0, 6.5)], 1.5),         # a second excursion counts: settled at 6.5 s
    ([(5.2, 10.0)], math.nan),               # still outside when the window closes
])
def test_recovery_time_is_the_settling_time(excursions, expected) -> None:
    e = np.full_like(T, 0.001)
    for a, b in excursions:
        e[(T >= a - 1e-9) & (T < b - 1e-9)] = 0.05
    got = recovery_time(T, e, 5.0, 10.0)
    if math.isnan(expected):
        assert math.isnan(got)
    else:
        assert got == pytest.approx(expected, abs=1e-9)


def test_case_metrics_and_tables() -> None:
    b1 = 0.8 * np.exp(-5 * T) + 0.2
    e1 = (0.01 * np.sin(T), np.where((T >= 13) & (T <= 18), 0.03, 0.001))
    tau = (np.full_like(T, 6.5), np.full_like(T, -9.0))
    m = case_metrics("ffdsc", T, e1, (b1, b1), tau, (13.0, 10.0))
    assert m.fault_max == (pytest.approx(0.01), 0.03)
    assert m.window_max[0][1] == 0.001 and m.window_max[1][1] == 0.03
    assert m.saturation_ratio == (0.5, 0.9)
    assert m.barrier_ratio[1] == pytest.approx(0.15)
    assert m.rms[0] == pytest.approx(0.01 / math.sqrt(2), rel=0.02)
    md = table2_markdown({"ffdsc": m})
    assert "| F-FDSC | 0.0100 | 0.0460 | 0.22 | 0.0300 | 0.0360 | 0.83 |" in md
    csv = table2_csv({"ffdsc": m}).splitlines()
    assert csv[0].split(",")[:3] == ['"case"', '"mode"', '"e11_max_fault"']
    assert float(csv[1].split(",")[3]) == pytest.approx(PAPER_TABLE2["ffdsc"][0])


def test_required_torque_inverts_the_fault_model() -> None:
    """Feeding tau_sd* through eq. 9 and the disturbance gives the inverse dynamics."""
    t = np.array([1.0, 7.0, 15.0])
    plant = pm.PlantParams()
    windows = am.paper_schedule()
    need = required_torque(t, plant, windows)
    for k, tk in enumerate(t):
        yd = np.array([np.sin(tk), np.cos(tk)])
        dyd = np.array([np.cos(tk), -np.sin(tk)])
        ddyd = -yd
        lam = np.array([0.5 * np.sin(tk) + 1.0, 0.5 * np.cos(tk) + 0.5])
        phi, _ = am.fault_torque(tk, need[k], windows)
        delivered = need[k] + phi + lam
        np.testing.assert_allclose(delivered, pm.inverse_dynamics(yd, dyd, ddyd, plant),
                                   rtol=1e-12, atol=1e-12)


def test_second_fault_window_is_infeasible_only_with_the_corrected_gravity() -> None:
    def window2(eq50: bool):
        return next(r for r in feasibility(pm.PlantParams(paper_eq50=eq50)) if r.t0 == 13.0)

    corrected, printed = window2(False), window2(True)
    assert corrected.ratio[0] > 1.0 and corrected.infeasible_s[0] > 0.1
    assert abs(corrected.t_peak[0] - 5 * math.pi) < 0.1  # where q1 = -1, q2 = -1
    assert printed.ratio[0] < 1.0 and printed.infeasible_s[0] == 0.0
