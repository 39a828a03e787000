"""Reference FMU: the pythonfmu wrapper around ``reference_model`` (no maths here).

No inputs and no continuous state: the outputs are a function of the communication time,
computed on read, so a master sees yd(t0) during initialisation and yd(t + h) right after
doStep(t, h).
"""
from __future__ import annotations

import math

import reference_interface as itf
import reference_model as rm
from ftcfmu_support import InterfaceSlave


class Reference(InterfaceSlave):
    """Analytic sine reference per joint."""

    interface = itf

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.started = False
        self.params = self.reference_params()

    def reference_params(self) -> rm.ReferenceParams:
        v = self.values
        return rm.ReferenceParams(**{p: tuple(v[n] for n in itf.param_names(p))
                                     for p in itf.PARAMS})

    def check(self) -> None:
        self.params = self.reference_params()
        self.refuse(self.params.problems())
        self.started = True

    def update_outputs(self) -> None:
        if not self.started:
            # Initialisation mode: parameters may still change and are not checked yet.
            self.params = self.reference_params()
            try:
                yd, dyd, ddyd = rm.reference_scalar(self.time, self.params)
            except ValueError as exc:  # math.sin(inf)
                self.put(itf.OUTPUTS, [math.nan] * len(itf.OUTPUTS))
                self.warn_once("init-eval", f"{self.modelName}: outputs are NaN until the "
                               f"parameters are valid ({exc})")
                return
        else:
            yd, dyd, ddyd = rm.reference_scalar(self.time, self.params)
        self.put(itf.OUTPUTS, yd + dyd + ddyd)

    def step(self, current_time: float, step_size: float) -> None:
        """Nothing to integrate: the support layer advances the time."""

    def extra_state(self) -> dict:
        return {"started": self.started}

    def restore_extra_state(self, state: dict) -> None:
        self.started = state["started"]
        self.params = self.reference_params()
