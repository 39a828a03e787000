"""What torque perfect tracking would need, against what the actuator can give.

Along the reference (q, dq, ddq) = (yd, dyd, ddyd) the plant needs the joint torque
tau* = M ddq + C dq + G (inverse dynamics). The disturbance Lambda adds to the
delivered torque, and a fault of eq. 9 delivers (1 - D) tau_sd + bias, so the healthy
actuator output perfect tracking asks for is

    tau_sd* = (tau* - Lambda - bias) / (1 - D).

The smooth saturation of eq. 11 keeps |tau_sd| < u_M, so wherever |tau_sd*| >= u_M no
controller can track the reference exactly: the error must grow there.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from components.actuator import actuator_model as am
from components.plant import plant_model as pm

__all__ = ["required_torque", "FeasibilityWindow", "feasibility", "feasibility_markdown",
           "paper_reference", "paper_disturbance", "PLANTS"]


def paper_reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """yd = (sin t, cos t) of Section 4.1 and its first two derivatives."""
    s, c = np.sin(t), np.cos(t)
    return np.array([s, c]), np.array([c, -s]), np.array([-s, -c])


def paper_disturbance(t: float) -> np.ndarray:
    """Lambda = (0.5 sin t + 1, 0.5 cos t + 0.5) of Section 4.1."""
    return np.array([0.5 * np.sin(t) + 1.0, 0.5 * np.cos(t) + 0.5])


def required_torque(t: np.ndarray, plant: pm.PlantParams,
                    windows: Sequence[am.FaultWindow],
                    reference: Callable = paper_reference,
                    disturbance: Callable = paper_disturbance) -> np.ndarray:
    """tau_sd* at each time of ``t``, shape (len(t), 2). Stuck and float faults
    deliver no controllable torque: there the entry is +inf."""
    out = np.empty((len(t), 2))
    for k, tk in enumerate(t):
        q, dq, ddq = reference(tk)
        need = pm.inverse_dynamics(q, dq, ddq, plant) - disturbance(tk)
        d, bias = np.zeros(2), np.zeros(2)
        for w in windows:
            if w.active(tk):
                if w.kind in ("stuck", "float"):
                    need = np.full(2, np.inf)
                    break
                s = w.scale(tk)
                d, bias = s * np.asarray(w.D), s * w.bias(tk)
                break
        with np.errstate(divide="ignore"):
            out[k] = (need - bias) / (1.0 - d)
    return out


@dataclass(frozen=True)
class FeasibilityWindow:
    """Peak demand in one time span, per joint."""

    label: str
    t0: float
    t1: float
    peak: tuple[float, float]  # max |tau_sd*| [N.m]
    t_peak: tuple[float, float]
    ratio: tuple[float, float]  # peak / u_M
    infeasible_s: tuple[float, float]  # time with |tau_sd*| >= u_M [s]


def feasibility(plant: pm.PlantParams, u_m: Sequence[float] = (13.0, 10.0),
                windows: Sequence[am.FaultWindow] | None = None, t_end: float = 20.0,
                dt: float = 1e-3) -> list[FeasibilityWindow]:
    """Peak demand before, in and between the fault windows of the schedule."""
    windows = am.paper_schedule() if windows is None else list(windows)
    n = int(round(t_end / dt))
    t = np.arange(n + 1) * dt  # t_k = k dt
    need = required_torque(t, plant, windows)
    edges = sorted({0.0, t_end, *(x for w in windows if w.enabled for x in (w.start, w.stop))})
    out = []
    for a, b in zip(edges, edges[1:]):
        mask = (t >= a) & (t < b)
        if not mask.any():
            continue
        faulty = any(w.active(a) for w in windows)
        seg, ts = np.abs(need[mask]), t[mask]
        idx = np.argmax(seg, axis=0)
        peak = tuple(float(seg[idx[i], i]) for i in range(2))
        out.append(FeasibilityWindow(
            label="fault" if faulty else "healthy", t0=a, t1=b, peak=peak,
            t_peak=tuple(float(ts[idx[i]]) for i in range(2)),
            ratio=tuple(peak[i] / u_m[i] for i in range(2)),
            infeasible_s=tuple(float(np.sum(seg[:, i] >= u_m[i]) * dt) for i in range(2))))
    return out


#: The two plant variants: (``reproduce --plant-model`` name, heading, ``paper_eq50``).
PLANTS = (("printed", "eq. 50 as printed (paper_eq50 = true)", True),
          ("corrected", "corrected Euler-Lagrange model (paper_eq50 = false)", False))


def feasibility_markdown(u_m: Sequence[float] = (13.0, 10.0), t_end: float = 20.0,
                         plant_model: str = "printed") -> str:
    """The report for both plant variants, the one of the run (``plant_model``) first."""
    lines = [
        "# Feasibility: the torque perfect tracking needs, against u_M",
        "",
        "Inverse dynamics along yd = (sin t, cos t) with the disturbance Lambda of Section 4.1",
        "and the fault schedule of eq. 52 give the healthy actuator output that exact",
        "tracking would need, tau_sd* = (M ddyd + C dyd + G - Lambda - bias) / (1 - D).",
        f"The actuator cannot reach |tau_sd| >= u_M = ({u_m[0]:g}, {u_m[1]:g}) N.m (eq. 11), so",
        "wherever the ratio below reaches 1 every controller must lose tracking.",
        "",
    ]
    plants = sorted(PLANTS, key=lambda p: p[0] != plant_model)
    for name, label, eq50 in plants:
        rows = feasibility(pm.PlantParams(paper_eq50=eq50), u_m, t_end=t_end)
        this = " (the plant of this run)" if name == plant_model else " (for comparison)"
        lines += [f"## Plant: {label}{this}", "",
                  "| span [s] | state | joint | peak tau_sd* [N.m] | at t [s] | peak / u_M "
                  "| time with tau_sd* >= u_M [s] |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            for i in range(2):
                lines.append(f"| [{r.t0:g}, {r.t1:g}) | {r.label} | {i + 1} | {r.peak[i]:.3f} | "
                             f"{r.t_peak[i]:.3f} | {r.ratio[i]:.3f} | {r.infeasible_s[i]:.3f} |")
        lines.append("")
    return "\n".join(lines)
