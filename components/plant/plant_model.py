"""Two-link planar manipulator: Euler-Lagrange dynamics (paper eq. 8, 47-50, Table 1).

Pure functions over numpy arrays, no FMI. ``q`` is measured from the horizontal, so
gravity enters with ``cos q``. Index 0 of every array is joint 1.

``paper_eq50=True`` evaluates eq. 50 exactly as printed, with its two typos:
G11 uses ``m1*lc2`` where the lumped gravity moment of link 1 is ``m1*lc1``, and
C12 uses ``dq1`` where the Christoffel symbols give ``dq1 + dq2``; the printed C12
breaks Property 2 (dM/dt - 2C skew symmetric) and energy conservation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = [
    "PlantParams",
    "mass_matrix",
    "coriolis_matrix",
    "gravity",
    "forward_dynamics",
    "joint_accel",
    "inverse_dynamics",
    "state_derivative",
    "energy",
]


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters (Table 1; lc = l/2, I = m l^2 / 4 as Table 1 gives)."""

    m1: float = 2.00
    m2: float = 0.85
    l1: float = 0.35
    l2: float = 0.31
    lc1: float = 0.175
    lc2: float = 0.155
    I1: float = 0.25 * 2.00 * 0.35**2
    I2: float = 0.25 * 0.85 * 0.31**2
    g: float = 9.81
    paper_eq50: bool = False

    def check(self) -> None:
        """Raise ValueError naming the first parameter that is not finite and positive."""
        for f in fields(self):
            if f.name in ("paper_eq50", "g"):
                continue
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"parameter {f.name} = {value!r} must be finite and > 0")
        if not math.isfinite(self.g):
            raise ValueError(f"parameter g = {self.g!r} must be finite")


def _terms(q2: float, p: PlantParams) -> tuple[float, float, float, float]:
    c2 = math.cos(q2)
    a = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2) + p.I1 + p.I2
    b = p.m2 * p.l1 * p.lc2
    d = p.m2 * p.lc2**2 + p.I2
    return a + 2.0 * b * c2, d + b * c2, d, b


def mass_matrix(q: np.ndarray, p: PlantParams) -> np.ndarray:
    """Inertia matrix M(q) of eq. 50 (identical in the printed and corrected forms)."""
    m11, m12, m22, _ = _terms(float(q[1]), p)
    return np.array([[m11, m12], [m12, m22]])


def coriolis_matrix(q: np.ndarray, dq: np.ndarray, p: PlantParams) -> np.ndarray:
    """Centripetal/Coriolis matrix C(q, dq) with C dq the velocity torques."""
    h = p.m2 * p.l1 * p.lc2 * math.sin(float(q[1]))
    dq1, dq2 = float(dq[0]), float(dq[1])
    c12 = -h * dq1 if p.paper_eq50 else -h * (dq1 + dq2)
    return np.array([[-h * dq2, c12], [h * dq1, 0.0]])


def gravity(q: np.ndarray, p: PlantParams) -> np.ndarray:
    """Gravity torque vector G(q)."""
    q1, q2 = float(q[0]), float(q[1])
    m1_arm = p.lc2 if p.paper_eq50 else p.lc1
    g12 = p.m2 * p.lc2 * p.g * math.cos(q1 + q2)
    return np.array([(p.m1 * m1_arm + p.m2 * p.l1) * p.g * math.cos(q1) + g12, g12])


def joint_accel(q1: float, q2: float, dq1: float, dq2: float, t1: float, t2: float,
                p: PlantParams) -> tuple[float, float]:
    """Scalar closed form of M^-1 (tau - C dq - G): the hot path of every integrator."""
    m11, m12, m22, b = _terms(q2, p)
    h = b * math.sin(q2)
    c12 = dq1 if p.paper_eq50 else dq1 + dq2
    g12 = p.m2 * p.lc2 * p.g * math.cos(q1 + q2)
    m1_arm = p.lc2 if p.paper_eq50 else p.lc1
    g1 = (p.m1 * m1_arm + p.m2 * p.l1) * p.g * math.cos(q1) + g12
    r1 = t1 + h * dq2 * dq1 + h * c12 * dq2 - g1
    r2 = t2 - h * dq1 * dq1 - g12
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


def forward_dynamics(q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                     p: PlantParams) -> np.ndarray:
    """ddq = M(q)^-1 (tau - C(q, dq) dq - G(q)), tau including every external torque."""
    a1, a2 = joint_accel(float(q[0]), float(q[1]), float(dq[0]), float(dq[1]),
                    float(tau[0]), float(tau[1]), p)
    return np.array([a1, a2])


def inverse_dynamics(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                     p: PlantParams) -> np.ndarray:
    """tau = M(q) ddq + C(q, dq) dq + G(q)."""
    return mass_matrix(q, p) @ ddq + coriolis_matrix(q, dq, p) @ dq + gravity(q, p)


def state_derivative(t: float, x: np.ndarray, u: np.ndarray, p: PlantParams) -> np.ndarray:
    """f(t, x, u, p) with x = (q1, q2, dq1, dq2) and u = total joint torque (eq. 10)."""
    a1, a2 = joint_accel(x[0], x[1], x[2], x[3], u[0], u[1], p)
    return np.array([x[2], x[3], a1, a2])


def energy(q: np.ndarray, dq: np.ndarray, p: PlantParams) -> float:
    """Kinetic plus potential energy of the corrected model (zero at q = 0 height)."""
    kinetic = 0.5 * float(dq @ mass_matrix(q, p) @ dq)
    q1, q12 = float(q[0]), float(q[0] + q[1])
    potential = p.g * ((p.m1 * p.lc1 + p.m2 * p.l1) * math.sin(q1) + p.m2 * p.lc2 * math.sin(q12))
    return kinetic + potential
