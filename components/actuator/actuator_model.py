"""Actuator: smooth saturation with asymmetric dead zone (eq. 11-12) and faults (eq. 9, 52).

Pure functions and small classes over numpy arrays, no FMI. Arrays have one entry
per joint.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ActuatorParams",
    "FaultWindow",
    "KINDS",
    "iota",
    "tau_sd",
    "p_sd",
    "check_schedule",
    "paper_schedule",
    "fault_torque",
]

#: Fault kinds, in the order of their FMI enumeration values 1..4.
KINDS = ("abrupt", "incipient", "stuck", "float")

_LN2 = math.log(2.0)


@dataclass(frozen=True)
class ActuatorParams:
    """Per-joint actuator parameters (Section 4.2)."""

    u_M: tuple[float, ...] = (13.0, 10.0)
    k: tuple[float, ...] = (1.0, 1.0)
    r: tuple[float, ...] = (2.0, 3.0)
    zeta_l: tuple[float, ...] = (2.0, 1.0)
    zeta_r: tuple[float, ...] = (10.0, 3.0)

    def check(self) -> None:
        """Raise ValueError naming the first parameter that breaks its rule."""
        for name in ("u_M", "k", "r"):
            for i, value in enumerate(getattr(self, name), start=1):
                if not (math.isfinite(value) and value > 0.0):
                    raise ValueError(f"parameter {name}[{i}] = {value!r} must be finite and > 0")
        for name in ("zeta_l", "zeta_r"):
            for i, value in enumerate(getattr(self, name), start=1):
                if not (math.isfinite(value) and value >= 0.0):
                    raise ValueError(f"parameter {name}[{i}] = {value!r} must be finite and >= 0")


def _logcosh(x: np.ndarray) -> np.ndarray:
    # log(cosh x) without overflow for |x| beyond ~710.
    ax = np.abs(x)
    return ax + np.log1p(np.exp(-2.0 * ax)) - _LN2


def iota(v: np.ndarray, p: ActuatorParams) -> np.ndarray:
    """Smooth asymmetric dead zone of eq. 12: ~k(v - zeta_r) right, ~k(v + zeta_l) left."""
    v = np.asarray(v, dtype=float)
    k, r = np.asarray(p.k), np.asarray(p.r)
    zl, zr = np.asarray(p.zeta_l), np.asarray(p.zeta_r)
    return k * v + k / (2.0 * r) * (_logcosh(r * (v - zr)) - _logcosh(r * (v + zl))) \
        + 0.5 * k * (zl - zr)


def tau_sd(v: np.ndarray, p: ActuatorParams) -> np.ndarray:
    """Healthy actuator torque of eq. 11: u_M tanh(iota(v) / u_M)."""
    u_m = np.asarray(p.u_M)
    return u_m * np.tanh(iota(v, p) / u_m)


def p_sd(v: np.ndarray, p: ActuatorParams) -> np.ndarray:
    """Diagonal of p_SD = d tau_SD / d v (used in eq. 39), analytic."""
    v = np.asarray(v, dtype=float)
    k, r = np.asarray(p.k), np.asarray(p.r)
    zl, zr = np.asarray(p.zeta_l), np.asarray(p.zeta_r)
    u_m = np.asarray(p.u_M)
    diota = k + 0.5 * k * (np.tanh(r * (v - zr)) - np.tanh(r * (v + zl)))
    th = np.tanh(iota(v, p) / u_m)
    return (1.0 - th * th) * diota


@dataclass(frozen=True)
class FaultWindow:
    """One fault window, active on [start, stop) (start inclusive, stop exclusive).

    While active: phi = -D tau_sd + offset + amplitude cos(omega t + phase) (eq. 9, 52),
    for kind ``abrupt``. ``incipient`` scales D and the bias by
    min(1, (t - start) / ramp). ``stuck`` holds tau at its value when the window opens;
    ``float`` delivers zero torque.
    """

    start: float
    stop: float
    D: tuple[float, ...] = (0.0, 0.0)
    offset: tuple[float, ...] = (0.0, 0.0)
    amplitude: tuple[float, ...] = (0.0, 0.0)
    omega: tuple[float, ...] = (0.0, 0.0)
    phase: tuple[float, ...] = (0.0, 0.0)
    kind: str = "abrupt"
    ramp: float = 1.0
    enabled: bool = True

    def active(self, t: float) -> bool:
        return self.enabled and self.start <= t < self.stop

    def scale(self, t: float) -> float:
        if self.kind != "incipient":
            return 1.0
        return min(1.0, max(0.0, (t - self.start) / self.ramp))

    def bias(self, t: float) -> np.ndarray:
        return np.asarray(self.offset) + np.asarray(self.amplitude) * np.cos(
            np.asarray(self.omega) * t + np.asarray(self.phase))


def paper_schedule() -> list[FaultWindow]:
    """Eq. 52: 40 % loss of effectiveness on [5, 10); the same plus (2 cos t, 2) on [13, 18)."""
    return [
        FaultWindow(5.0, 10.0, D=(0.4, 0.4)),
        FaultWindow(13.0, 18.0, D=(0.4, 0.4), offset=(0.0, 2.0), amplitude=(2.0, 0.0),
                    omega=(1.0, 0.0)),
    ]


def check_schedule(windows: list[FaultWindow]) -> list[str]:
    """Every rule the schedule breaks, one message each (empty when valid)."""
    problems: list[str] = []
    for n, w in enumerate(windows, start=1):
        if not w.enabled:
            continue
        name = f"fault[{n}]"
        for attr in ("start", "stop", "ramp"):
            if not math.isfinite(getattr(w, attr)):
                problems.append(f"{name}.{attr} = {getattr(w, attr)!r} must be finite")
        if w.stop < w.start:
            problems.append(f"{name}.stop = {w.stop!r} is before {name}.start = {w.start!r}")
        for j, d in enumerate(w.D, start=1):
            if not (0.0 <= d <= 1.0):
                problems.append(f"{name}.D[{j}] = {d!r} must be in [0, 1]")
        for attr in ("offset", "amplitude", "omega", "phase"):
            for j, value in enumerate(getattr(w, attr), start=1):
                if not math.isfinite(value):
                    problems.append(f"{name}.{attr}[{j}] = {value!r} must be finite")
        if w.kind not in KINDS:
            problems.append(f"{name}.kind = {w.kind!r} must be one of {', '.join(KINDS)}")
        if w.kind == "incipient" and not w.ramp > 0.0:
            problems.append(f"{name}.ramp = {w.ramp!r} must be > 0 for an incipient fault")
    live = sorted(((w.start, w.stop, n) for n, w in enumerate(windows, start=1)
                   if w.enabled and w.stop > w.start))
    for (s1, e1, n1), (s2, _e2, n2) in zip(live, live[1:]):
        if s2 < e1:
            problems.append(f"fault[{n1}] [{s1}, {e1}) overlaps fault[{n2}] starting at {s2}")
    return problems


@dataclass
class FaultState:
    """What a fault needs to remember: the torque latched when a stuck window opened."""

    stuck_window: int = 0
    stuck_tau: list[float] = field(default_factory=lambda: [0.0, 0.0])


def fault_torque(t: float, tsd: np.ndarray, windows: list[FaultWindow],
                 state: FaultState | None = None) -> tuple[np.ndarray, int]:
    """Fault torque phi (eq. 9) at time t and the 1-based index of the active window (0: none).

    ``state`` latches the stuck torque; without it a stuck window holds tau_sd at t.
    """
    tsd = np.asarray(tsd, dtype=float)
    for n, w in enumerate(windows, start=1):
        if not w.active(t):
            continue
        if w.kind == "float":
            return -tsd, n
        if w.kind == "stuck":
            if state is None:
                return np.zeros_like(tsd), n
            if state.stuck_window != n:
                state.stuck_window = n
                state.stuck_tau = [float(x) for x in tsd]
            return np.asarray(state.stuck_tau) - tsd, n
        s = w.scale(t)
        return s * (-np.asarray(w.D) * tsd + w.bias(t)), n
    if state is not None:
        state.stuck_window = 0
    return np.zeros_like(tsd), 0
