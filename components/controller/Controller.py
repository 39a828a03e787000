"""Controller FMU: the pythonfmu wrapper around ``controller_model`` (no control law here).

Inputs are held constant over each communication step [t, t + h] (zero-order hold).
The 1032 continuous states (v, a2O, Lambda_hat, chi, W, W_tau) are integrated over the
step with Heun's method (explicit trapezoid, 2nd order) in n = ceil(h / h_max) equal
substeps at times t + k h / n; p_SD(v) of eq. 39 is evaluated once per step at v(t),
and so are the RBF activations S(Z), S(Z_tau) (their inputs are held inputs; only
b1(t) inside a1, da1 moves within the step).
Why Heun and not RK4: with the inputs held, the controller's own dynamics over one step
are slow and almost triangular (W and Lambda_hat integrate e2 of the held inputs, a2O
follows a2I at rate alpha2 = 40/s), so the step error is dominated by the input hold,
not by the integrator; two evaluations of the 2 x 256-node networks per 1 ms step keep
doStep inside its time budget. The mode ``pd`` has no states: its v is the PD torque of
the inputs held over the last step (sample and hold, one step of delay), so v has no
direct feedthrough in any mode.
"""
from __future__ import annotations

import math

import actuator_model
import controller_interface as itf
import controller_model as cm
import numpy as np
import plant_model
from ftcfmu_support import Fmi2Status, InterfaceSlave, StepFailure, substeps

_MODE_BY_VALUE = dict(enumerate(itf.ENUMERATIONS["ControlMode"], start=1))


class Controller(InterfaceSlave):
    """Section 3 control law; mode chosen by the ``mode`` enumeration parameter."""

    interface = itf

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.started = False
        self.reached = False
        self.x = np.zeros(cm.STATE_SIZE)
        self.v_hold = [0.0, 0.0]
        self.law: cm.ControlLaw | None = None

    # -- parameters -> model objects -------------------------------------------------
    def controller_params(self) -> cm.ControllerParams:
        v = self.values
        mode = v["mode"]
        kw = {f: tuple(v[n] for n in itf.names(f)) for f in itf.JOINT_PARAMS}
        kw.update({f: v[f] for f in itf.SCALAR_PARAMS})
        return cm.ControllerParams(
            mode=_MODE_BY_VALUE.get(mode, mode), p=float(v["ft_p"]), q=float(v["ft_q"]),
            a2O_from_a2I=bool(v["a2O_from_a2I"]), **kw)

    def _compile(self) -> None:
        v = self.values
        params = self.controller_params()
        plant = plant_model.PlantParams(**{n: v[n] for n in itf.NOMINAL_PARAMS},
                                        paper_eq50=bool(v["paper_eq50"]))
        act = actuator_model.ActuatorParams(**{f: tuple(v[n] for n in itf.names(f))
                                               for f in itf.ACTUATOR_PARAMS})
        plant.check()
        self.refuse(act.problems())
        h_max = v["h_max"]
        if not (math.isfinite(h_max) and h_max > 0.0):
            raise ValueError(f"parameter h_max = {h_max!r} must be finite and > 0")
        self.law = cm.ControlLaw(params, cm.make_nominal(plant_model, actuator_model,
                                                         plant, act))

    def inputs(self) -> cm.Inputs:
        v = self.values
        a = np.array
        return cm.Inputs(q=a([v["q[1]"], v["q[2]"]]), dq=a([v["dq[1]"], v["dq[2]"]]),
                         yd=a([v["yd[1]"], v["yd[2]"]]), dyd=a([v["dyd[1]"], v["dyd[2]"]]),
                         ddyd=a([v["ddyd[1]"], v["ddyd[2]"]]),
                         tau_sd=a([v["tau_sd[1]"], v["tau_sd[2]"]]),
                         phi=a([v["phi[1]"], v["phi[2]"]]))

    def check(self) -> None:
        self._compile()
        u = self.inputs()
        bad = [n for n in itf.INPUTS if not math.isfinite(self.values[n])]
        if bad:
            raise ValueError(f"{self.modelName}: inputs {', '.join(bad)} are not finite at "
                             "initialisation")
        self.x = self.law.initial_state(self.time, u)
        self.v_hold = self.law.v(self.time, self.x, u).tolist()
        self.require_finite("initial state", self.x[:8].tolist())
        self.started = True

    # -- outputs ---------------------------------------------------------------------------
    def update_outputs(self) -> None:
        vals = self.values
        if not self.started:
            # Initialisation mode: parameters and inputs may still change and are not
            # checked yet; outputs are those of the initial state, NaN while invalid.
            try:
                self._compile()
                u = self.inputs()
                self.x = self.law.initial_state(self.time, u)
                self.v_hold = self.law.v(self.time, self.x, u).tolist()
            except (ValueError, TypeError, ArithmeticError) as exc:
                for name in (*itf.V, *itf.E1, *itf.B1, "constraint_margin"):
                    vals[name] = math.nan
                self.warn_once("init-eval", f"{self.modelName}: outputs are NaN until the "
                               f"parameters are valid ({exc})")
                return
        law = self.law
        p = law.p
        b1 = cm.barrier(self.time, p)[0]
        e1 = [vals["q[1]"] - vals["yd[1]"], vals["q[2]"] - vals["yd[2]"]]
        x = self.x
        v = self.v_hold if law.mode == "pd" else x[0:2].tolist()
        head = x[:8].tolist()
        self.put(itf.V, v)
        self.put(itf.E1, e1)
        self.put(itf.B1, (b1, b1))
        vals["constraint_margin"] = min((b1 - abs(e)) / b1 for e in e1)
        vals["barrier_reached"] = self.reached
        vals["norm_W"] = float(np.linalg.norm(x[cm.STATE_LAYOUT["W"]]))
        vals["norm_Wtau"] = float(np.linalg.norm(x[cm.STATE_LAYOUT["W_tau"]]))
        self.put(itf.A2O, head[2:4])
        self.put(itf.LAMBDA_HAT, head[4:6])
        self.put(itf.CHI, head[6:8])

    # -- the step ----------------------------------------------------------------------------
    def step(self, current_time: float, step_size: float) -> None:
        if current_time != self.time:
            self.time = current_time  # the master's grid time wins over our t + h
        self.require_finite("inputs", self.vec(itf.INPUTS))
        law = self.law
        u = self.inputs()
        if not self.reached:
            e1 = (u.q - u.yd).tolist()
            b1 = cm.barrier(current_time, law.p)[0]
            if max(abs(e) for e in e1) >= b1:
                self.reached = True
                # The PD law has no barrier term: nothing is clamped (as controller.c).
                what = ("mode pd has no barrier term (its command -Kp e1 - Kd de1 does not "
                        "see b1)" if law.mode == "pd" else "the barrier term is clamped "
                        f"(barrier_floor = {law.p.barrier_floor!r}) so values stay finite")
                self.log(f"{self.modelName} at t = {current_time!r}: |e1| = "
                         f"{[abs(e) for e in e1]!r} reached the output constraint b1 = "
                         f"{b1!r}: constraint_margin <= 0; {what}", Fmi2Status.warning)
        if law.mode == "pd":
            self.v_hold = law.v(current_time, self.x, u).tolist()
            self.require_finite("PD command v", self.v_hold)
            return
        n = substeps(step_size, self.values["h_max"])
        dt = step_size / n
        x = self.x
        psd = law.nominal.p_sd(x[0:2])
        SS = law.activations(law.stage1(current_time, u), u) if law.use_W else None
        f = law.rhs
        for k in range(n):
            tk = current_time + k * dt
            k1 = f(tk, x, u, psd, SS)
            k2 = f(tk + dt, x + dt * k1, u, psd, SS)
            x = x + (0.5 * dt) * (k1 + k2)
        if not np.all(np.isfinite(x)):
            bad = [name for name, sl in cm.STATE_LAYOUT.items()
                   if not np.all(np.isfinite(x[sl]))]
            raise StepFailure(f"{self.modelName} at t = {current_time!r}: state "
                              f"{', '.join(bad)} is not finite after the step")
        self.x = x

    # -- FMU state -----------------------------------------------------------------------------
    def extra_state(self) -> dict:
        return {"started": self.started, "reached": self.reached, "x": self.x.tolist(),
                "v_hold": list(self.v_hold)}

    def restore_extra_state(self, state: dict) -> None:
        self.started = state["started"]
        self.reached = state["reached"]
        self.x = np.array(state["x"], dtype=float)
        self.v_hold = list(state["v_hold"])
        if self.started:
            self._compile()
        else:
            self.law = None
