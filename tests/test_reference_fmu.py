"""The built Reference FMU against the pure model: yd, dyd, ddyd at each communication time."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from components.reference import reference_interface as itf
from components.reference import reference_model as rm

OTHER = {"amp[1]": 0.5, "omega[1]": 2.0, "phase[2]": 0.0, "offset[2]": -0.3}


def params_of(start: dict) -> rm.ReferenceParams:
    values = {r["name"]: r["start"] for r in itf.VARIABLES if r["causality"] == "parameter"}
    values.update(start)
    return rm.ReferenceParams(**{p: tuple(values[n] for n in itf.param_names(p))
                                 for p in itf.PARAMS})


def expected(t: float, p: rm.ReferenceParams) -> list[float]:
    return [float(x) for a in rm.reference(t, p) for x in a]


def test_outputs_depend_on_nothing(fmus) -> None:
    _, md = fmus.unzipped("Reference")
    assert {u.variable.name: list(u.dependencies) for u in md.outputs} == {
        n: [] for n in itf.OUTPUTS}
    assert md.coSimulation.canGetAndSetFMUstate


@pytest.mark.parametrize("start_time", [0.0, 2.5])
def test_outputs_at_start_time_before_any_step(instantiate, start_time: float) -> None:
    inst = instantiate("Reference", start_time=start_time)
    np.testing.assert_allclose(inst.get(itf.OUTPUTS), expected(start_time, params_of({})),
                               rtol=1e-15, atol=1e-15)


def test_initialisation_mode_sees_new_parameters(instantiate) -> None:
    inst = instantiate("Reference", initialize=False, start_time=1.0)
    inst.fmu.enterInitializationMode()
    inst.set(OTHER)
    want = expected(1.0, params_of(OTHER))
    np.testing.assert_allclose(inst.get(itf.OUTPUTS), want, rtol=1e-15, atol=1e-15)
    inst.fmu.exitInitializationMode()
    np.testing.assert_allclose(inst.get(itf.OUTPUTS), want, rtol=1e-15, atol=1e-15)
    inst.fmu.terminate()


@pytest.mark.parametrize("start", [{}, OTHER], ids=["default", "other"])
def test_trajectory_matches_model(instantiate, start: dict) -> None:
    h, n = 1e-3, 2000
    inst = instantiate("Reference", start)
    p = params_of(start)
    for k in range(n):
        inst.fmu.doStep(k * h, h)
        np.testing.assert_allclose(inst.get(itf.OUTPUTS), expected((k + 1) * h, p),
                                   rtol=1e-13, atol=1e-13, err_msg=f"k = {k}")


def test_default_is_sin_cos(instantiate) -> None:
    inst = instantiate("Reference")
    inst.fmu.doStep(0.0, 0.7)
    t = 0.7
    np.testing.assert_allclose(inst.get(itf.OUTPUTS),
                               [math.sin(t), math.cos(t), math.cos(t), -math.sin(t),
                                -math.sin(t), -math.cos(t)], rtol=0, atol=1e-15)


def test_non_finite_parameter_refused_with_names(instantiate) -> None:
    inst = instantiate("Reference", {"omega[2]": math.inf, "amp[1]": math.nan},
                       initialize=False)
    inst.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    log = inst.log_text()
    assert "amp[1] = nan must be finite" in log and "omega[2] = inf must be finite" in log


def test_state_round_trip_bit_identical(instantiate) -> None:
    h = 1e-3
    inst = instantiate("Reference", OTHER)
    for k in range(100):
        inst.fmu.doStep(k * h, h)
    at_100 = inst.get(itf.OUTPUTS)
    state = inst.fmu.getFMUstate()

    def run() -> list[list[float]]:
        out = []
        for k in range(100, 150):
            inst.fmu.doStep(k * h, h)
            out.append(inst.get(itf.OUTPUTS))
        return out

    first = run()
    assert first[-1] != at_100
    inst.fmu.setFMUstate(state)
    # The outputs depend on the FMU's time only, and doStep passes the time: the steps
    # alone cannot show a restore that did nothing. Read before any step: back at t = 0.1.
    assert inst.get(itf.OUTPUTS) == at_100
    assert run() == first
    inst.fmu.freeFMUstate(state)


def test_state_restores_time_and_parameters_set_in_initialisation(instantiate) -> None:
    h = 1e-2
    a = instantiate("Reference", OTHER, instance_name="a")
    for k in range(10):
        a.fmu.doStep(k * h, h)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    b = instantiate("Reference", instance_name="b")  # default parameters, at t = 0
    copy = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(copy)
    b.fmu.freeFMUstate(copy)
    np.testing.assert_allclose(b.get(itf.OUTPUTS), expected(10 * h, params_of(OTHER)),
                               rtol=1e-13, atol=1e-13)
    b.fmu.doStep(10 * h, h)
    np.testing.assert_allclose(b.get(itf.OUTPUTS), expected(11 * h, params_of(OTHER)),
                               rtol=1e-13, atol=1e-13)


def test_two_instances_with_different_parameters(instantiate) -> None:
    h = 1e-2
    a = instantiate("Reference", instance_name="a")
    b = instantiate("Reference", OTHER, instance_name="b")
    pa, pb = params_of({}), params_of(OTHER)
    for k in range(100):
        a.fmu.doStep(k * h, h)
        b.fmu.doStep(k * h, h)
        t = (k + 1) * h
        np.testing.assert_allclose(b.get(itf.OUTPUTS), expected(t, pb), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(a.get(itf.OUTPUTS), expected(t, pa), rtol=1e-13, atol=1e-13)
