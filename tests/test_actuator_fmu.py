"""The built Actuator FMU against the pure model (numpy route of actuator_model).

The FMU computes with the plain-float twins; comparing with the numpy functions makes
each test an equivalence test of two routes to the same answer (agreement to 1e-13).
Time is the integer step index times h, never a running sum.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from components.actuator import actuator_interface as itf
from components.actuator import actuator_model as am

REAL_OUT = (*itf.TAU_SD, *itf.TAU, *itf.PHI)
KIND = {name: value for value, name in enumerate(am.KINDS, start=1)}
# One window of each kind, windows 1-2 as eq. 52 shifted early so that 2 s covers them all.
ALL_KINDS = {
    "fault[1].start": 0.2, "fault[1].stop": 0.5, "fault[1].D[1]": 0.4, "fault[1].D[2]": 0.7,
    "fault[1].offset[2]": 2.0, "fault[1].amplitude[1]": 2.0, "fault[1].omega[1]": 7.0,
    "fault[1].phase[1]": 0.3,
    "fault[2].start": 0.6, "fault[2].stop": 1.0, "fault[2].kind": KIND["incipient"],
    "fault[2].ramp": 0.2, "fault[2].D[1]": 0.5, "fault[2].offset[1]": -1.0,
    "fault[3].enabled": True, "fault[3].start": 1.1, "fault[3].stop": 1.4,
    "fault[3].kind": KIND["stuck"],
    "fault[4].enabled": True, "fault[4].start": 1.5, "fault[4].stop": 1.7,
    "fault[4].kind": KIND["float"],
}


def model_of(start: dict) -> tuple[am.ActuatorParams, list[am.FaultWindow]]:
    """The pure model's parameters and schedule for the FMU start values ``start``."""
    values = {r["name"]: r["start"] for r in itf.VARIABLES if r["causality"] == "parameter"}
    values.update(start)
    p = am.ActuatorParams(**{name: tuple(values[n] for n in itf.param_names(name))
                             for name in itf.ACTUATOR_PARAMS})
    windows = []
    for n in range(1, itf.N_WINDOWS + 1):
        def get(field: str, j: int | None = None, n: int = n) -> float:
            return values[itf.window_name(n, field, j)]
        windows.append(am.FaultWindow(
            start=get("start"), stop=get("stop"), enabled=bool(get("enabled")),
            kind=am.KINDS[int(get("kind")) - 1], ramp=get("ramp"),
            **{f: tuple(get(f, j) for j in itf.JOINTS) for f in itf.WINDOW_JOINT_FIELDS}))
    return p, windows


def expected(t: float, v: list[float], p: am.ActuatorParams, windows: list[am.FaultWindow],
             state: am.FaultState | None) -> tuple[list[float], int]:
    tsd = am.tau_sd(np.array(v), p)
    phi, n = am.fault_torque(t, tsd, windows, state)
    return [*tsd, *(tsd + phi), *phi], n


def command(k: int) -> list[float]:
    """A command sweeping both dead-zone bands and the saturation, different per joint."""
    return [16.0 * math.sin(0.05 * k) + 4.0, 9.0 * math.cos(0.031 * k) + 1.0]


def read(inst) -> tuple[list[float], int]:
    return inst.get(REAL_OUT), inst.fmu.getInteger([inst.vr[itf.FAULT_ACTIVE]])[0]


def run(inst, k0: int, n: int, h: float) -> list[tuple[list[float], int]]:
    """Set v(k), read the outputs at t_k, step; for k = k0 .. k0 + n - 1."""
    out = []
    for k in range(k0, k0 + n):
        inst.set(dict(zip(itf.INPUTS, command(k))))
        out.append(read(inst))
        inst.fmu.doStep(k * h, h)
    return out


# -- model description ---------------------------------------------------------------
def test_model_description_declares_feedthrough_per_joint(fmus) -> None:
    _, md = fmus.unzipped("Actuator")
    deps = {u.variable.name: sorted(d.name for d in u.dependencies)
            for u in md.outputs}
    assert deps == {"tau_sd[1]": ["v[1]"], "tau_sd[2]": ["v[2]"], "tau[1]": ["v[1]"],
                    "tau[2]": ["v[2]"], "phi[1]": ["v[1]"], "phi[2]": ["v[2]"],
                    "fault_active": []}
    kind_type = next(t for t in md.typeDefinitions if t.name == "FaultKind")
    assert [(i.name, int(i.value)) for i in kind_type.items] == [
        ("abrupt", 1), ("incipient", 2), ("stuck", 3), ("float", 4)]
    var = {v.name: v for v in md.modelVariables}
    assert var["fault[3].kind"].type == "Enumeration"
    assert var["fault[3].kind"].declaredType.name == "FaultKind"
    assert var["fault[1].enabled"].type == "Boolean"
    assert var["fault_active"].type == "Integer"
    assert md.coSimulation.canGetAndSetFMUstate


# -- direct feedthrough -----------------------------------------------------------------
@pytest.mark.parametrize("v", [[12.0, 5.0], [-4.0, 0.5], [0.0, 0.0], [30.0, -30.0],
                               [-2.0, 3.0], [1e300, -1e300]])
def test_outputs_valid_right_after_v_is_set(instantiate, v: list[float]) -> None:
    inst = instantiate("Actuator")
    inst.set(dict(zip(itf.INPUTS, v)))
    got, n = read(inst)
    want, n_want = expected(0.0, v, *model_of({}), None)
    assert n == n_want == 0
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)


def test_feedthrough_in_initialisation_mode_sees_new_parameters(instantiate) -> None:
    inst = instantiate("Actuator", initialize=False)
    inst.fmu.enterInitializationMode()
    inst.set({"u_M[1]": 5.0, "zeta_r[2]": 0.5, "v[1]": 20.0, "v[2]": 2.0})
    got, _ = read(inst)
    want, _ = expected(0.0, [20.0, 2.0], *model_of({"u_M[1]": 5.0, "zeta_r[2]": 0.5}), None)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)
    inst.fmu.exitInitializationMode()
    np.testing.assert_allclose(read(inst)[0], want, rtol=1e-13, atol=1e-14)
    inst.fmu.terminate()


def test_start_inside_a_window(instantiate) -> None:
    inst = instantiate("Actuator", {"v[1]": 15.0, "v[2]": -6.0}, start_time=14.0)
    got, n = read(inst)
    want, _ = expected(14.0, [15.0, -6.0], *model_of({}), None)
    assert n == 2
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-14)


# -- faults over time -----------------------------------------------------------------------
def compare_run(instantiate, start: dict, h: float, n: int) -> list[int]:
    inst = instantiate("Actuator", start)
    p, windows = model_of(start)
    state = am.FaultState()
    seen = []
    for k, (got, n_got) in enumerate(run(inst, 0, n, h)):
        want, n_want = expected(k * h, command(k), p, windows, state)
        assert n_got == n_want, (k, n_got, n_want)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13, err_msg=f"k = {k}")
        seen.append(n_got)
    return seen


def test_paper_schedule_matches_model(instantiate) -> None:
    h = 0.01
    seen = compare_run(instantiate, {}, h, 2000)
    # start inclusive, stop exclusive, at the grid points t = k h
    assert seen[499:501] == [0, 1] and seen[999:1001] == [1, 0]
    assert seen[1299:1301] == [0, 2] and seen[1799:1801] == [2, 0]


def test_every_fault_kind_matches_model(instantiate) -> None:
    seen = compare_run(instantiate, ALL_KINDS, 0.01, 200)
    assert [seen[k] for k in (19, 20, 59, 60, 109, 110, 149, 150, 169, 170)] == \
        [0, 1, 0, 2, 0, 3, 0, 4, 4, 0]


def test_stuck_and_float_semantics(instantiate) -> None:
    h = 0.01
    inst = instantiate("Actuator", ALL_KINDS)
    out = run(inst, 0, 200, h)
    tau = np.array([o[0][2:4] for o in out])
    tsd = np.array([o[0][0:2] for o in out])
    # stuck on [1.1, 1.4): tau held at tau_sd of the opening point, while tau_sd moves
    np.testing.assert_array_equal(tau[110:140], np.tile(tsd[110], (30, 1)))
    assert np.ptp(tsd[110:140, 0]) > 1.0
    np.testing.assert_array_equal(tau[140], tsd[140])  # released at stop
    # float on [1.5, 1.7): no torque at all
    np.testing.assert_array_equal(tau[150:170], np.zeros((20, 2)))


def test_stuck_latch_ignores_repeated_reads(instantiate) -> None:
    """The held torque is the one for the v in force at doStep, however often v was set."""
    h = 0.01
    inst = instantiate("Actuator", ALL_KINDS)
    run(inst, 0, 110, h)
    for v in ([9.0, 9.0], [-9.0, 4.0], [14.0, 2.0]):  # a master iterating at t = 1.1
        inst.set(dict(zip(itf.INPUTS, v)))
        read(inst)
    held = read(inst)[0][0:2]
    inst.fmu.doStep(110 * h, h)
    inst.set({"v[1]": 0.0, "v[2]": 0.0})
    assert read(inst)[0][2:4] == held


# -- refusals --------------------------------------------------------------------------------
def test_bad_schedule_refused_with_every_problem_named(instantiate) -> None:
    bad = {"fault[1].stop": 4.0, "fault[2].D[1]": 1.5, "fault[3].enabled": True,
           "fault[3].start": 14.0, "fault[3].stop": 15.0, "fault[4].enabled": True,
           "fault[4].start": 30.0, "fault[4].stop": 31.0, "fault[4].omega[2]": math.inf,
           "fault[4].kind": 9}
    inst = instantiate("Actuator", bad, initialize=False)
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    log = inst.log_text()
    for fragment in ("fault[1].stop = 4.0 is before fault[1].start = 5.0",
                     "fault[2].D[1] = 1.5 must be in [0, 1]",
                     "fault[2] [13.0, 18.0) overlaps fault[3] starting at 14.0",
                     "fault[4].omega[2] = inf must be finite",
                     "fault[4].kind = 9 must be one of abrupt, incipient, stuck, float"):
        assert fragment in log, log
    assert "5 invalid parameter(s)" in log


def test_bad_actuator_parameter_refused(instantiate) -> None:
    inst = instantiate("Actuator", {"u_M[2]": 0.0, "r[1]": -1.0}, initialize=False)
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    log = inst.log_text()
    assert "u_M[2] = 0.0 must be finite and > 0" in log
    assert "r[1] = -1.0 must be finite and > 0" in log


def test_disabled_bad_window_is_accepted(instantiate) -> None:
    inst = instantiate("Actuator", {"fault[4].start": 3.0, "fault[4].stop": 1.0,
                                    "fault[4].D[1]": 7.0})
    assert read(inst)[1] == 0


def test_non_finite_v_discards_step_with_message(instantiate) -> None:
    inst = instantiate("Actuator")
    inst.set({"v[1]": math.nan})
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, 1e-3)
    assert "input v is not finite" in inst.log_text()
    inst.set({"v[1]": 1.0})
    inst.fmu.doStep(0.0, 1e-3)  # a finite input lets it go on


# -- FMU state -------------------------------------------------------------------------------
@pytest.mark.parametrize("k_state", [105, 120], ids=["before-latch", "while-stuck"])
def test_state_round_trip_bit_identical_with_stuck_latch(instantiate, k_state: int) -> None:
    h = 0.01
    inst = instantiate("Actuator", ALL_KINDS)
    run(inst, 0, k_state, h)
    state = inst.fmu.getFMUstate()
    first = run(inst, k_state, 60, h)
    inst.fmu.setFMUstate(state)
    again = run(inst, k_state, 60, h)
    inst.fmu.freeFMUstate(state)
    assert again == first
    assert {n for _, n in first} >= {3}  # the stuck window is part of what was replayed


def test_serialized_state_carries_latch_to_fresh_instance(fmus, instantiate) -> None:
    h = 0.01
    a = instantiate("Actuator", ALL_KINDS, instance_name="a")
    run(a, 0, 120, h)  # latched at t = 1.1
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    if fmus.flavour == "python":  # pythonfmu's state is JSON (design.md)
        assert json.loads(bytes(blob).decode("utf-8"))["extra"]["stuck_window"] == 3
    b = instantiate("Actuator", ALL_KINDS, instance_name="b")
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert run(b, 120, 40, h) == run(a, 120, 40, h)


def test_two_instances_with_different_parameters(instantiate) -> None:
    h = 0.01
    other = {"u_M[1]": 5.0, "k[2]": 2.0, "zeta_r[2]": 0.5, "fault[1].start": 0.1,
             "fault[1].D[1]": 0.9, "fault[3].enabled": True, "fault[3].start": 0.0,
             "fault[3].stop": 0.05, "fault[3].kind": KIND["float"]}
    a = instantiate("Actuator", ALL_KINDS, instance_name="a")
    b = instantiate("Actuator", other, instance_name="b")
    models = [(a, *model_of(ALL_KINDS), am.FaultState()), (b, *model_of(other), am.FaultState())]
    for k in range(200):
        for j, (inst, p, windows, state) in enumerate(models):
            v = command(k + 37 * j)
            inst.set(dict(zip(itf.INPUTS, v)))
            got, n = read(inst)
            want, n_want = expected(k * h, v, p, windows, state)
            assert n == n_want
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
        for inst, *_ in models:
            inst.fmu.doStep(k * h, h)
