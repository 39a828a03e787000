"""Physics identities of the pure plant model (pinocchio / robotics-toolbox style).

The corrected Euler-Lagrange terms must satisfy them; eq. 50 as printed must visibly fail
the one its C12 typo breaks (Property 2), so the two variants cannot be silently swapped.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from components.plant import plant_model as pm

P = pm.PlantParams()
P_PAPER = pm.PlantParams(paper_eq50=True)
RNG_SEED = 20220423
N_STATES = 50


def random_states(n: int = N_STATES, seed: int = RNG_SEED) -> list[tuple[np.ndarray, ...]]:
    """(q, dq, tau) triples covering every quadrant and velocities up to 5 rad/s."""
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-math.pi, math.pi, 2), rng.uniform(-5.0, 5.0, 2),
             rng.uniform(-10.0, 10.0, 2)) for _ in range(n)]


STATES = random_states()


def mdot_fd(q: np.ndarray, dq: np.ndarray, p: pm.PlantParams, eps: float = 1e-6) -> np.ndarray:
    """dM/dt = d/ds M(q + s dq) at s = 0, by a central difference (error O(eps^2))."""
    return (pm.mass_matrix(q + eps * dq, p) - pm.mass_matrix(q - eps * dq, p)) / (2.0 * eps)


def rk4_free(x0: np.ndarray, p: pm.PlantParams, h: float, n: int,
             u: np.ndarray | None = None) -> np.ndarray:
    """Reference RK4 over numpy arrays (independent of the FMU's list-based rk4_steps)."""
    u = np.zeros(2) if u is None else u
    xs = [x0]
    x = x0
    for k in range(n):
        t = k * h
        k1 = pm.state_derivative(t, x, u, p)
        k2 = pm.state_derivative(t + h / 2, x + h / 2 * k1, u, p)
        k3 = pm.state_derivative(t + h / 2, x + h / 2 * k2, u, p)
        k4 = pm.state_derivative(t + h, x + h * k3, u, p)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("p", [P, P_PAPER], ids=["corrected", "paper_eq50"])
def test_mass_matrix_symmetric_positive_definite(p: pm.PlantParams) -> None:
    for q, _, _ in STATES:
        m = pm.mass_matrix(q, p)
        assert m[0, 1] == m[1, 0]
        assert np.linalg.eigvalsh(m).min() > 0.0


@pytest.mark.parametrize("p", [P, P_PAPER], ids=["corrected", "paper_eq50"])
def test_coriolis_vanishes_at_rest(p: pm.PlantParams) -> None:
    for q, _, _ in STATES:
        np.testing.assert_array_equal(pm.coriolis_matrix(q, np.zeros(2), p), np.zeros((2, 2)))


def test_mdot_equals_c_plus_ct_corrected() -> None:
    # Property 2 in the form dM/dt = C + C^T (equivalent to dM/dt - 2C skew symmetric).
    for q, dq, _ in STATES:
        c = pm.coriolis_matrix(q, dq, P)
        np.testing.assert_allclose(mdot_fd(q, dq, P), c + c.T, rtol=0, atol=1e-9)


def test_mdot_minus_2c_skew_symmetric_corrected() -> None:
    for q, dq, _ in STATES:
        n = mdot_fd(q, dq, P) - 2.0 * pm.coriolis_matrix(q, dq, P)
        np.testing.assert_allclose(n, -n.T, rtol=0, atol=1e-9)


def test_printed_eq50_c12_breaks_property_2() -> None:
    """Eq. 50 as printed gives C12 + C21 = 0, but dM12/dt = -h dq2: off by h dq2."""
    worst = 0.0
    for q, dq, _ in STATES:
        c = pm.coriolis_matrix(q, dq, P_PAPER)
        err = mdot_fd(q, dq, P_PAPER) - (c + c.T)
        # Diagonal entries agree: only C12 is wrong.
        assert abs(err[0, 0]) < 1e-9 and abs(err[1, 1]) < 1e-9
        h = P.m2 * P.l1 * P.lc2 * math.sin(q[1])
        assert err[0, 1] == pytest.approx(-h * dq[1], abs=1e-9)
        worst = max(worst, abs(err[0, 1]))
    assert worst > 0.1  # far outside any finite-difference error


def test_free_motion_conserves_energy_corrected() -> None:
    x0 = np.array([0.0, 1.0, 1.0, 0.0])  # eq. 51
    drift = []
    for h in (1e-3, 5e-4):
        xs = rk4_free(x0, P, h=h, n=round(2.0 / h))
        e = np.array([pm.energy(x[:2], x[2:], P) for x in xs])
        drift.append(float(np.max(np.abs(e - e[0]))))
    # Measured: 4.8e-9 J at h = 1 ms, 3.0e-10 J at 0.5 ms, of E = 1.25 J. The drift is
    # RK4's O(h^4) error, not the model: halving h divides it by ~16.
    assert drift[0] < 1e-8
    assert drift[0] / drift[1] > 12.0


def test_free_motion_printed_c12_does_not_conserve_energy() -> None:
    # g = 0 isolates the C12 typo (the G11 typo would also change the potential energy).
    p = replace(P_PAPER, g=0.0)
    x0 = np.array([0.0, 1.0, 1.0, 2.0])
    xs = rk4_free(x0, p, h=1e-3, n=2000)
    e = np.array([pm.energy(x[:2], x[2:], replace(P, g=0.0)) for x in xs])
    assert np.max(np.abs(e - e[0])) > 1e-3


def test_power_identity_with_torque() -> None:
    """dE/dt = dq^T tau along the motion, by a central difference of E at random states."""
    eps = 1e-6
    for q, dq, tau in STATES:
        ddq = pm.forward_dynamics(q, dq, tau, P)
        de = (pm.energy(q + eps * dq, dq + eps * ddq, P)
              - pm.energy(q - eps * dq, dq - eps * ddq, P)) / (2 * eps)
        assert de == pytest.approx(float(dq @ tau), abs=1e-7)


@pytest.mark.parametrize("p", [P, P_PAPER], ids=["corrected", "paper_eq50"])
def test_forward_dynamics_matches_linear_solve(p: pm.PlantParams) -> None:
    for q, dq, tau in STATES:
        m, c, g = pm.mass_matrix(q, p), pm.coriolis_matrix(q, dq, p), pm.gravity(q, p)
        expected = np.linalg.solve(m, tau - c @ dq - g)
        np.testing.assert_allclose(pm.forward_dynamics(q, dq, tau, p), expected,
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("p", [P, P_PAPER], ids=["corrected", "paper_eq50"])
def test_inverse_dynamics_round_trip(p: pm.PlantParams) -> None:
    for q, dq, tau in STATES:
        ddq = pm.forward_dynamics(q, dq, tau, p)
        np.testing.assert_allclose(pm.inverse_dynamics(q, dq, ddq, p), tau,
                                   rtol=1e-12, atol=1e-11)


def test_state_derivative_layout() -> None:
    q, dq, tau = STATES[0]
    x = np.concatenate([q, dq])
    f = pm.state_derivative(0.0, x, tau, P)
    np.testing.assert_array_equal(f[:2], dq)
    np.testing.assert_array_equal(f[2:], pm.forward_dynamics(q, dq, tau, P))


# -- golden configuration: q = (0, pi/2), dq = (1, 0), Table 1 parameters --------------
# Hand-computed: a = m1 lc1^2 + m2 (l1^2 + lc2^2) + I1 + I2 = 0.06125 + 0.12454625
# + 0.06125 + 0.02042125 = 0.2674675; b = m2 l1 lc2 = 0.0461125;
# d = m2 lc2^2 + I2 = 0.0408425. At q2 = pi/2: M = [[a, d], [d, d]], h = b sin q2 = b.
# C dq = (-h dq2 dq1 - h (dq1 + dq2) dq2, h dq1^2) = (0, b).
# G1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2) = 0.6475 * 9.81 = 6.351975, G2 = 0.
# Printed G11 uses m1 lc2: (0.31 + 0.2975) * 9.81 = 5.959575.
# ddq = M^-1 (-C dq - G): ddq1 = (r1 - r2)/(a - d), ddq2 = (a r2 - d r1)/(d (a - d)),
# with r = (-6.351975, -0.0461125).
GOLD_Q = np.array([0.0, math.pi / 2])
GOLD_DQ = np.array([1.0, 0.0])


def test_golden_configuration() -> None:
    a, b, d = 0.2674675, 0.0461125, 0.0408425
    np.testing.assert_allclose(pm.mass_matrix(GOLD_Q, P), [[a, d], [d, d]], rtol=1e-14,
                               atol=1e-15)
    np.testing.assert_allclose(pm.coriolis_matrix(GOLD_Q, GOLD_DQ, P) @ GOLD_DQ, [0.0, b],
                               rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(pm.gravity(GOLD_Q, P), [6.351975, 0.0], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(pm.gravity(GOLD_Q, P_PAPER), [5.959575, 0.0], rtol=1e-14,
                               atol=1e-14)
    r1, r2 = -6.351975, -0.0461125
    ddq = pm.forward_dynamics(GOLD_Q, GOLD_DQ, np.zeros(2), P)
    np.testing.assert_allclose(ddq, [(r1 - r2) / (a - d), (a * r2 - d * r1) / (d * (a - d))],
                               rtol=1e-12)
    # The same in decimals (exact rational arithmetic on the numbers above, rounded).
    np.testing.assert_allclose(ddq, [-27.825096525096527, 26.69606426703201], rtol=1e-12)


# -- parameter checks ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_check_rejects_non_positive_or_non_finite(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"parameter {name} = {value!r} must be finite"):
        replace(P, **{name: value}).check()


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_check_rejects_non_finite_gravity(value: float) -> None:
    with pytest.raises(ValueError, match=rf"parameter g = {value!r} must be finite"):
        replace(P, g=value).check()


def test_check_accepts_defaults_and_zero_or_negative_gravity() -> None:
    for g in (9.81, 0.0, -9.81):  # g = 0 (horizontal plane) is a valid configuration
        replace(P, g=g).check()
