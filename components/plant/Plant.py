"""Plant FMU: the pythonfmu wrapper around ``plant_model`` (no physics here)."""
from __future__ import annotations

import math

import plant_interface as itf
import plant_model
from ftcfmu_support import InterfaceSlave, rk4_steps, substeps


class Plant(InterfaceSlave):
    """Integrates (q, dq) over each communication step with RK4, torques held constant."""

    interface = itf

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.params = plant_model.PlantParams()
        self.started = False

    def update_outputs(self) -> None:
        # Before the first step the outputs are the initial state, so a master can
        # propagate them during initialisation.
        if not self.started:
            self.put(itf.STATES, self.vec(itf.INITIAL))

    def check(self) -> None:
        v = self.values
        self.params = plant_model.PlantParams(
            **{n: v[n] for n in itf.PARAMS}, paper_eq50=bool(v["paper_eq50"]))
        self.params.check()
        h_max = v["h_max"]
        if not (math.isfinite(h_max) and h_max > 0.0):
            raise ValueError(f"parameter h_max = {h_max!r} must be finite and > 0")
        x0 = self.vec(itf.INITIAL)
        self.require_finite("initial state (q0, dq0)", x0)
        self.put(itf.STATES, x0)
        self.started = True

    def step(self, current_time: float, step_size: float) -> None:
        v = self.values
        u = [a + b for a, b in zip(self.vec(itf.INPUTS_TAU), self.vec(itf.INPUTS_EXT))]
        self.require_finite("input torque tau + tau_ext", u)
        p, accel = self.params, plant_model.joint_accel
        u1, u2 = u

        def f(_t: float, x: list[float]) -> list[float]:
            a1, a2 = accel(x[0], x[1], x[2], x[3], u1, u2, p)
            return [x[2], x[3], a1, a2]

        x = rk4_steps(f, current_time, self.vec(itf.STATES), step_size,
                      substeps(step_size, v["h_max"]))
        self.require_finite("state (q, dq)", x)
        self.put(itf.STATES, x)

    def extra_state(self) -> dict:
        return {"started": self.started}

    def restore_extra_state(self, state: dict) -> None:
        self.started = state["started"]
        v = self.values
        self.params = plant_model.PlantParams(
            **{n: v[n] for n in itf.PARAMS}, paper_eq50=bool(v["paper_eq50"]))
