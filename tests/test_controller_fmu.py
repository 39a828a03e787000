"""Controller FMU via fmpy, in a closed loop with the pure plant and actuator models."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import available
from fmpy.fmi1 import FMICallException

from components.actuator import actuator_model as am
from components.controller import controller_interface as itf
from components.controller import controller_model as cm
from components.plant import plant_model as pm
from ftcosim.paper import monolithic as mono

pytestmark = pytest.mark.skipif(not available("Controller"), reason="no Controller.py yet")

OUTS = (*itf.V, *itf.E1, "constraint_margin", "norm_W", "norm_Wtau", *itf.CHI)


class Loop:
    """FMU controller + pure actuator + pure plant (RK4, torque held), Gauss-Seidel."""

    def __init__(self, inst, paper_eq50: bool = True, h: float = 1e-3) -> None:
        self.inst, self.h = inst, h
        self.plant = pm.PlantParams(paper_eq50=paper_eq50)
        self.act, self.windows = am.ActuatorParams(), am.paper_schedule()
        self.x = np.array([0.0, 1.0, 1.0, 0.0])
        self.k = 0

    def inputs(self, t: float, tsd, phi) -> dict[str, float]:
        yd, dyd, ddyd = mono.reference(t)
        vals = [*self.x, *yd, *dyd, *ddyd, *tsd, *phi]
        return dict(zip((*itf.Q, *itf.DQ, *itf.YD, *itf.DYD, *itf.DDYD, *itf.TAU_SD,
                         *itf.PHI), map(float, vals)))

    def initialise(self) -> None:
        tsd = am.tau_sd(np.zeros(2), self.act)
        self.inst.fmu.enterInitializationMode()
        self.inst.set(self.inputs(0.0, tsd, np.zeros(2)))
        self.inst.fmu.exitInitializationMode()

    def step(self) -> list[float]:
        t, h = self.k * self.h, self.h
        v = np.array(self.inst.get(itf.V))
        tsd = am.tau_sd(v, self.act)
        phi, _ = am.fault_torque(t, tsd, self.windows)
        self.inst.set(self.inputs(t, tsd, phi))
        self.inst.fmu.doStep(t, h)  # fmpy raises FMICallException on an error status
        tau = tsd + phi + mono.disturbance(t)

        def f(x):
            return pm.state_derivative(t, x, tau, self.plant)

        x = self.x
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        self.x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.k += 1
        return self.inst.get(OUTS)


def start(instantiate, mode: str, **params):
    values = {"mode": cm.MODES.index(mode) + 1, "paper_eq50": True, **params}
    inst = instantiate("Controller", values, initialize=False)
    return inst


E1_LATE = {"ffdsc": (0.03, 0.22), "fdsc": (0.03, 0.22), "uncompensated": (0.02, 0.025),
           "mb": (0.022, 0.036), "pd": (0.115, 0.075)}


@pytest.mark.parametrize("mode", cm.MODES)
def test_each_mode_two_seconds_closed_loop(instantiate, mode) -> None:
    loop = Loop(start(instantiate, mode))
    loop.initialise()
    rows = np.array([loop.step() for _ in range(2000)])
    assert np.all(np.isfinite(rows)), loop.inst.log_text()
    if mode != "pd":
        # constraint_margin: inside the barrier. At h = 1 ms the sampled loop is much
        # worse than the continuous one (joint 2 torque limit-cycles), see README.
        assert rows[:, 4].min() > 0.1
    # max |e1_i| over t in [1, 2] s, per mode and joint, with about 30 % margin over what
    # both flavours measure (ffdsc 0.022 / 0.165, fdsc 0.022 / 0.166, uncompensated
    # 0.015 / 0.019, mb 0.017 / 0.028, pd 0.088 / 0.056): a regression of one mode or one
    # joint shows, where one bound of 0.2 for all let joint 1 grow tenfold.
    late = np.abs(rows[1000:, 2:4]).max(axis=0)
    assert np.all(late < E1_LATE[mode]), (mode, late)
    assert not [m for s, m in loop.inst.messages if s in ("WARNING", "ERROR", "FATAL")]


def test_fmu_reproduces_the_monolithic_loop_at_a_small_step(instantiate) -> None:
    h = 2.5e-4
    loop = Loop(start(instantiate, "ffdsc"), h=h)
    loop.initialise()
    q = []
    for _ in range(2000):  # 0.5 s
        loop.step()
        q.append(loop.x[:2].copy())
    t = np.arange(1, 2001) * h
    ref = mono.simulate("ffdsc", 0.5, True, t_eval=np.concatenate(([0.0], t)), method="rk4")
    np.testing.assert_allclose(np.array(q), ref["q"][1:], atol=2e-4)


def test_state_round_trip_with_trained_weights(instantiate) -> None:
    loop = Loop(start(instantiate, "ffdsc"))
    loop.initialise()
    for _ in range(300):
        loop.step()
    state = loop.inst.fmu.getFMUstate()
    x, k = loop.x.copy(), loop.k
    first = [loop.step() for _ in range(50)]
    loop.inst.fmu.setFMUstate(state)
    loop.x, loop.k = x, k
    second = [loop.step() for _ in range(50)]
    loop.inst.fmu.freeFMUstate(state)
    assert first == second  # bit for bit
    assert first[0][5] > 0.0 and first[0][6] > 0.0  # norm_W, norm_Wtau: weights in the state


def test_barrier_reach_warns_once_and_stays_finite(instantiate) -> None:
    loop = Loop(start(instantiate, "ffdsc", b_a=0.0, b_inf=1e-4))
    loop.initialise()
    rows = np.array([loop.step() for _ in range(300)])
    assert np.all(np.isfinite(rows))
    assert rows[:, 4].min() <= 0.0
    warnings = [m for s, m in loop.inst.messages if s == "WARNING"]
    assert len(warnings) == 1 and "reached the output constraint" in warnings[0]
    reached = loop.inst.fmu.getBoolean([loop.inst.vr["barrier_reached"]])[0]
    assert reached


@pytest.mark.parametrize(("name", "value", "text"), [
    ("K2[2]", -1.0, r"K2[2] = -1.0 must be > 0"),
    ("ft_p", 14, r"p = 14.0 must be an odd integer"),
    ("h_max", 0.0, r"h_max = 0.0 must be finite and > 0"),
    ("u_M[1]", -13.0, r"u_M[1] = -13.0"),
])
def test_bad_parameter_is_an_error_naming_it(instantiate, name, value, text) -> None:
    inst = instantiate("Controller", {name: value}, initialize=False)
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert any(text in m for _s, m in inst.messages), inst.log_text()


def test_non_finite_input_is_an_error(instantiate) -> None:
    loop = Loop(start(instantiate, "ffdsc"))
    loop.initialise()
    loop.step()
    loop.inst.set({"q[1]": math.nan})
    with pytest.raises(FMICallException):
        loop.inst.fmu.doStep(loop.h, loop.h)
    assert any(s == "ERROR" and "not finite" in m for s, m in loop.inst.messages), \
        loop.inst.log_text()
