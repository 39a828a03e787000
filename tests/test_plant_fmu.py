"""The built Plant FMU against an independent integration of the same model (scipy).

The FMU integrates with classic RK4 (ceil(h/h_max) equal substeps, inputs held over the
step); scipy's DOP853 is the reference. At rtol 1e-10 / atol 1e-12 that reference is itself
off by 4.9e-9 rad/s on this motion (measured against rtol 1e-13), too close to the 1e-8
bands below, so the reference runs at rtol 1e-13 / atol 1e-14.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import REFUSAL
from fmpy.fmi1 import FMICallException
from scipy.integrate import solve_ivp

from components.plant import plant_interface as itf
from components.plant import plant_model as pm

X0 = np.array([0.0, 1.0, 1.0, 0.0])  # eq. 51: q0 = (0, 1), dq0 = (1, 0)
STOP = 2.0


def reference(times: np.ndarray, u: np.ndarray, p: pm.PlantParams) -> np.ndarray:
    """solve_ivp of plant_model.state_derivative with constant total torque u."""
    sol = solve_ivp(pm.state_derivative, (times[0], times[-1]), X0, method="DOP853",
                    t_eval=times, args=(u, p), rtol=1e-13, atol=1e-14)
    assert sol.success, sol.message
    return sol.y.T


def run(inst, h: float, n: int, tau=(0.0, 0.0), tau_ext=(0.0, 0.0)) -> np.ndarray:
    """States at t = k h, k = 0..n; time from the integer step index (never t += h)."""
    inst.set(dict(zip(itf.INPUTS_TAU, tau)) | dict(zip(itf.INPUTS_EXT, tau_ext)))
    refs = [inst.vr[n_] for n_ in itf.STATES]
    out = [inst.fmu.getReal(refs)]
    for k in range(n):
        inst.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        out.append(inst.fmu.getReal(refs))
    return np.array(out)


def free_motion_error(instantiate, h: float, paper_eq50: bool = False,
                      h_max: float | None = None) -> tuple[float, float]:
    """Max |q| and |dq| error of the FMU's free motion over 2 s vs solve_ivp."""
    n = math.floor(STOP / h + 1e-9)
    start = {"paper_eq50": paper_eq50} | ({} if h_max is None else {"h_max": h_max})
    x = run(instantiate("Plant", start), h, n)
    ref = reference(np.arange(n + 1) * h, np.zeros(2), pm.PlantParams(paper_eq50=paper_eq50))
    np.testing.assert_array_equal(x[0], X0)  # outputs before the first step = initial state
    err = np.abs(x - ref)
    return float(np.max(err[:, :2])), float(np.max(err[:, 2:]))


# Measured max error over 2 s of the eq. 51 free motion (|dq| up to 7.3 rad/s), h = 1 ms:
#   h_max = 1 ms (default): q 3.5e-9 rad, dq 2.2e-8 rad/s (paper_eq50: 3.2e-9, 1.7e-8)
#   h_max = 0.5 ms:         q 2.3e-10 rad, dq 1.4e-9 rad/s (paper_eq50: 1.9e-10, 1.1e-9)
# so the 1e-8 target holds from h_max = 0.5 ms; the default misses it by a factor ~2.2.
@pytest.mark.parametrize("paper_eq50", [False, True], ids=["corrected", "paper_eq50"])
@pytest.mark.parametrize(("h_max", "q_tol", "dq_tol"), [(None, 5e-9, 3e-8), (5e-4, 1e-9, 1e-8)],
                         ids=["h_max_default", "h_max_0.5ms"])
def test_free_motion_matches_solve_ivp_at_1ms(instantiate, paper_eq50: bool,
                                              h_max: float | None, q_tol: float,
                                              dq_tol: float) -> None:
    q_err, dq_err = free_motion_error(instantiate, 1e-3, paper_eq50, h_max)
    assert q_err <= q_tol
    assert dq_err <= dq_tol


def test_rk4_converges_with_fourth_order(instantiate) -> None:
    # Halving h_max must divide the error by ~2^4 = 16 (measured 15.5): the FMU really runs
    # classic RK4 on the model, and the reference is far more accurate than the FMU.
    _, coarse = free_motion_error(instantiate, 1e-3, h_max=1e-3)
    _, fine = free_motion_error(instantiate, 1e-3, h_max=5e-4)
    assert 12.0 < coarse / fine < 20.0


# Communication steps that are, are not, and are far from multiples of h_max = 1 ms: each
# takes ceil(h/h_max) equal substeps no longer than h_max, so the error stays at the level
# of h = 1 ms (measured dq error: 2.2e-8 at 0.01 and 0.02 s, 1.3e-8 at 3.5 ms (4 substeps
# of 0.875 ms), 5.4e-9 at 0.7 ms).
@pytest.mark.parametrize("h", [0.01, 0.0035, 0.02, 0.0007])
def test_any_step_size_is_accurate(instantiate, h: float) -> None:
    q_err, dq_err = free_motion_error(instantiate, h)
    assert q_err <= 5e-9
    assert dq_err <= 3e-8


def test_constant_torque_input(instantiate) -> None:
    tau, tau_ext = (1.5, -0.5), (0.25, 0.125)
    h, n = 1e-3, round(STOP / 1e-3)
    inst = instantiate("Plant")
    x = run(inst, h, n, tau, tau_ext)
    u = np.add(tau, tau_ext)  # the plant sees tau + tau_ext (M ddq + C dq + G = tau + Lambda)
    ref = reference(np.arange(n + 1) * h, u, pm.PlantParams())
    assert np.max(np.abs(x - ref)) <= 3e-8
    # And the torque matters: the free motion is far from this one.
    free = reference(np.arange(n + 1) * h, np.zeros(2), pm.PlantParams())
    assert np.max(np.abs(x - free)) > 0.1


def test_start_values_set_initial_state(instantiate) -> None:
    start = {"q0[1]": 0.3, "q0[2]": -0.2, "dq0[1]": 0.0, "dq0[2]": 0.5}
    inst = instantiate("Plant", start)
    assert inst.get(itf.STATES) == list(start.values())


@pytest.mark.parametrize(("name", "value"), [("m1", -1.0), ("lc2", math.nan), ("I1", 0.0),
                                             ("h_max", 0.0), ("g", math.inf)])
def test_bad_parameter_fails_initialisation_with_named_message(fmus, instantiate, name: str,
                                                              value: float) -> None:
    inst = instantiate("Plant", {name: value}, initialize=False)
    inst.fmu.enterInitializationMode()
    status, level = REFUSAL[fmus.flavour]
    with pytest.raises(FMICallException) as info:
        inst.fmu.exitInitializationMode()
    assert info.value.status == status
    refused = [m for s, m in inst.messages if s == level]
    assert len(refused) == 1, inst.log_text()
    assert f"parameter {name} = {value!r} must be finite" in refused[0]


def test_non_finite_initial_state_fails_initialisation(instantiate) -> None:
    inst = instantiate("Plant", {"dq0[2]": math.nan}, initialize=False)
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert "initial state (q0, dq0) is not finite" in inst.log_text()


@pytest.mark.parametrize("name", ["tau[1]", "tau_ext[2]"])
def test_nan_input_discards_step_with_logged_message(instantiate, name: str) -> None:
    inst = instantiate("Plant")
    inst.fmu.doStep(0.0, 1e-3)
    before = inst.get(itf.STATES)
    inst.set({name: math.nan})
    with pytest.raises(FMICallException) as info:
        inst.fmu.doStep(1e-3, 1e-3)
    assert info.value.status == 2  # fmi2Discard: the instance stays usable
    errors = [m for s, m in inst.messages if s == "ERROR"]
    assert errors == ["Plant at t = 0.001: input torque tau + tau_ext is not finite "
                      f"({[math.nan, 0.0] if name == 'tau[1]' else [0.0, math.nan]!r})"]
    # The discarded step left the state alone, and a finite input lets it continue.
    assert inst.get(itf.STATES) == before
    inst.set({name: 0.0})
    inst.fmu.doStep(1e-3, 1e-3)
    assert all(math.isfinite(v) for v in inst.get(itf.STATES))


def test_state_round_trip_bit_identical(instantiate) -> None:
    inst = instantiate("Plant")
    inst.set({"tau[1]": 0.7, "tau[2]": -0.3, "tau_ext[1]": 1.0, "tau_ext[2]": 0.5})
    for k in range(10):
        inst.fmu.doStep(k * 1e-3, 1e-3)
    state = inst.fmu.getFMUstate()
    first = []
    for k in range(10, 30):
        inst.fmu.doStep(k * 1e-3, 1e-3)
        first.append(inst.get(itf.STATES))
    inst.fmu.setFMUstate(state)
    second = []
    for k in range(10, 30):
        inst.fmu.doStep(k * 1e-3, 1e-3)
        second.append(inst.get(itf.STATES))
    inst.fmu.freeFMUstate(state)
    assert first == second  # float lists: exact equality, bit for bit


def test_serialized_state_restores_into_fresh_instance(fmus, instantiate) -> None:
    a = instantiate("Plant", instance_name="a")
    a.set({"tau[1]": 0.7})
    for k in range(5):
        a.fmu.doStep(k * 1e-3, 1e-3)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    if fmus.flavour == "python":
        json.loads(bytes(blob).decode("utf-8"))  # pythonfmu's state is JSON (design.md)
    b = instantiate("Plant", instance_name="b")
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.get(itf.STATES) == a.get(itf.STATES)
    a.fmu.doStep(5e-3, 1e-3)
    b.fmu.doStep(5e-3, 1e-3)
    assert b.get(itf.STATES) == a.get(itf.STATES)
