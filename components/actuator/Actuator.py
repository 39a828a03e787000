"""Actuator FMU: the pythonfmu wrapper around ``actuator_model`` (no physics here).

The actuator is static with direct feedthrough: its outputs at communication time t are
a function of v(t) and t, computed on read (see ``InterfaceSlave``). Its only memory is
the torque latched by a stuck fault, which is committed in doStep and saved with the FMU
state.
"""
from __future__ import annotations

import math

import actuator_interface as itf
import actuator_model as am
from ftcfmu_support import InterfaceSlave

_KIND_BY_VALUE = dict(enumerate(am.KINDS, start=1))
_NAN2 = [math.nan, math.nan]


class Actuator(InterfaceSlave):
    """Eq. 11-12 per joint plus the fault schedule of eq. 9 / 52 as scalar parameters."""

    interface = itf

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.fault_state = am.FaultState()
        self.started = False
        self._compile()

    # -- parameters -> model objects --------------------------------------------
    def actuator_params(self) -> am.ActuatorParams:
        v = self.values
        return am.ActuatorParams(**{p: tuple(v[n] for n in itf.param_names(p))
                                    for p in itf.ACTUATOR_PARAMS})

    def fault_windows(self) -> list[am.FaultWindow]:
        """All windows, disabled ones included, so list position n-1 is fault[n]."""
        v = self.values
        windows = []
        for n in range(1, itf.N_WINDOWS + 1):
            kind = v[itf.window_name(n, "kind")]
            per_joint = {f: tuple(v[itf.window_name(n, f, j)] for j in itf.JOINTS)
                         for f in itf.WINDOW_JOINT_FIELDS}
            windows.append(am.FaultWindow(
                start=v[itf.window_name(n, "start")], stop=v[itf.window_name(n, "stop")],
                enabled=bool(v[itf.window_name(n, "enabled")]),
                # An out-of-range enumeration value stays an int so that check_schedule
                # names it in its message.
                kind=_KIND_BY_VALUE.get(kind, kind), ramp=v[itf.window_name(n, "ramp")],
                **per_joint))
        return windows

    def _compile(self) -> None:
        p = self.actuator_params()
        self.params = p
        self.joints = list(zip(p.u_M, p.k, p.r, p.zeta_l, p.zeta_r))
        self.windows = self.fault_windows()

    def check(self) -> None:
        self._compile()
        self.refuse(self.params.problems() + am.check_schedule(self.windows))
        self.started = True

    # -- outputs ---------------------------------------------------------------------
    def update_outputs(self) -> None:
        if not self.started:
            # Initialisation mode: parameters may still change and are not checked yet,
            # so rebuild the model objects and turn arithmetic failures into NaN outputs.
            self._compile()
            try:
                self._evaluate()
            except (ArithmeticError, ValueError) as exc:
                self.put(itf.OUTPUTS, [*_NAN2, *_NAN2, *_NAN2, 0])
                self.warn_once("init-eval", f"{self.modelName}: outputs are NaN until the "
                               f"parameters are valid ({exc})")
            return
        self._evaluate()

    def _evaluate(self) -> None:
        v = self.values
        tsd_fn = am.tau_sd_scalar
        (u1, k1, r1, l1, z1), (u2, k2, r2, l2, z2) = self.joints
        tsd = [tsd_fn(v["v[1]"], u1, k1, r1, l1, z1), tsd_fn(v["v[2]"], u2, k2, r2, l2, z2)]
        # Read-only: a stuck window is latched in step(), once per communication point.
        (p1, p2), n = am.fault_torque_scalar(self.time, tsd, self.windows, self.fault_state,
                                             latch=False)
        v["tau_sd[1]"], v["tau_sd[2]"] = tsd
        v["tau[1]"], v["tau[2]"] = tsd[0] + p1, tsd[1] + p2
        v["phi[1]"], v["phi[2]"] = p1, p2
        v["fault_active"] = n

    # -- the step ----------------------------------------------------------------------
    def step(self, current_time: float, step_size: float) -> None:
        if current_time != self.time:
            # The master's grid time wins over our running t + h (they can differ by an ulp).
            self.time = current_time
            self._stale = True
        self.require_finite("input v", self.vec(itf.INPUTS))
        if self._stale:
            self._refresh()
        am.fault_torque_scalar(current_time, self.vec(itf.TAU_SD), self.windows,
                               self.fault_state, latch=True)

    # -- FMU state ----------------------------------------------------------------------
    def extra_state(self) -> dict:
        fs = self.fault_state
        return {"started": self.started, "stuck_window": fs.stuck_window,
                "stuck_tau": list(fs.stuck_tau)}

    def restore_extra_state(self, state: dict) -> None:
        self.started = state["started"]
        self.fault_state = am.FaultState(stuck_window=state["stuck_window"],
                                         stuck_tau=list(state["stuck_tau"]))
        self._compile()
