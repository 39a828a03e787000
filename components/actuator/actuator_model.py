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
    "FaultState",
    "EDGE_RTOL",
    "iota_scalar",
    "tau_sd_scalar",
    "p_sd_scalar",
    "fault_torque_scalar",
]

#: Fault kinds, in the order of their FMI enumeration values 1..4.
KINDS = ("abrupt", "incipient", "stuck", "float")

_LN2 = math.log(2.0)
# The log-cosh difference of eq. 12 is constant, to within exp(-2 * _REACH) (below double
# precision), once v is more than _REACH / r outside the dead-zone band, so v is clipped
# there inside it: r * v then cannot overflow (v ~ 1e308 gave inf - inf = NaN) and huge v
# does not cancel catastrophically. k * v itself may overflow to inf: tanh(inf) = 1.
_REACH = 40.0

#: Relative tolerance of fault-window edges (see FaultWindow), far above the rounding of
#: t + h (1e-16 relative) and far below any time resolution of interest.
EDGE_RTOL = 1e-12


def _at_or_after(t: float, edge: float) -> bool:
    return t >= edge - EDGE_RTOL * max(1.0, abs(edge))


@dataclass(frozen=True)
class ActuatorParams:
    """Per-joint actuator parameters (Section 4.2)."""

    u_M: tuple[float, ...] = (13.0, 10.0)
    k: tuple[float, ...] = (1.0, 1.0)
    r: tuple[float, ...] = (2.0, 3.0)
    zeta_l: tuple[float, ...] = (2.0, 1.0)
    zeta_r: tuple[float, ...] = (10.0, 3.0)

    def problems(self) -> list[str]:
        """Every rule the parameters break, one message each (empty when valid)."""
        found: list[str] = []
        for name, rule in (("u_M", "> 0"), ("k", "> 0"), ("r", "> 0"),
                           ("zeta_l", ">= 0"), ("zeta_r", ">= 0")):
            for i, value in enumerate(getattr(self, name), start=1):
                ok = math.isfinite(value) and (value > 0.0 if rule == "> 0" else value >= 0.0)
                if not ok:
                    found.append(f"parameter {name}[{i}] = {value!r} must be finite and {rule}")
        return found

    def check(self) -> None:
        """Raise ValueError naming every parameter that breaks its rule."""
        found = self.problems()
        if found:
            raise ValueError("; ".join(found))


def _logcosh(x: np.ndarray) -> np.ndarray:
    # log(cosh x) without overflow for |x| beyond ~710.
    ax = np.abs(x)
    return ax + np.log1p(np.exp(-2.0 * ax)) - _LN2


def iota(v: np.ndarray, p: ActuatorParams) -> np.ndarray:
    """Smooth asymmetric dead zone of eq. 12: ~k(v - zeta_r) right, ~k(v + zeta_l) left."""
    v = np.asarray(v, dtype=float)
    k, r = np.asarray(p.k), np.asarray(p.r)
    zl, zr = np.asarray(p.zeta_l), np.asarray(p.zeta_r)
    vc = np.clip(v, -zl - _REACH / r, zr + _REACH / r)
    return k * v + k / (2.0 * r) * (_logcosh(r * (vc - zr)) - _logcosh(r * (vc + zl))) \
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
    vc = np.clip(v, -zl - _REACH / r, zr + _REACH / r)
    diota = k + 0.5 * k * (np.tanh(r * (vc - zr)) - np.tanh(r * (vc + zl)))
    th = np.tanh(iota(v, p) / u_m)
    return (1.0 - th * th) * diota


@dataclass(frozen=True)
class FaultWindow:
    """One fault window, active on [start, stop) (start inclusive, stop exclusive).

    Edges are compared to within ``EDGE_RTOL * max(1, |edge|)``: a time that far below an
    edge counts as the edge. A master stepping ``doStep(k h, h)`` leaves an FMU at
    ``k h + h``, which can round to one ulp below ``(k + 1) h`` (0.09 + 0.01 <
    0.1): without the tolerance a window would open one step late.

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
        return self.enabled and _at_or_after(t, self.start) and not _at_or_after(t, self.stop)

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
    return problems + _overlaps(windows)


def _overlaps(windows: list[FaultWindow]) -> list[str]:
    # Every pair, not only neighbours in start order: a long window can overlap several.
    problems: list[str] = []
    live = sorted((w.start, w.stop, n) for n, w in enumerate(windows, start=1)
                  if w.enabled and w.stop > w.start)
    for a, (s1, e1, n1) in enumerate(live):
        for s2, _e2, n2 in live[a + 1:]:
            if s2 < e1:
                problems.append(f"fault[{n1}] [{s1!r}, {e1!r}) overlaps fault[{n2}] "
                                f"starting at {s2!r} (enabled windows must not overlap)")
    return problems


@dataclass
class FaultState:
    """What a fault needs to remember: the torque latched when a stuck window opened."""

    stuck_window: int = 0
    stuck_tau: list[float] = field(default_factory=lambda: [0.0, 0.0])


def fault_torque(t: float, tsd: np.ndarray, windows: list[FaultWindow],
                 state: FaultState | None = None,
                 latch: bool = True) -> tuple[np.ndarray, int]:
    """Fault torque phi (eq. 9) at time t and the 1-based index of the active window (0: none).

    ``state`` latches the stuck torque; without it a stuck window holds tau_sd at t. With
    ``latch=False`` the state is only read: a stuck window not yet latched gives phi = 0
    (tau = tau_sd, the value it is about to be held at). The FMU evaluates its outputs
    this way, as often as the master asks, and latches once per communication point in
    doStep, so the held torque does not depend on how many times outputs were read.
    The first active window in index order wins (check_schedule forbids overlaps).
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
                if not latch:
                    return np.zeros_like(tsd), n
                state.stuck_window = n
                state.stuck_tau = [float(x) for x in tsd]
            return np.asarray(state.stuck_tau) - tsd, n
        s = w.scale(t)
        return s * (-np.asarray(w.D) * tsd + w.bias(t)), n
    if state is not None and latch:
        state.stuck_window = 0
    return np.zeros_like(tsd), 0


# -- scalar fast path ------------------------------------------------------------
# The FMU evaluates two joints per call; numpy's per-call overhead on 2-element arrays
# costs more than the arithmetic, so these plain-float twins of iota / tau_sd / p_sd /
# fault_torque serve the FMU hot path. tests/test_actuator_model.py checks them against
# the numpy versions above.

def _logcosh1(x: float) -> float:
    ax = abs(x)
    return ax + math.log1p(math.exp(-2.0 * ax)) - _LN2


def iota_scalar(v: float, k: float, r: float, zeta_l: float, zeta_r: float) -> float:
    """Eq. 12 for one joint, plain floats."""
    vc = min(max(v, -zeta_l - _REACH / r), zeta_r + _REACH / r)
    return (k * v + k / (2.0 * r) * (_logcosh1(r * (vc - zeta_r)) - _logcosh1(r * (vc + zeta_l)))
            + 0.5 * k * (zeta_l - zeta_r))


def tau_sd_scalar(v: float, u_M: float, k: float, r: float, zeta_l: float,
                  zeta_r: float) -> float:
    """Eq. 11 for one joint, plain floats."""
    return u_M * math.tanh(iota_scalar(v, k, r, zeta_l, zeta_r) / u_M)


def p_sd_scalar(v: float, u_M: float, k: float, r: float, zeta_l: float,
                zeta_r: float) -> float:
    """d tau_SD / d v for one joint, plain floats."""
    vc = min(max(v, -zeta_l - _REACH / r), zeta_r + _REACH / r)
    diota = k + 0.5 * k * (math.tanh(r * (vc - zeta_r)) - math.tanh(r * (vc + zeta_l)))
    th = math.tanh(iota_scalar(v, k, r, zeta_l, zeta_r) / u_M)
    return (1.0 - th * th) * diota


def fault_torque_scalar(t: float, tsd: list[float], windows: list[FaultWindow],
                        state: FaultState | None = None,
                        latch: bool = True) -> tuple[list[float], int]:
    """:func:`fault_torque` on a list of plain floats (same semantics, same arguments)."""
    for n, w in enumerate(windows, start=1):
        if not (w.enabled and _at_or_after(t, w.start) and not _at_or_after(t, w.stop)):
            continue
        kind = w.kind
        if kind == "float":
            return [-x for x in tsd], n
        if kind == "stuck":
            if state is None:
                return [0.0 for _ in tsd], n
            if state.stuck_window != n:
                if not latch:
                    return [0.0 for _ in tsd], n
                state.stuck_window = n
                state.stuck_tau = [float(x) for x in tsd]
            return [a - b for a, b in zip(state.stuck_tau, tsd)], n
        s = 1.0 if kind != "incipient" else min(1.0, max(0.0, (t - w.start) / w.ramp))
        cos = math.cos
        return [s * (-d * x + o + a * cos(om * t + ph))
                for x, d, o, a, om, ph in zip(tsd, w.D, w.offset, w.amplitude, w.omega,
                                              w.phase)], n
    if state is not None and latch:
        state.stuck_window = 0
    return [0.0 for _ in tsd], 0
