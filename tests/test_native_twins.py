"""Native C FMU against its pythonfmu twin: same inputs, parameters, steps, same outputs.

The Python models are the executable specification; the native FMUs compute the same
equations with the same integration schemes. Each component is driven open loop with
random inputs, parameters and step sizes (0.1-20 ms, t_k = k h) through fmpy, both
flavours in one process, and every output is compared after every step.
"""
from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import FmuBuilds, Instance, open_instance

from components.actuator import actuator_interface as aitf
from components.controller import controller_model as cm

#: Relative agreement required of every output (issue: "agree to rounding").
RTOL = 1e-12
STEPS = (1e-4, 5e-4, 1e-3, 3.7e-3, 1e-2, 2e-2)


@pytest.fixture(scope="module")
def twins(native_fmus: FmuBuilds, python_fmus: FmuBuilds) -> dict[str, FmuBuilds]:
    """The session's builds of both flavours (built once, shared with the other tests)."""
    return {"native": native_fmus, "python": python_fmus}


@pytest.fixture
def pair(twins: dict[str, FmuBuilds]) -> Iterator:
    """``pair(name, start_values)`` -> (native, python) instances, initialised at t0 = 0."""
    opened: list[Instance] = []

    def make(name: str, start: dict) -> tuple[Instance, Instance]:
        out = []
        for flavour in ("native", "python"):
            inst = open_instance(twins[flavour], name, f"{flavour}-{name}")
            opened.append(inst)
            inst.fmu.setupExperiment(startTime=0.0)
            inst.set(start)
            inst.fmu.enterInitializationMode()
            inst.fmu.exitInitializationMode()
            out.append(inst)
        return out[0], out[1]

    yield make
    for inst in opened:
        inst.fmu.terminate()
        inst.fmu.freeInstance()


def outputs(inst: Instance) -> tuple[list[str], list[str]]:
    reals = [v.name for v in inst.md.modelVariables
             if v.causality == "output" and v.type == "Real"]
    ints = [v.name for v in inst.md.modelVariables
            if v.causality == "output" and v.type in ("Integer", "Boolean")]
    return reals, ints


def read(inst: Instance) -> tuple[np.ndarray, list[int]]:
    reals, ints = outputs(inst)
    discrete = []
    for name in ints:
        var = next(v for v in inst.md.modelVariables if v.name == name)
        getter = inst.fmu.getBoolean if var.type == "Boolean" else inst.fmu.getInteger
        discrete.append(int(getter([inst.vr[name]])[0]))
    return np.array(inst.get(reals)), discrete


def run_pair(native: Instance, python: Instance, h: float, n: int,
             inputs) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001 - callable of k
    """Drive both with ``inputs(k)`` (a dict) for n steps; stacked Real outputs of each."""
    rows_n, rows_p = [], []
    for k in range(n):
        values = inputs(k)
        for inst in (native, python):
            if values:
                inst.set(values)
        for inst, rows in ((native, rows_n), (python, rows_p)):
            inst.fmu.doStep(k * h, h)
            reals, discrete = read(inst)
            rows.append(reals)
            if inst is python:
                assert discrete == read(native)[1], f"k = {k}: discrete outputs differ"
    return np.array(rows_n), np.array(rows_p)


def assert_twins(got: np.ndarray, want: np.ndarray, names: list[str]) -> float:
    """Every column equal to RTOL relative (to the column's scale near zero); worst error."""
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(want))
    scale = np.maximum(np.abs(want), np.max(np.abs(want), axis=0) * 1e-3 + 1e-300)
    rel = np.abs(got - want) / scale
    worst = np.unravel_index(np.argmax(rel), rel.shape)
    assert rel[worst] <= RTOL, (f"{names[worst[1]]} at step {worst[0]}: native "
                                f"{got[worst]!r}, python {want[worst]!r}")
    return float(rel[worst])


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("paper_eq50", [False, True])
def test_plant_twins(pair, record_property, seed: int, paper_eq50: bool) -> None:
    rng = np.random.default_rng(100 + seed)
    h = float(rng.choice(STEPS))
    start = {n: float(v * rng.uniform(0.7, 1.3)) for n, v in
             (("m1", 2.0), ("m2", 0.85), ("l1", 0.35), ("l2", 0.31), ("lc1", 0.175),
              ("lc2", 0.155), ("I1", 0.06125), ("I2", 0.0204))}
    start.update({"q0[1]": float(rng.uniform(-1, 1)), "q0[2]": float(rng.uniform(-1, 1)),
                  "dq0[1]": float(rng.uniform(-1, 1)), "h_max": float(rng.choice([2e-4, 1e-3])),
                  "paper_eq50": paper_eq50})
    native, python = pair("Plant", start)
    torques = rng.uniform(-3.0, 3.0, size=(200, 4))
    names = ("tau[1]", "tau[2]", "tau_ext[1]", "tau_ext[2]")
    got, want = run_pair(native, python, h, 200,
                         lambda k: dict(zip(names, map(float, torques[k]))))
    record_property("worst_rel", assert_twins(got, want, outputs(native)[0]))


@pytest.mark.parametrize("seed", range(4))
def test_actuator_twins(pair, record_property, seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    h = float(rng.choice([1e-3, 3.7e-3, 1e-2]))
    start: dict = {f"{p}[{j}]": float(v * rng.uniform(0.6, 1.4)) for p, vals in
                   (("u_M", (13.0, 10.0)), ("k", (1.0, 1.0)), ("r", (2.0, 3.0)),
                    ("zeta_l", (2.0, 1.0)), ("zeta_r", (10.0, 3.0)))
                   for j, v in zip((1, 2), vals)}
    # Four back-to-back windows of random kinds, edges off the grid.
    edges = np.sort(rng.uniform(0.0, 200 * h, size=5))
    for n in range(1, aitf.N_WINDOWS + 1):
        w = f"fault[{n}]"
        start.update({f"{w}.enabled": True, f"{w}.start": float(edges[n - 1]),
                      f"{w}.stop": float(edges[n]), f"{w}.kind": int(rng.integers(1, 5)),
                      f"{w}.ramp": float(rng.uniform(0.01, 0.5))})
        for j in (1, 2):
            start.update({f"{w}.D[{j}]": float(rng.uniform(0, 1)),
                          f"{w}.offset[{j}]": float(rng.uniform(-2, 2)),
                          f"{w}.amplitude[{j}]": float(rng.uniform(0, 2)),
                          f"{w}.omega[{j}]": float(rng.uniform(0, 10)),
                          f"{w}.phase[{j}]": float(rng.uniform(-3, 3))})
    native, python = pair("Actuator", start)
    v = rng.uniform(-30.0, 30.0, size=(200, 2))
    got, want = run_pair(native, python, h, 200,
                         lambda k: {"v[1]": float(v[k, 0]), "v[2]": float(v[k, 1])})
    record_property("worst_rel", assert_twins(got, want, outputs(native)[0]))


def controller_inputs(rng: np.random.Generator, h: float, n: int):  # noqa: ANN201
    """Smooth measured signals near the reference, and a torque that moves."""
    t = np.arange(n) * h
    wobble = rng.uniform(0.01, 0.08, size=(7, 2))
    phase = rng.uniform(0, 6, size=(7, 2))
    yd = np.stack([np.sin(t), np.cos(t)], axis=1)
    rows = {
        "yd": yd, "dyd": np.stack([np.cos(t), -np.sin(t)], axis=1),
        "ddyd": np.stack([-np.sin(t), -np.cos(t)], axis=1),
        "q": yd + wobble[0] * np.sin(3 * t[:, None] + phase[0]),
        "dq": np.stack([np.cos(t), -np.sin(t)], axis=1) + wobble[1] * 30 * np.cos(
            3 * t[:, None] + phase[1]),
        "tau_sd": 8.0 * np.sin(2 * t[:, None] + phase[2]),
        "phi": 2.0 * np.sin(5 * t[:, None] + phase[3]),
    }

    def at(k: int) -> dict:
        return {f"{name}[{j + 1}]": float(rows[name][k, j]) for name in rows for j in (0, 1)}

    return at


@pytest.mark.parametrize("mode", cm.MODES)
def test_controller_twins(pair, record_property, mode: str) -> None:
    rng = np.random.default_rng(300 + cm.MODES.index(mode))
    for h in (1e-4, 1e-3, 2e-2):  # 1, 1 and 20 Heun substeps
        n = 120
        start = {"mode": cm.MODES.index(mode) + 1, "paper_eq50": bool(rng.integers(0, 2)),
                 "K1[1]": float(rng.uniform(5, 9)), "Gamma": float(rng.uniform(5, 15)),
                 "rbf_width": float(rng.uniform(1.5, 3.0)), "a2O_from_a2I": True,
                 **controller_inputs(rng, h, n)(0)}
        native, python = pair("Controller", start)
        got, want = run_pair(native, python, h, n, controller_inputs(rng, h, n))
        record_property(f"worst_rel_h{h:g}", assert_twins(got, want, outputs(native)[0]))


@pytest.mark.parametrize("seed", range(2))
def test_reference_twins(pair, record_property, seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    start = {f"{p}[{j}]": float(rng.uniform(-2, 2)) for p in ("amp", "omega", "phase", "offset")
             for j in (1, 2)}
    native, python = pair("Reference", start)
    got, want = run_pair(native, python, float(rng.choice(STEPS)), 300, lambda k: {})
    record_property("worst_rel", assert_twins(got, want, outputs(native)[0]))


def test_the_comparison_can_fail(pair) -> None:
    """A different parameter in one twin must be caught (the checks above are not vacuous)."""
    native, python = pair("Plant", {})
    native.fmu.reset()
    native.fmu.setupExperiment(startTime=0.0)
    native.set({"m2": 0.85 * (1 + 1e-9)})
    native.fmu.enterInitializationMode()
    native.fmu.exitInitializationMode()
    got, want = run_pair(native, python, 1e-3, 50, lambda k: {"tau[1]": math.sin(k)})
    with pytest.raises(AssertionError):
        assert_twins(got, want, outputs(native)[0])
