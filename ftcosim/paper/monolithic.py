"""Monolithic reference: the whole closed loop as one ODE, no FMI.

The same component model functions as the FMUs (``plant_model``, ``actuator_model``,
``controller_model``), every state in one vector y = (q, dq, controller state), and

* ``method="solve_ivp"`` (default): scipy ``solve_ivp`` (DOP853, tight tolerances),
  integrated piecewise across the fault switching times so that no step straddles a
  discontinuity of phi;
* ``method="rk4"``: classic RK4 on a fixed grid h (fast runs for tuning and tests;
  the switching times must lie on the grid).

Loop (Sec. 4): yd = (sin t, cos t), Lambda = (0.5 sin t + 1, 0.5 cos t + 0.5) as the
plant's tau_ext, tau_sd = eq. 11 of the controller's v, phi from the eq. 52 schedule,
plant torque tau_sd + phi + Lambda, q(0) = (0, 1), dq(0) = (1, 0) (eq. 51).

Run with cwd = the repository root: ``python -m ftcosim.paper.monolithic --mode ffdsc``.
"""
from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from components.actuator import actuator_model as am
from components.controller import controller_model as cm
from components.plant import plant_model as pm

__all__ = ["Loop", "simulate", "fault_windows_max"]

Q0 = (0.0, 1.0)
DQ0 = (1.0, 0.0)


def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s, c = math.sin(t), math.cos(t)
    return np.array([s, c]), np.array([c, -s]), np.array([-s, -c])


def disturbance(t: float) -> np.ndarray:
    return np.array([0.5 * math.sin(t) + 1.0, 0.5 * math.cos(t) + 0.5])


class Loop:
    """The closed loop's right-hand side, with the fault window fixed per segment."""

    def __init__(self, mode: str = "ffdsc", paper_eq50: bool = True,
                 controller_overrides: dict[str, Any] | None = None,
                 plant_overrides: dict[str, Any] | None = None,
                 actuator_params: am.ActuatorParams | None = None,
                 windows: list[am.FaultWindow] | None = None,
                 disturbance_on: bool = True) -> None:
        self.plant = pm.PlantParams(**{"paper_eq50": paper_eq50, **(plant_overrides or {})})
        self.act = actuator_params or am.ActuatorParams()
        self.windows = am.paper_schedule() if windows is None else windows
        over = {k: tuple(x) if isinstance(x, list) else x
                for k, x in (controller_overrides or {}).items()}
        cp = cm.ControllerParams(mode=mode, **over)
        # The controller's nominal model is the plant model with the same eq. 50 variant.
        nominal = cm.make_nominal(pm, am, pm.PlantParams(paper_eq50=self.plant.paper_eq50),
                                  self.act)
        self.law = cm.ControlLaw(cp, nominal)
        self.disturbance_on = disturbance_on
        self.window: am.FaultWindow | None = None

    def switch_times(self, t0: float, t1: float) -> list[float]:
        ts = {t0, t1}
        for w in self.windows:
            if w.enabled:
                ts.update(x for x in (w.start, w.stop) if t0 < x < t1)
        return sorted(ts)

    def select_window(self, t_mid: float) -> None:
        """Fix the fault window that is active on the segment containing t_mid."""
        self.window = next((w for w in self.windows if w.active(t_mid)), None)

    def signals(self, t: float, y: np.ndarray) -> tuple[cm.Inputs, np.ndarray, np.ndarray]:
        q, dq, xc = y[0:2], y[2:4], y[4:]
        yd, dyd, ddyd = reference(t)
        u = cm.Inputs(q=q, dq=dq, yd=yd, dyd=dyd, ddyd=ddyd, tau_sd=np.zeros(2),
                      phi=np.zeros(2))
        v = self.law.v(t, xc, u)
        tsd = am.tau_sd(v, self.act)
        w = self.window
        if w is None:
            phi = np.zeros(2)
        else:  # abrupt window (eq. 52): -D tau_sd + bias(t)
            phi = -np.asarray(w.D) * tsd + w.bias(t)
        u.tau_sd, u.phi = tsd, phi
        return u, v, phi

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        u, _v, phi = self.signals(t, y)
        tau = u.tau_sd + phi
        if self.disturbance_on:
            tau = tau + disturbance(t)
        x = y[0:4]
        dp = pm.state_derivative(t, x, tau, self.plant)
        return np.concatenate((dp, self.law.rhs(t, y[4:], u)))

    def initial(self, t0: float = 0.0) -> np.ndarray:
        yd, dyd, ddyd = reference(t0)
        q, dq = np.array(Q0), np.array(DQ0)
        self.select_window(t0)
        u = cm.Inputs(q=q, dq=dq, yd=yd, dyd=dyd, ddyd=ddyd,
                      tau_sd=am.tau_sd(np.asarray(self.law.p.v0), self.act), phi=np.zeros(2))
        return np.concatenate((q, dq, self.law.initial_state(t0, u)))


def _rk4(loop: Loop, ts: np.ndarray, y0: np.ndarray) -> np.ndarray:
    out = np.empty((len(ts), len(y0)))
    y = y0.copy()
    out[0] = y
    f = loop.rhs
    for k in range(len(ts) - 1):
        t, h = ts[k], ts[k + 1] - ts[k]
        loop.select_window(t + 0.5 * h)
        k1 = f(t, y)
        k2 = f(t + 0.5 * h, y + 0.5 * h * k1)
        k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(y)):
            raise FloatingPointError(f"non-finite state at t = {ts[k + 1]!r}")
        out[k + 1] = y
    return out


def simulate(mode: str = "ffdsc", t_end: float = 20.0, paper_eq50: bool = True,
             controller_overrides: dict[str, Any] | None = None,
             plant_overrides: dict[str, Any] | None = None,
             t_eval: np.ndarray | None = None, method: str = "solve_ivp",
             h: float = 5e-4, rtol: float = 1e-8, atol: float = 1e-10,
             windows: list[am.FaultWindow] | None = None) -> dict[str, np.ndarray]:
    """Simulate the closed loop on [0, t_end]; return the recorded signals.

    ``t_eval`` defaults to a 1 ms grid. ``method="rk4"`` integrates on the grid t_eval
    itself (so its spacing is the step; ``h`` sets the default grid then).
    Returns arrays t, q, dq, yd, v, tau_sd, phi, e1, b1, margin, norm_W, norm_Wtau,
    a2O, Lambda_hat, chi, and ``y`` (the full state).
    """
    loop = Loop(mode, paper_eq50, controller_overrides, plant_overrides, windows=windows)
    if t_eval is None:
        step = h if method == "rk4" else 1e-3
        t_eval = np.linspace(0.0, t_end, int(round(t_end / step)) + 1)
    t_eval = np.asarray(t_eval, dtype=float)
    y0 = loop.initial(0.0)
    if method == "rk4":
        ys = _rk4(loop, t_eval, y0)
    elif method == "solve_ivp":
        ys = np.empty((len(t_eval), len(y0)))
        ys[0] = y0
        y = y0
        edges = loop.switch_times(0.0, float(t_eval[-1]))
        for a, b in zip(edges, edges[1:]):
            loop.select_window(0.5 * (a + b))
            sel = np.nonzero((t_eval > a) & (t_eval <= b))[0]
            sol = solve_ivp(loop.rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol,
                            t_eval=t_eval[sel] if len(sel) else None)
            if sol.status != 0:
                raise RuntimeError(f"solve_ivp failed on [{a}, {b}]: {sol.message}")
            if len(sel):
                ys[sel] = sol.y.T
            y = sol.y[:, -1]
            if len(sel) and t_eval[sel[-1]] != b:  # t_eval did not end at b: integrate on
                y = solve_ivp(loop.rhs, (float(t_eval[sel[-1]]), b), ys[sel[-1]],
                              method="DOP853", rtol=rtol, atol=atol).y[:, -1]
    else:
        raise ValueError(f"method = {method!r} must be 'solve_ivp' or 'rk4'")
    return record(loop, t_eval, ys)


def record(loop: Loop, ts: np.ndarray, ys: np.ndarray) -> dict[str, np.ndarray]:
    n = len(ts)
    rec: dict[str, Any] = {k: np.empty((n, 2)) for k in
                           ("yd", "v", "tau_sd", "phi", "e1", "a2O", "Lambda_hat", "chi")}
    for k in ("b1", "margin", "norm_W", "norm_Wtau"):
        rec[k] = np.empty(n)
    for i, (t, y) in enumerate(zip(ts, ys)):
        loop.select_window(t)
        u, v, phi = loop.signals(t, y)
        d = loop.law.diagnostics(t, y[4:], u)
        rec["yd"][i], rec["v"][i], rec["tau_sd"][i], rec["phi"][i] = u.yd, v, u.tau_sd, phi
        rec["e1"][i], rec["b1"][i], rec["margin"][i] = d["e1"], d["b1"], d["constraint_margin"]
        rec["norm_W"][i], rec["norm_Wtau"][i] = d["norm_W"], d["norm_Wtau"]
        rec["a2O"][i], rec["Lambda_hat"][i], rec["chi"][i] = d["a2O"], d["Lambda_hat"], d["chi"]
    rec.update(t=ts, q=ys[:, 0:2], dq=ys[:, 2:4], y=ys)
    return rec


def fault_windows_max(rec: dict[str, np.ndarray],
                      windows: tuple[tuple[float, float], ...] = ((5.0, 10.0), (13.0, 18.0))
                      ) -> np.ndarray:
    """Table 2 metric: max |e1_i| over the union of the fault windows, and per window.

    Returns an array of shape (1 + len(windows), 2): row 0 the union, then each window.
    """
    t, e = rec["t"], np.abs(rec["e1"])
    rows = []
    masks = [(t >= a) & (t <= b) for a, b in windows]
    rows.append(np.max(e[np.any(masks, axis=0)], axis=0))
    rows.extend(np.max(e[m], axis=0) for m in masks)
    return np.array(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="ffdsc", choices=cm.MODES)
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--correct-plant", action="store_true", help="paper_eq50 = False")
    ap.add_argument("--method", default="solve_ivp", choices=("solve_ivp", "rk4"))
    ns = ap.parse_args(argv)
    rec = simulate(ns.mode, ns.t_end, not ns.correct_plant, method=ns.method)
    m = fault_windows_max(rec)
    print(f"{ns.mode}: max|e1| in fault windows = {m[0]}, per window {m[1:].tolist()}, "
          f"min margin {rec['margin'].min():.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
