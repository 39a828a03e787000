"""Pure control-law tests (components/controller/controller_model.py), no FMI."""
from __future__ import annotations

import math

import numpy as np
import pytest

from components.actuator import actuator_model as am
from components.controller import controller_interface as itf
from components.controller import controller_model as cm
from components.plant import plant_model as pm

NOMINAL = cm.make_nominal(pm, am, pm.PlantParams(paper_eq50=True), am.ActuatorParams())


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator per test, fixed seed: its draws do not depend on which tests ran first."""
    return np.random.default_rng(7)


def law(mode: str = "ffdsc", **kw) -> cm.ControlLaw:
    return cm.ControlLaw(cm.ControllerParams(mode=mode, **kw), NOMINAL)


def inputs(t: float = 1.3, e1=(0.03, -0.02), de1=(0.1, -0.2), tsd=(4.0, -1.0),
           phi=(-1.6, 0.4)) -> cm.Inputs:
    yd = np.array([math.sin(t), math.cos(t)])
    dyd = np.array([math.cos(t), -math.sin(t)])
    return cm.Inputs(q=yd + np.array(e1), dq=dyd + np.array(de1), yd=yd, dyd=dyd,
                     ddyd=-yd, tau_sd=np.array(tsd), phi=np.array(phi))


def random_state(c: cm.ControlLaw, rng: np.random.Generator, scale: float = 0.1) -> np.ndarray:
    x = c.initial_state(0.0, inputs())
    x[:6] += rng.normal(size=6)
    x[8:] = scale * rng.normal(size=cm.STATE_SIZE - 8)
    return x


# -- PD, Sec. 4.4 -------------------------------------------------------------------------
@pytest.mark.parametrize(("e1", "de1", "expected"), [
    ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ((0.01, 0.0), (0.0, 0.0), (-1.5, 0.0)),
    ((0.0, -0.1), (0.0, 0.0), (0.0, 2.0)),
    ((0.0, 0.0), (0.2, 0.5), (-10.0, -10.0)),
    ((-0.02, 0.03), (0.1, -0.1), (3.0 - 5.0, -0.6 + 2.0)),
])
def test_pd_law_table(e1, de1, expected) -> None:
    c = law("pd")
    u = inputs(e1=e1, de1=de1)
    np.testing.assert_allclose(c.v(1.3, c.initial_state(0.0, u), u), expected, atol=1e-12)
    assert not np.any(c.rhs(1.3, c.initial_state(0.0, u), u))  # PD has no states


# -- mode relations ---------------------------------------------------------------------------
def test_fdsc_is_ffdsc_with_beta2_zero(rng) -> None:
    fd, ff0, ff = law("fdsc"), law("ffdsc", beta2=0.0), law("ffdsc")
    for _ in range(5):
        x, u = random_state(ff, rng), inputs(t=rng.uniform(0.0, 20.0))
        np.testing.assert_array_equal(fd.rhs(2.0, x, u), ff0.rhs(2.0, x, u))
        # beta2 enters through the filter only: W, W_tau, Lambda_hat laws are the same
        d = fd.rhs(2.0, x, u) - ff.rhs(2.0, x, u)
        assert np.all(d[8:] == 0.0) and np.all(d[4:6] == 0.0) and np.any(d[2:4] != 0.0)


def test_uncompensated_keeps_w_tau_zero_and_mb_has_no_networks(rng) -> None:
    x, u = random_state(law(), rng, 0.0), inputs()
    dx = law("uncompensated").rhs(1.0, x, u)
    assert np.all(dx[cm.STATE_LAYOUT["W_tau"]] == 0.0)
    assert np.any(dx[cm.STATE_LAYOUT["W"]] != 0.0)
    dx = law("mb").rhs(1.0, x, u)
    assert np.all(dx[8:] == 0.0) and np.all(dx[4:6] == 0.0)


def test_mb_virtual_control_is_eq23() -> None:
    c, u = law("mb", sgn_width=0.0), inputs()
    s = c.stage12(1.3, c.initial_state(0.0, u), u)
    M, C, G = NOMINAL.mcg(u.q, u.dq)
    e1, e2 = np.array(s["e1"]), np.array(s["e2"])
    b1 = cm.barrier(1.3, c.p)[0]
    expected = (-np.array(c.p.K2) * e2 - e1 / (b1**2 - e1**2) + C @ np.array(s["a1"]) + G
                + M @ np.array(s["da1"]) - np.array(c.p.Lambda_bar) * np.sign(e2) - u.phi)
    np.testing.assert_allclose(s["a2I"], expected, rtol=1e-12)


# -- finite-time filter eq. 37 --------------------------------------------------------------
@pytest.mark.parametrize(("x", "expected"), [
    (0.0, 0.0), (1.0, 1.0), (-1.0, -1.0), (2.0**15, 2.0**11), (-(2.0**15), -(2.0**11)),
    (-1e-300, -(1e-300 ** (11 / 15))),
])
def test_fractional_power_is_the_real_odd_root(x, expected) -> None:
    assert cm.fractional_power(np.array(x), 11, 15) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("offset", [-3.0, -1e-3, 1e-3, 3.0])
def test_filter_moves_towards_its_input_both_signs(offset) -> None:
    c, u = law("ffdsc"), inputs()
    x = c.initial_state(0.0, u)
    a2I = np.array(c.stage12(1.3, x, u)["a2I"])
    x[2:4] = a2I + offset
    da2O = c.rhs(1.3, x, u)[2:4]
    lin = -c.p.alpha2 * offset
    ft = -c.p.beta2 * math.copysign(abs(offset) ** (11 / 15), offset)
    np.testing.assert_allclose(da2O, [lin + ft] * 2, rtol=1e-6)
    assert np.all(np.sign(da2O) == -np.sign(offset))


# -- Lyapunov-style checks ---------------------------------------------------------------------
def test_step1_barrier_derivative_is_eq18() -> None:
    """Along de1 = a1 - dyd + e2 the BLF V1 of eq. 17 has the derivative of eq. 18."""
    p = cm.ControllerParams()
    K1 = np.array(p.K1)
    for t in (0.05, 0.4, 3.0):
        e1 = np.array([0.1, -0.05]) * cm.barrier(t, p)[0]
        e2 = np.array([0.3, -0.7])
        b1, db1, _ = cm.barrier(t, p)
        de1 = -K1 * e1 + e1 * db1 / b1 + e2          # a1 - dyd + e2, eq. 15-16

        def V1(tt, ee):
            bb = cm.barrier(tt, p)[0]
            return 0.5 * np.sum(np.log(bb**2 / (bb**2 - ee**2)))

        h = 1e-6
        fd = (V1(t + h, e1 + h * de1) - V1(t - h, e1 - h * de1)) / (2 * h)
        eq18 = np.sum(-K1 * e1**2 / (b1**2 - e1**2) + e1 * e2 / (b1**2 - e1**2))
        assert fd == pytest.approx(eq18, rel=1e-6)


def test_da1_is_the_time_derivative_of_a1() -> None:
    """The analytic da1 equals d/dt a1 along the motion (x1' = x2, yd analytic)."""
    c = law()
    q0, dq0, ddq = np.array([0.1, 1.2]), np.array([0.8, -0.3]), np.array([0.5, 2.0])

    def at(t):
        q, dq = q0 + dq0 * t + 0.5 * ddq * t * t, dq0 + ddq * t
        yd = np.array([math.sin(t), math.cos(t)])
        dyd = np.array([math.cos(t), -math.sin(t)])
        return c.stage1(t, cm.Inputs(q, dq, yd, dyd, -yd, np.zeros(2), np.zeros(2)))

    for t in (0.02, 0.3, 1.0):
        h = 1e-6
        fd = (np.array(at(t + h)["a1"]) - np.array(at(t - h)["a1"])) / (2 * h)
        np.testing.assert_allclose(at(t)["da1"], fd, rtol=1e-6, atol=1e-8)


def test_weight_updates_are_negative_feedback_on_e2() -> None:
    """eq. 30/31 with +W^T S in eq. 27: d/dt (W^T S) . e2 < 0 (sigma = 0, S frozen)."""
    c, u = law(sigma=(1e-12, 1e-12), sigma_tau=(1e-12, 1e-12)), inputs()
    x = c.initial_state(0.0, u)
    s = c.stage12(1.3, x, u)
    dx = c.rhs(1.3, x, u)
    SS, e2 = s["SS"], np.array(s["e2"])
    dW = dx[cm.STATE_LAYOUT["W"]].reshape(256, 2)
    dWt = dx[cm.STATE_LAYOUT["W_tau"]].reshape(256, 2)
    assert (SS[:, 0] @ dW) @ e2 < 0.0
    assert (SS[:, 1] @ dWt) @ e2 < 0.0
    flipped = law(sign_W=-1.0).rhs(1.3, x, u)[cm.STATE_LAYOUT["W"]].reshape(256, 2)
    assert (SS[:, 0] @ flipped) @ e2 > 0.0


def test_observer_leakage_sign() -> None:
    """eq. 26 with e2 = 0: the corrected sign decays Lambda_hat, the printed one grows it."""
    u = inputs(e1=(0.0, 0.0), de1=(0.0, 0.0))
    u.dq = u.dyd + (np.array(law().stage1(1.3, u)["a1"]) - u.dyd)  # e2 = 0
    for sign, grows in ((-1.0, False), (1.0, True)):
        c = law(leak_sign_d=sign)
        x = c.initial_state(0.0, u)
        x[4:6] = [0.5, -0.5]
        d = c.rhs(1.3, x, u)[4:6]
        assert np.all(np.sign(d * x[4:6]) == (1.0 if grows else -1.0))


def test_observer_constants_satisfy_eq34() -> None:
    p = cm.ControllerParams()
    assert all(dd > 1.0 / gd for dd, gd in zip(p.delta_d, p.Gamma_d))


def test_nussbaum_gain_positive_and_large_on_projection_interval() -> None:
    p = cm.ControllerParams()
    chi = np.linspace(p.chi_min[0], p.chi_max[0], 1001)
    assert np.all(cm.nussbaum(chi) > 7.0)
    assert cm.nussbaum(np.array(p.chi0)) == pytest.approx([4 * math.pi**2] * 2)


# -- network layout -------------------------------------------------------------------------
def test_rbf_centres_are_the_256_corners() -> None:
    mu = cm.rbf_centres(8, 1.0)
    assert mu.shape == (256, 8)
    assert len({tuple(r) for r in mu}) == 256 and set(np.unique(mu)) == {-1.0, 1.0}


def test_activations_are_eq3() -> None:
    c, u = law(), inputs()
    s = c.stage1(1.3, u)
    SS = c.activations(s, u)
    mu = cm.rbf_centres(8, 1.0)
    z = np.concatenate((u.q, u.dq, s["a1"], s["da1"]))
    zt = np.concatenate((u.q, u.dq, s["e1"], u.tau_sd * np.array(c.p.rbf_tau_scale)))
    eta = c.p.rbf_width
    np.testing.assert_allclose(SS[:, 0], np.exp(-np.sum((z - mu) ** 2, 1) / eta**2), rtol=1e-10)
    np.testing.assert_allclose(SS[:, 1], np.exp(-np.sum((zt - mu) ** 2, 1) / eta**2),
                               rtol=1e-10)


# -- barrier reach ------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["ffdsc", "mb"])
def test_barrier_reach_stays_finite_and_flags(mode, rng) -> None:
    c = law(mode)
    t = 3.0
    b1 = cm.barrier(t, c.p)[0]
    for e in (b1, 1.5 * b1, -4.0 * b1):
        u = inputs(t=t, e1=(e, 0.0))
        s = c.stage1(t, u)
        assert s["reached"]
        assert math.isfinite(s["kb"][0]) and np.sign(s["kb"][0]) == np.sign(e)
        assert np.all(np.isfinite(c.rhs(t, random_state(c, rng), u)))
        assert cm.constraint_margin(t, u.q - u.yd, c.p) <= 0.0
    assert cm.constraint_margin(t, np.array([0.0, 0.0]), c.p) == 1.0


def test_parameter_problems_name_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"K2\[2\] = -1\.0 must be > 0"):
        cm.ControllerParams(K2=(1.0, -1.0)).check()
    with pytest.raises(ValueError, match=r"mode = 'foo'"):
        cm.ControllerParams(mode="foo").check()
    with pytest.raises(ValueError, match=r"p = 14\.0 must be an odd integer"):
        cm.ControllerParams(p=14.0).check()
    with pytest.raises(ValueError, match=r"gamma_chi\[1\] = nan must be finite"):
        cm.ControllerParams(gamma_chi=(math.nan, 0.0)).check()
    problems = cm.ControllerParams(K1=(0.0, 0.0), c=-1.0).problems()
    assert len(problems) == 3


# -- interface table agrees with the model ------------------------------------------------------
def test_interface_defaults_equal_model_defaults() -> None:
    p, pp, ap = cm.ControllerParams(), pm.PlantParams(), am.ActuatorParams()
    assert itf.ENUMERATIONS["ControlMode"] == cm.MODES
    for f, (start, _u, _t) in itf.JOINT_PARAMS.items():
        assert tuple(start) == getattr(p, f), f
    for f, (start, _u, _t) in itf.SCALAR_PARAMS.items():
        assert start == getattr(p, f), f
    assert (itf.INTEGER_PARAMS["ft_p"][0], itf.INTEGER_PARAMS["ft_q"][0]) == (p.p, p.q)
    for f, (start, _u, _t) in itf.NOMINAL_PARAMS.items():
        assert start == getattr(pp, f), f
    for f, (start, _u, _t) in itf.ACTUATOR_PARAMS.items():
        assert tuple(start) == getattr(ap, f), f
    covered = {*itf.JOINT_PARAMS, *itf.SCALAR_PARAMS, "mode", "p", "q", "a2O_from_a2I"}
    assert covered == {f.name for f in cm.fields(p)}


def test_freeze_sat_stops_adaptation_of_the_saturated_joint_only(rng) -> None:
    u = inputs(tsd=(12.9, -1.0))  # joint 1 at 99 % of u_M1 = 13
    x = random_state(law(), rng, 0.0)
    dx_off = law().rhs(1.0, x, u)
    dx_on = law(freeze_sat=0.95).rhs(1.0, x, u)
    for key in ("W", "W_tau"):
        off = dx_off[cm.STATE_LAYOUT[key]].reshape(256, 2)
        on = dx_on[cm.STATE_LAYOUT[key]].reshape(256, 2)
        assert np.all(on[:, 0] == 0.0) and np.any(off[:, 0] != 0.0)
        np.testing.assert_array_equal(on[:, 1], off[:, 1])
    np.testing.assert_array_equal(dx_on[:8], dx_off[:8])
