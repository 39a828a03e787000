"""Pure actuator model: eq. 11-12 from tables with the edges, eq. 9 / 52 fault windows.

Expected values come from the asymptotes of eq. 12, not from the code: with
lc(x) = log cosh x = |x| - ln 2 + O(exp(-2|x|)),
  - inside the band [-zeta_l, zeta_r], far from both edges, iota = O(exp(-2 r d));
  - at v = zeta_r, iota = k ln 2 / (2 r) (and -k ln 2 / (2 r) at v = -zeta_l), up to
    exp(-2 r (zeta_l + zeta_r)) (1e-21 for joint 1, 4e-11 for joint 2);
  - right of the band iota = k (v - zeta_r), left of it k (v + zeta_l), up to exp(-2 r d);
  - iota is odd about the band centre (zeta_r - zeta_l) / 2.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from components.actuator import actuator_interface as itf
from components.actuator import actuator_model as am

# Section 4.2: u_M (13, 10), k (1, 1), r (2, 3), zeta_l (2, 1), zeta_r (10, 3)
P = am.ActuatorParams()
LN2 = math.log(2.0)


def joint(j: int, p: am.ActuatorParams = P) -> tuple[float, ...]:
    """(u_M, k, r, zeta_l, zeta_r) of joint j (1-based)."""
    return p.u_M[j - 1], p.k[j - 1], p.r[j - 1], p.zeta_l[j - 1], p.zeta_r[j - 1]


def tsd_joint(j: int, v: float, p: am.ActuatorParams = P) -> float:
    """numpy tau_sd of joint j alone, the other joint held at 0."""
    vv = np.zeros(2)
    vv[j - 1] = v
    return float(am.tau_sd(vv, p)[j - 1])


def sat(j: int, iota: float) -> float:
    u_m = P.u_M[j - 1]
    return u_m * math.tanh(iota / u_m)


# (id, joint, v, expected tau_sd, atol)
TAU_SD_TABLE = [
    # inside the band: joint 1 band [-2, 10], joint 2 band [-1, 3]
    ("j1-centre", 1, 4.0, 0.0, 1e-15),
    ("j1-zero", 1, 0.0, sat(1, -0.25 * math.log1p(math.exp(-8.0))), 1e-12),
    ("j2-centre", 2, 1.0, 0.0, 1e-15),
    # band edges
    ("j1-right-edge", 1, 10.0, sat(1, LN2 / 4.0), 1e-12),
    ("j1-left-edge", 1, -2.0, sat(1, -LN2 / 4.0), 1e-12),
    ("j2-right-edge", 2, 3.0, sat(2, LN2 / 6.0), 1e-10),
    ("j2-left-edge", 2, -1.0, sat(2, -LN2 / 6.0), 1e-10),
    # far right ~ k (v - zeta_r), far left ~ k (v + zeta_l), before saturation bites
    ("j1-right", 1, 15.0, sat(1, 5.0), 1e-8),
    ("j1-left", 1, -7.0, sat(1, -5.0), 1e-8),
    ("j2-right", 2, 7.0, sat(2, 4.0), 1e-8),
    ("j2-left", 2, -5.0, sat(2, -4.0), 1e-8),
    # saturation to +-u_M
    ("j1-sat-right", 1, 1e3, 13.0, 1e-12),
    ("j1-sat-left", 1, -1e3, -13.0, 1e-12),
    ("j2-sat-right", 2, 1e3, 10.0, 1e-12),
    ("j2-sat-left", 2, -1e3, -10.0, 1e-12),
    # very large |v|: no overflow in cosh, exact bound
    ("j1-huge", 1, 1e300, 13.0, 0.0),
    ("j1-huge-neg", 1, -1e300, -13.0, 0.0),
    ("j2-max", 2, 1.7e308, 10.0, 0.0),
]


@pytest.mark.parametrize("j, v, expected, atol", [c[1:] for c in TAU_SD_TABLE],
                         ids=[c[0] for c in TAU_SD_TABLE])
def test_tau_sd_table(j: int, v: float, expected: float, atol: float) -> None:
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # underflow is fine
        got = tsd_joint(j, v)
    fast = am.tau_sd_scalar(v, *joint(j))
    assert math.isfinite(got) and math.isfinite(fast)
    assert abs(got - expected) <= atol, (got, expected)
    assert abs(fast - expected) <= atol, (fast, expected)


def test_dead_zone_is_asymmetric() -> None:
    # Joint 1 band [-2, 10]: v = 5 is inside it, v = -5 is 3 past its left edge.
    assert abs(tsd_joint(1, 5.0)) < 1e-6
    assert tsd_joint(1, -5.0) == pytest.approx(sat(1, -3.0), abs=1e-5)


@pytest.mark.parametrize("j", [1, 2])
def test_iota_is_odd_about_band_centre(j: int) -> None:
    c = 0.5 * (P.zeta_r[j - 1] - P.zeta_l[j - 1])
    x = np.linspace(0.0, 30.0, 301)
    v = np.zeros((2, x.size))
    v[j - 1] = c + x
    right = am.iota(v.T, P)[:, j - 1]
    v[j - 1] = c - x
    left = am.iota(v.T, P)[:, j - 1]
    np.testing.assert_allclose(right, -left, rtol=0, atol=1e-12)


@pytest.mark.parametrize("j", [1, 2])
def test_p_sd_matches_central_differences(j: int) -> None:
    grid = np.concatenate([np.linspace(-40.0, 40.0, 801), [-P.zeta_l[j - 1], P.zeta_r[j - 1]]])
    d = 1e-6
    for v in grid:
        fd = (tsd_joint(j, v + d) - tsd_joint(j, v - d)) / (2.0 * d)
        vv = np.zeros(2)
        vv[j - 1] = v
        exact = float(am.p_sd(vv, P)[j - 1])
        assert abs(exact - fd) <= 1e-8 + 1e-7 * abs(fd), (v, exact, fd)
        assert am.p_sd_scalar(v, *joint(j)) == pytest.approx(exact, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("v", [1e300, -1e300, 1.7e308, -1.7e308])
def test_p_sd_finite_for_huge_v(v: float) -> None:
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        slope = am.p_sd(np.array([v, v]), P)
    assert np.all(np.isfinite(slope)) and np.all(slope == 0.0)


def test_tau_sd_is_increasing() -> None:
    v = np.linspace(-50.0, 50.0, 2001)
    vv = np.stack([v, v], axis=1)
    assert np.all(am.p_sd(vv, P) > 0.0)
    assert np.all(np.diff(am.tau_sd(vv, P), axis=0) >= 0.0)


def test_scalar_twins_match_numpy() -> None:
    p = am.ActuatorParams(u_M=(7.0, 3.0), k=(1.5, 0.5), r=(0.7, 5.0), zeta_l=(0.0, 4.0),
                          zeta_r=(2.5, 0.5))
    for v in np.linspace(-30.0, 30.0, 601):
        vv = np.array([v, -0.5 * v])
        i_np, t_np, p_np = am.iota(vv, p), am.tau_sd(vv, p), am.p_sd(vv, p)
        for j in (1, 2):
            args = joint(j, p)
            assert am.iota_scalar(vv[j - 1], *args[1:]) == pytest.approx(i_np[j - 1], rel=1e-13,
                                                                          abs=1e-13)
            assert am.tau_sd_scalar(vv[j - 1], *args) == pytest.approx(t_np[j - 1], rel=1e-13,
                                                                        abs=1e-13)
            assert am.p_sd_scalar(vv[j - 1], *args) == pytest.approx(p_np[j - 1], rel=1e-13,
                                                                      abs=1e-15)


# (id, field, value, message fragment)
BAD_PARAMS = [
    ("u_M-zero", "u_M", (0.0, 10.0), "u_M[1] = 0.0 must be finite and > 0"),
    ("k-negative", "k", (1.0, -1.0), "k[2] = -1.0 must be finite and > 0"),
    ("r-nan", "r", (math.nan, 3.0), "r[1] = nan must be finite and > 0"),
    ("zeta_l-negative", "zeta_l", (-0.1, 1.0), "zeta_l[1] = -0.1 must be finite and >= 0"),
    ("zeta_r-inf", "zeta_r", (10.0, math.inf), "zeta_r[2] = inf must be finite and >= 0"),
]


@pytest.mark.parametrize("field, value, fragment", [c[1:] for c in BAD_PARAMS],
                         ids=[c[0] for c in BAD_PARAMS])
def test_bad_actuator_parameter_named(field: str, value: tuple, fragment: str) -> None:
    p = am.ActuatorParams(**{field: value})
    assert p.problems() == [f"parameter {fragment}"]
    with pytest.raises(ValueError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        p.check()


def test_every_bad_actuator_parameter_reported_at_once() -> None:
    p = am.ActuatorParams(u_M=(0.0, 10.0), r=(2.0, -3.0), zeta_l=(-1.0, 1.0))
    assert len(p.problems()) == 3
    assert P.problems() == []


# -- faults (eq. 9, 52) -------------------------------------------------------------
TSD = np.array([3.0, -2.0])


def phi_at(t: float, windows: list[am.FaultWindow], tsd: np.ndarray = TSD) -> tuple:
    phi, n = am.fault_torque(t, tsd, windows)
    return tuple(float(x) for x in phi), n


# (id, t, expected phi, expected window) for the paper schedule (eq. 52)
PAPER_TABLE = [
    ("before", 4.999, (0.0, 0.0), 0),
    ("w1-start-inclusive", 5.0, (-1.2, 0.8), 1),
    ("w1-inside", 7.5, (-1.2, 0.8), 1),
    ("w1-last", 9.999, (-1.2, 0.8), 1),
    ("w1-stop-exclusive", 10.0, (0.0, 0.0), 0),
    ("between", 12.0, (0.0, 0.0), 0),
    ("w2-start", 13.0, (-1.2 + 2.0 * math.cos(13.0), 0.8 + 2.0), 2),
    ("w2-D-and-bias", 15.0, (-1.2 + 2.0 * math.cos(15.0), 0.8 + 2.0), 2),
    ("w2-stop-exclusive", 18.0, (0.0, 0.0), 0),
    ("after", 25.0, (0.0, 0.0), 0),
]


@pytest.mark.parametrize("t, expected, window", [c[1:] for c in PAPER_TABLE],
                         ids=[c[0] for c in PAPER_TABLE])
def test_paper_schedule(t: float, expected: tuple, window: int) -> None:
    phi, n = phi_at(t, am.paper_schedule())
    assert n == window
    np.testing.assert_allclose(phi, expected, rtol=0, atol=1e-15)
    fast, n_fast = am.fault_torque_scalar(t, list(TSD), am.paper_schedule())
    assert n_fast == window
    np.testing.assert_allclose(fast, expected, rtol=0, atol=1e-15)


INCIPIENT = [am.FaultWindow(1.0, 5.0, D=(0.5, 0.25), offset=(1.0, -2.0), kind="incipient",
                            ramp=2.0)]
FULL = (-0.5 * 3.0 + 1.0, 0.25 * 2.0 - 2.0)


@pytest.mark.parametrize("t, scale", [(0.999, None), (1.0, 0.0), (1.5, 0.25), (2.0, 0.5),
                                      (3.0, 1.0), (4.0, 1.0), (5.0, None)],
                         ids=["before", "start", "quarter", "mid-ramp", "ramp-end", "after-ramp",
                              "stop"])
def test_incipient_ramps_in(t: float, scale: float | None) -> None:
    phi, n = phi_at(t, INCIPIENT)
    if scale is None:
        assert (phi, n) == ((0.0, 0.0), 0)
    else:
        assert n == 1
        np.testing.assert_allclose(phi, [scale * x for x in FULL], rtol=0, atol=1e-15)


def test_stuck_holds_latched_torque() -> None:
    windows = [am.FaultWindow(1.0, 3.0, kind="stuck")]
    state = am.FaultState()
    # Opening point: tau = tau_sd, and that value is latched.
    phi, n = am.fault_torque(1.0, TSD, windows, state)
    assert (n, list(phi)) == (1, [0.0, 0.0])
    assert state.stuck_window == 1 and state.stuck_tau == [3.0, -2.0]
    for t, tsd in ((1.5, [5.0, 1.0]), (2.999, [-9.0, 0.0])):
        phi, n = am.fault_torque(t, np.array(tsd), windows, state)
        assert n == 1
        np.testing.assert_array_equal(np.array(tsd) + phi, [3.0, -2.0])  # tau held
    phi, n = am.fault_torque(3.0, np.array([5.0, 1.0]), windows, state)
    assert (n, list(phi), state.stuck_window) == (0, [0.0, 0.0], 0)


def test_stuck_read_only_does_not_latch() -> None:
    windows = [am.FaultWindow(1.0, 3.0, kind="stuck")]
    state = am.FaultState()
    for tsd in ([5.0, 1.0], [6.0, 2.0]):  # a master reading twice at the opening point
        phi, n = am.fault_torque(1.0, np.array(tsd), windows, state, latch=False)
        assert (n, list(phi)) == (1, [0.0, 0.0])
        fast, n = am.fault_torque_scalar(1.0, tsd, windows, state, latch=False)
        assert (n, fast) == (1, [0.0, 0.0])
    assert state.stuck_window == 0
    am.fault_torque_scalar(1.0, [6.0, 2.0], windows, state)  # the commit
    assert (state.stuck_window, state.stuck_tau) == (1, [6.0, 2.0])


def test_stuck_without_state_holds_tau_sd_at_t() -> None:
    phi, n = phi_at(2.0, [am.FaultWindow(1.0, 3.0, kind="stuck")])
    assert (phi, n) == ((0.0, 0.0), 1)


def test_float_delivers_zero_torque() -> None:
    windows = [am.FaultWindow(1.0, 3.0, D=(0.4, 0.4), offset=(1.0, 1.0), kind="float")]
    phi, n = am.fault_torque(2.0, TSD, windows)
    assert n == 1
    np.testing.assert_array_equal(TSD + phi, [0.0, 0.0])


def test_disabled_window_never_acts() -> None:
    w = am.FaultWindow(0.0, 10.0, D=(1.0, 1.0), enabled=False)
    assert phi_at(5.0, [w]) == ((0.0, 0.0), 0)


def test_scalar_fault_torque_matches_numpy() -> None:
    windows = [am.FaultWindow(0.5, 1.0, D=(0.2, 0.9), offset=(0.5, -0.5), amplitude=(1.0, 2.0),
                              omega=(3.0, 0.5), phase=(0.1, -1.0), kind="incipient", ramp=0.3),
               am.FaultWindow(1.0, 1.5, kind="stuck"),
               am.FaultWindow(2.0, 2.5, kind="float"),
               am.FaultWindow(3.0, 3.5, D=(0.4, 0.4), offset=(0.0, 2.0), amplitude=(2.0, 0.0),
                              omega=(1.0, 0.0))]
    s_np, s_fast = am.FaultState(), am.FaultState()
    for k in range(400):
        t = 0.01 * k
        tsd = np.array([3.0 * math.sin(t), 2.0 * math.cos(3 * t)])
        phi, n = am.fault_torque(t, tsd, windows, s_np)
        fast, n_fast = am.fault_torque_scalar(t, list(tsd), windows, s_fast)
        assert n_fast == n
        np.testing.assert_allclose(fast, phi, rtol=1e-14, atol=1e-15)
        assert (s_fast.stuck_window, s_fast.stuck_tau) == (s_np.stuck_window, s_np.stuck_tau)


# -- check_schedule ------------------------------------------------------------------
W = am.FaultWindow
# (id, windows, expected message fragments, in order)
BAD_SCHEDULES = [
    ("stop-before-start", [W(5.0, 4.0)], ["fault[1].stop = 4.0 is before fault[1].start = 5.0"]),
    ("D-above-1", [W(0.0, 1.0, D=(1.5, 0.0))], ["fault[1].D[1] = 1.5 must be in [0, 1]"]),
    ("D-negative", [W(0.0, 1.0), W(2.0, 3.0, D=(0.0, -0.1))],
     ["fault[2].D[2] = -0.1 must be in [0, 1]"]),
    ("D-nan", [W(0.0, 1.0, D=(math.nan, 0.0))], ["fault[1].D[1] = nan must be in [0, 1]"]),
    ("start-nan", [W(math.nan, 1.0)], ["fault[1].start = nan must be finite"]),
    ("omega-inf", [W(0.0, 1.0, omega=(0.0, math.inf))], ["fault[1].omega[2] = inf must be finite"]),
    ("ramp-zero-incipient", [W(0.0, 1.0, kind="incipient", ramp=0.0)],
     ["fault[1].ramp = 0.0 must be > 0 for an incipient fault"]),
    ("unknown-kind", [W(0.0, 1.0, kind="jammed")], ["fault[1].kind = 'jammed' must be one of"]),
    ("overlap", [W(5.0, 10.0), W(9.0, 12.0)],
     ["fault[1] [5.0, 10.0) overlaps fault[2] starting at 9.0"]),
    ("overlap-long-window", [W(0.0, 100.0), W(10.0, 20.0), W(30.0, 40.0)],
     ["fault[1] [0.0, 100.0) overlaps fault[2]", "fault[1] [0.0, 100.0) overlaps fault[3]"]),
    ("all-at-once", [W(5.0, 4.0, D=(2.0, 0.0)), W(6.0, 8.0), W(7.0, 9.0)],
     ["fault[1].stop = 4.0 is before", "fault[1].D[1] = 2.0", "fault[2] [6.0, 8.0) overlaps"]),
]


@pytest.mark.parametrize("windows, fragments", [c[1:] for c in BAD_SCHEDULES],
                         ids=[c[0] for c in BAD_SCHEDULES])
def test_check_schedule_names_every_problem(windows: list, fragments: list[str]) -> None:
    problems = am.check_schedule(windows)
    assert len(problems) == len(fragments), problems
    for problem, fragment in zip(problems, fragments):
        assert fragment in problem


@pytest.mark.parametrize("windows", [
    am.paper_schedule(),
    [],
    [W(5.0, 10.0), W(10.0, 12.0)],  # touching: stop exclusive, start inclusive
    [W(5.0, 5.0)],  # empty window
    [W(math.nan, -1.0, D=(5.0, 5.0), enabled=False), W(0.0, 1.0)],  # disabled: ignored
    [W(0.0, 1.0, kind="incipient", ramp=0.5), W(1.0, 2.0, kind="stuck"), W(2.0, 3.0, kind="float")],
], ids=["paper", "empty", "touching", "zero-length", "disabled-garbage", "all-kinds"])
def test_valid_schedule_has_no_problems(windows: list) -> None:
    assert am.check_schedule(windows) == []


# -- the FMU interface table agrees with the model ---------------------------------------
def test_interface_defaults_equal_model_defaults() -> None:
    rows = {r["name"]: r for r in itf.VARIABLES}
    for name in itf.ACTUATOR_PARAMS:
        assert tuple(rows[n]["start"] for n in itf.param_names(name)) == getattr(P, name)
    assert itf.ENUMERATIONS["FaultKind"] == am.KINDS
    expected = am.paper_schedule() + [W(0.0, 0.0, enabled=False)] * 2
    for n, w in enumerate(expected, start=1):
        start = {f: rows[itf.window_name(n, f)]["start"] for f in itf.WINDOW_FIELDS}
        assert start == dict(start=w.start, stop=w.stop, enabled=w.enabled,
                             kind=am.KINDS.index(w.kind) + 1, ramp=w.ramp)
        for f in itf.WINDOW_JOINT_FIELDS:
            assert tuple(rows[itf.window_name(n, f, j)]["start"] for j in itf.JOINTS) \
                == getattr(w, f)


def test_huge_v_with_steep_slope_saturates() -> None:
    # k v overflows to inf here; tanh(inf) = 1, so the output is the bound, never NaN.
    p = am.ActuatorParams(k=(2.0, 4.0))
    with np.errstate(over="ignore"):
        got = am.tau_sd(np.array([1.7e308, -1.7e308]), p)
        slope = am.p_sd(np.array([1.7e308, -1.7e308]), p)
    np.testing.assert_array_equal(got, [13.0, -10.0])
    np.testing.assert_array_equal(slope, [0.0, 0.0])
    assert am.tau_sd_scalar(1.7e308, 13.0, 2.0, 2.0, 2.0, 10.0) == 13.0
    assert am.p_sd_scalar(-1.7e308, 10.0, 4.0, 3.0, 1.0, 3.0) == 0.0


@pytest.mark.parametrize("t, window", [
    (0.09 + 0.01, 1),  # 0.09999999999999999: t + h rounded an ulp below the start edge
    (0.1 - 1e-9, 0),  # truly before the start
    (0.1, 1),
    (math.nextafter(0.3, 0.0), 0),  # an ulp below the stop edge counts as the stop
    (0.3 - 1e-9, 1),
], ids=["ulp-below-start", "before-start", "start", "ulp-below-stop", "before-stop"])
def test_window_edges_absorb_rounding_of_t_plus_h(t: float, window: int) -> None:
    windows = [W(0.1, 0.3, D=(0.5, 0.5))]
    assert phi_at(t, windows)[1] == window
    assert am.fault_torque_scalar(t, list(TSD), windows)[1] == window
    assert windows[0].active(t) == bool(window)
