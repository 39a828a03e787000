"""Model Exchange of the native FMUs, tried by importers: fmpy ``simulate_fmu`` with
``fmi_type='ModelExchange'`` (CVode and Euler) against the same FMU's Co-Simulation,
FMU states and two instances in ME, the validator with both interfaces and the ME-only
copy (:func:`ftcosim.fmubuild.me_description.me_only_copy`).

Built-FMU contract layer: every FMU is built once per module into tmp_path. The bounds
are measured figures with a margin (see components/native/README.md, "Model Exchange").
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from collections.abc import Callable
from ctypes import POINTER, c_double
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.me_description import cs_only_copy, me_only_copy
from ftcosim.fmubuild.native import build_native

NAMES = ("Plant", "Reference", "Actuator", "Controller")
PLANT_OUT = ["q[1]", "q[2]", "dq[1]", "dq[2]"]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, int], Path]:
    root = tmp_path_factory.mktemp("me_fmus")
    done: dict[tuple[str, int], Path] = {}

    def get(name: str, fmi: int) -> Path:
        if (name, fmi) not in done:
            done[name, fmi] = build_native(name, root / f"fmi{fmi}", fmi=fmi)
        return done[name, fmi]

    return get


def _max_diff(a: np.ndarray, b: np.ndarray, names: list[str]) -> float:
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in names)


def _on_grid(me: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The ME rows at the grid times (after an event: the row after it)."""
    idx = np.searchsorted(me["time"], grid + 1e-12, side="right") - 1
    assert np.allclose(me["time"][idx], grid, rtol=0, atol=1e-12)
    return me[idx]


# -- validator and the one-interface copies ----------------------------------------------
@pytest.mark.parametrize("fmi", (2, 3))
@pytest.mark.parametrize("name", NAMES)
def test_both_interfaces_validate(name: str, fmi: int, built: Callable, tmp_path: Path) -> None:
    fmu = built(name, fmi)
    md = read_model_description(str(fmu))
    assert md.modelExchange is not None and md.coSimulation is not None
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == name
    # build_native already refuses an FMU the validator finds a problem in (that check
    # takes 6 s of CPU for the Controller's 2076 extra variables: not repeated here)
    me = me_only_copy(fmu, tmp_path / f"{name}ME.fmu")
    cs = cs_only_copy(fmu, tmp_path / f"{name}CS.fmu")
    for copy, has_me in ((me, True), (cs, False)):
        if name == "Controller":
            # the copy's description is the validated original's without one element
            assert _without_interface(copy) == _without_interface(fmu)
        else:
            assert validate_fmu(str(copy)) == []
        mdc = read_model_description(str(copy))
        assert (mdc.modelExchange is not None) is has_me
        assert (mdc.coSimulation is not None) is not has_me
        with zipfile.ZipFile(copy) as a, zipfile.ZipFile(fmu) as b:
            assert sorted(a.namelist()) == sorted(b.namelist())
            assert all(a.read(n) == b.read(n) for n in a.namelist()
                       if n != "modelDescription.xml")


def _without_interface(fmu: Path) -> bytes:
    """The model description's XML with both interface elements removed, canonical."""
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    for tag in ("ModelExchange", "CoSimulation"):
        for el in root.findall(tag):
            root.remove(el)
    return ET.canonicalize(ET.tostring(root), strip_text=True).encode()


def test_me_only_copy_needs_an_me_element(built: Callable, tmp_path: Path) -> None:
    cs = cs_only_copy(built("Plant", 2), tmp_path / "PlantCS.fmu")
    with pytest.raises(ValueError, match="has no <ModelExchange> element"):
        me_only_copy(cs, tmp_path / "again.fmu")


# -- Plant: eq. 8 through CVode and Euler ---------------------------------------------------
def _plant_reference(fmu: Path, stop: float) -> np.ndarray:
    """The CS plant at substeps of 1e-5 s: within 1e-12 rad of the exact solution here."""
    return simulate_fmu(str(fmu), fmi_type="CoSimulation", step_size=1e-3, stop_time=stop,
                        output=PLANT_OUT, output_interval=1e-3, start_values={"h_max": 1e-5})


@pytest.mark.parametrize("fmi", (2, 3))
def test_plant_cvode_matches_cs_to_its_tolerance(fmi: int, built: Callable) -> None:
    """Free motion from eq. 51 over 2 s (the double pendulum amplifies every error):
    measured max |x_ME - x_ref| = 4.6e-3 (rtol 1e-6), 6.5e-5 (1e-8), 9.1e-7 (1e-10);
    the default CS run (h_max = 1 ms) is within 2.2e-8 of the reference."""
    fmu = built("Plant", fmi)
    ref = _plant_reference(fmu, 2.0)
    errors = []
    for rtol, bound in ((1e-8, 2e-4), (1e-10, 3e-6)):
        me = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode",
                          relative_tolerance=rtol, stop_time=2.0, output=PLANT_OUT,
                          output_interval=1e-3)
        me = _on_grid(me, ref["time"])
        errors.append(_max_diff(me, ref, PLANT_OUT))
        assert errors[-1] <= bound, (rtol, errors[-1])
    assert errors[1] < errors[0] / 10  # tighter tolerance, closer result


@pytest.mark.parametrize("fmi", (2, 3))
def test_plant_euler_converges_to_cs_at_first_order(fmi: int, built: Callable) -> None:
    """fmpy's Euler steps from output point to output point (its step is the output
    interval). Measured over 0.5 s: 2.46e-2 at h = 1e-4, 2.47e-3 at 1e-5."""
    fmu = built("Plant", fmi)
    ref = _plant_reference(fmu, 0.5)
    errors = []
    for h in (2e-4, 1e-4):
        eu = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="Euler", step_size=h,
                          output_interval=h, stop_time=0.5, output=PLANT_OUT)
        errors.append(_max_diff(_on_grid(eu, ref["time"]), ref, PLANT_OUT))
    assert errors[1] <= 0.05, errors
    assert 1.7 <= errors[0] / errors[1] <= 2.3, errors  # first order: half the step, half


# -- Reference and Actuator: no states, the same numbers ------------------------------------
@pytest.mark.parametrize("solver", ("CVode", "Euler"))
@pytest.mark.parametrize("fmi", (2, 3))
def test_reference_me_equals_cs(fmi: int, solver: str, built: Callable) -> None:
    fmu = str(built("Reference", fmi))
    outs = [v.name for v in read_model_description(fmu).modelVariables
            if v.causality == "output"]
    kw = dict(stop_time=2.0, output=outs, output_interval=1e-3,
              start_values={"amp[1]": 0.3, "omega[2]": 3.0, "phase[1]": 0.2})
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", step_size=1e-3, **kw)
    me = simulate_fmu(fmu, fmi_type="ModelExchange", solver=solver, **kw)
    assert len(me) == len(cs)
    assert _max_diff(me, cs, outs) == 0.0  # a function of time: bit for bit


ACTUATOR_FAULTS = {
    "fault[1].enabled": True, "fault[1].kind": 3, "fault[1].start": 0.3, "fault[1].stop": 0.6,
    "fault[2].enabled": True, "fault[2].kind": 2, "fault[2].start": 0.7,
    "fault[2].stop": 0.9, "fault[2].ramp": 0.1, "fault[2].D[1]": 0.5,
    "fault[3].enabled": True, "fault[3].kind": 4, "fault[3].start": 0.95,
    "fault[3].stop": 1.0,
}


@pytest.mark.parametrize("solver", ("CVode", "Euler"))
@pytest.mark.parametrize("fmi", (2, 3))
def test_actuator_me_equals_cs_with_every_fault_kind(fmi: int, solver: str,
                                                     built: Callable) -> None:
    """A held command (fmpy's CS records the outputs before the next input, ME after:
    a varying command would compare different instants)."""
    fmu = str(built("Actuator", fmi))
    outs = [v.name for v in read_model_description(fmu).modelVariables
            if v.causality == "output"]
    kw = dict(stop_time=1.0, output=outs, output_interval=1e-3,
              start_values={**ACTUATOR_FAULTS, "v[1]": 2.5, "v[2]": -1.5})
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", step_size=1e-3, **kw)
    me = _on_grid(simulate_fmu(fmu, fmi_type="ModelExchange", solver=solver, **kw),
                  cs["time"])
    assert _max_diff(me, cs, outs) == 0.0
    assert set(np.unique(me["fault_active"])) == {0, 1, 2, 3}


@pytest.mark.parametrize("fmi", (2, 3))
def test_actuator_me_latches_the_stuck_torque_at_the_time_event(fmi: int,
                                                                built: Callable) -> None:
    """A varying command: during the stuck window tau holds tau_sd at its start (the
    time event at t = 0.3), while tau_sd follows v."""
    fmu = str(built("Actuator", fmi))
    t = np.linspace(0.0, 1.0, 1001)
    sig = np.array(list(zip(t, 30 * np.sin(5 * t), 20 * np.cos(3 * t))),
                   dtype=[("time", float), ("v[1]", float), ("v[2]", float)])
    me = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode", stop_time=1.0,
                      output=["tau[1]", "tau[2]", "tau_sd[1]", "fault_active"],
                      output_interval=1e-3, start_values=ACTUATOR_FAULTS, input=sig)
    stuck = me[(me["time"] >= 0.3) & (me["time"] < 0.6)]
    at_start = stuck[0]
    assert at_start["time"] == 0.3 and at_start["tau[1]"] == at_start["tau_sd[1]"]
    assert np.all(stuck["fault_active"] == 1)
    for j in ("tau[1]", "tau[2]"):  # tau = tau_sd + (stuck - tau_sd): to rounding
        assert np.max(np.abs(stuck[j] - at_start[j])) <= 1e-14, j
    assert np.ptp(stuck["tau_sd[1]"]) > 1.0  # the command did move
    after = me[me["time"] >= 0.6]
    assert np.all(after[after["time"] < 0.7]["fault_active"] == 0)


# -- Controller: 1032 states, the CS step holds S and p_SD(v) over each step ----------------
CTRL_OUT = ["v[1]", "v[2]", "a2O[1]", "a2O[2]", "Lambda_hat[1]", "chi[1]", "norm_W",
            "norm_Wtau"]
CTRL_INPUTS = {"q[1]": 0.05, "q[2]": 1.0, "yd[2]": 1.01, "dq[1]": 0.02, "tau_sd[1]": 0.5}


def _controller_cs(fmu: str, h: float) -> np.ndarray:
    """Communication step h = h_max (fmpy's CS steps at its output interval)."""
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", step_size=h, stop_time=0.2,
                      output=CTRL_OUT, output_interval=h,
                      start_values={**CTRL_INPUTS, "h_max": h})
    grid = np.round(np.arange(0.0, 0.2 + 1e-9, 1e-3), 12)
    return cs[np.searchsorted(cs["time"], grid - 1e-12)]


@pytest.mark.parametrize("fmi", (2, 3))
def test_controller_cs_converges_to_cvode_at_first_order(fmi: int, built: Callable) -> None:
    """Held inputs, 0.2 s. The CS step holds S(Z), S(Z_tau), p_SD(v) and the frozen
    joints at its start: an O(h) difference to the continuous law ME solves. Measured
    max |v_ME - v_CS| = 4.8e-2 (h = 1e-4), 5.0e-3 (h = 1e-5); CVode at rtol 1e-10."""
    fmu = str(built("Controller", fmi))
    me = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                      stop_time=0.2, output=CTRL_OUT, output_interval=1e-3,
                      start_values=CTRL_INPUTS)
    errors = []
    for h in (1e-4, 1e-5):
        cs = _controller_cs(fmu, h)
        errors.append(_max_diff(_on_grid(me, cs["time"]), cs, CTRL_OUT))
    assert errors[1] <= 1e-2, errors
    assert 7.0 <= errors[0] / errors[1] <= 13.0, errors  # first order in h


@pytest.mark.parametrize("fmi", (2, 3))
def test_controller_euler_converges_to_cvode(fmi: int, built: Callable) -> None:
    fmu = str(built("Controller", fmi))
    kw = dict(stop_time=0.2, output=CTRL_OUT, start_values=CTRL_INPUTS)
    ref = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode",
                       relative_tolerance=1e-10, output_interval=1e-3, **kw)
    grid = np.round(np.arange(0.0, 0.2 + 1e-9, 1e-3), 12)
    ref = _on_grid(ref, grid)
    errors = []
    for h in (2e-4, 1e-4):
        eu = simulate_fmu(fmu, fmi_type="ModelExchange", solver="Euler", step_size=h,
                          output_interval=h, **kw)
        errors.append(_max_diff(_on_grid(eu, grid), ref, CTRL_OUT))
    assert 1.6 <= errors[0] / errors[1] <= 2.4, errors


@pytest.mark.parametrize("fmi", (2, 3))
def test_controller_pd_samples_at_time_events(fmi: int, built: Callable) -> None:
    """Mode pd: the PD torque is sampled and held at t0 + k h_max (time events); with
    held inputs and h = h_max ME and CS give the same numbers."""
    fmu = str(built("Controller", fmi))
    sv = {**CTRL_INPUTS, "mode": 5, "h_max": 1e-3}
    kw = dict(stop_time=0.05, output=["v[1]", "v[2]"], output_interval=1e-3, start_values=sv)
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", step_size=1e-3, **kw)
    me = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode", **kw)
    assert _max_diff(_on_grid(me, cs["time"]), cs, ["v[1]", "v[2]"]) == 0.0
    assert cs["v[1]"][-1] != 0.0


# -- FMU states and two instances in Model Exchange -----------------------------------------
def _me_instance(fmu: Path, fmi: int, name: str) -> tuple[object, dict[str, int]]:
    md = read_model_description(str(fmu))
    from fmpy import extract

    unzipped = extract(str(fmu))
    cls = FMU2Model if fmi == 2 else FMU3Model
    inst = cls(guid=md.guid, unzipDirectory=unzipped,
               modelIdentifier=md.modelExchange.modelIdentifier, instanceName=name)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if fmi == 2:
        inst.instantiate()
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
    else:
        inst.instantiate()
        inst.enterInitializationMode(startTime=0.0)
    inst.exitInitializationMode()
    if fmi == 2:
        inst.newDiscreteStates()
    else:
        inst.updateDiscreteStates()
    inst.enterContinuousTimeMode()
    return inst, vr


def _ptr(x: np.ndarray) -> object:
    return x.ctypes.data_as(POINTER(c_double))


def _states(inst: object, n: int) -> np.ndarray:
    x = np.zeros(n)
    inst.getContinuousStates(_ptr(x), n)
    return x


def _derivatives(inst: object, fmi: int, n: int) -> np.ndarray:
    dx = np.zeros(n)
    (inst.getDerivatives if fmi == 2 else inst.getContinuousStateDerivatives)(_ptr(dx), n)
    return dx


def _euler(inst: object, fmi: int, n: int, t0: float, steps: int, h: float) -> None:
    for k in range(1, steps + 1):
        x = _states(inst, n) + h * _derivatives(inst, fmi, n)
        inst.setTime(t0 + k * h)
        inst.setContinuousStates(_ptr(x), n)


@pytest.mark.parametrize("fmi", (2, 3))
def test_plant_me_fmu_state_round_trip(fmi: int, built: Callable) -> None:
    fmu = built("Plant", fmi)
    inst, vr = _me_instance(fmu, fmi, "a")
    try:
        inst.setReal([vr["tau[1]"]], [1.5]) if fmi == 2 else inst.setFloat64([vr["tau[1]"]], [1.5])
        _euler(inst, fmi, 4, 0.0, 10, 1e-3)
        saved = inst.getFMUState()
        blob = inst.serializeFMUState(saved)
        x_saved = _states(inst, 4)
        _euler(inst, fmi, 4, 0.01, 10, 1e-3)
        x_later = _states(inst, 4)
        assert not np.array_equal(x_later, x_saved)
        inst.setFMUState(saved)
        assert np.array_equal(_states(inst, 4), x_saved)
        _euler(inst, fmi, 4, 0.01, 10, 1e-3)  # the same path again, bit for bit
        assert np.array_equal(_states(inst, 4), x_later)
        restored = inst.deserializeFMUState(blob)
        inst.setFMUState(restored)
        assert np.array_equal(_states(inst, 4), x_saved)
        get = inst.getReal if fmi == 2 else inst.getFloat64
        assert np.array_equal(get([vr[n] for n in PLANT_OUT]), x_saved)  # q, dq are x
        inst.freeFMUState(saved)
        inst.freeFMUState(restored)
    finally:
        inst.terminate()
        inst.freeInstance()


@pytest.mark.parametrize("fmi", (2, 3))
def test_two_plant_me_instances_in_one_process(fmi: int, built: Callable) -> None:
    fmu = built("Plant", fmi)
    a, vr = _me_instance(fmu, fmi, "a")
    b, _ = _me_instance(fmu, fmi, "b")
    try:
        setter = "setReal" if fmi == 2 else "setFloat64"
        getattr(b, setter)([vr["tau[2]"]], [-2.0])
        for k in range(1, 21):  # interleaved
            for inst in (a, b):
                _euler(inst, fmi, 4, (k - 1) * 1e-3, 1, 1e-3)
        xa = _states(a, 4)
        xb = _states(b, 4)
        alone, _ = _me_instance(fmu, fmi, "alone")
        try:
            _euler(alone, fmi, 4, 0.0, 20, 1e-3)
            assert np.array_equal(_states(alone, 4), xa)
        finally:
            alone.terminate()
            alone.freeInstance()
        assert not np.array_equal(xa, xb)
    finally:
        for inst in (a, b):
            inst.terminate()
            inst.freeInstance()


# -- the plain C host: fixed-step Euler with time and state events, env -i, valgrind --------
HOST_SOURCE = Path(__file__).parent / "c_host" / "me_host.c"
VALGRIND = shutil.which("valgrind")


@pytest.fixture(scope="module")
def me_hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    from ftcosim.fmubuild.native import fmi_headers

    out = tmp_path_factory.mktemp("me_host")
    hosts = {}
    for fmi in (2, 3):
        exe = out / f"me_host{fmi}"
        cmd = ["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-pedantic", "-Werror",
               f"-DFMI_VERSION={fmi}", f"-I{fmi_headers()}", str(HOST_SOURCE), "-o",
               str(exe), "-ldl"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        hosts[fmi] = exe
    return hosts


def _host_cmd(host: Path, fmu: Path, fmi: int, h: float, stop: float,
              sets: dict[str, float], tmp: Path) -> list[str]:
    md = read_model_description(str(fmu))
    unzipped = tmp / f"{md.modelName}{fmi}"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    folder = "linux64" if fmi == 2 else "x86_64-linux"
    binary = unzipped / "binaries" / folder / f"{md.modelName}.so"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return ["env", "-i", str(host), str(binary), md.guid, repr(h), repr(stop),
            str(md.numberOfContinuousStates), str(md.numberOfEventIndicators),
            *(f"{vr[n]}={x!r}" for n, x in sets.items())]


def _host_run(cmd: list[str], valgrind: bool = False) -> tuple[np.ndarray, tuple[int, int]]:
    if valgrind:
        cmd = [*cmd[:2], VALGRIND, "--error-exitcode=99", "--leak-check=full",
               "--errors-for-leak-kinds=all", "-q", *cmd[2:]]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    events = tuple(int(w) for w in lines[-1].split()[1:])
    return np.array([[float(w) for w in line.split()] for line in lines[:-1]]), events


@pytest.mark.parametrize("fmi", (2, 3))
def test_c_host_plant_euler_equals_fmpy_loop(fmi: int, built: Callable, me_hosts: dict,
                                             tmp_path: Path) -> None:
    """The C host and the same Euler loop over fmpy give the same doubles."""
    fmu = built("Plant", fmi)
    rows, events = _host_run(_host_cmd(me_hosts[fmi], fmu, fmi, 1e-3, 0.05,
                                       {"tau[1]": 1.5}, tmp_path))
    assert events == (0, 0) and rows.shape == (50, 5)
    inst, vr = _me_instance(fmu, fmi, "py")
    try:
        (inst.setReal if fmi == 2 else inst.setFloat64)([vr["tau[1]"]], [1.5])
        for k in range(1, 51):
            t, t_prev = k * 1e-3, (k - 1) * 1e-3
            x = _states(inst, 4) + (t - t_prev) * _derivatives(inst, fmi, 4)
            inst.setTime(t)
            inst.setContinuousStates(_ptr(x), 4)
            assert rows[k - 1, 0] == t and np.array_equal(rows[k - 1, 1:], x), k
    finally:
        inst.terminate()
        inst.freeInstance()


@pytest.mark.parametrize("fmi", (2, 3))
def test_c_host_controller_state_event_under_valgrind(fmi: int, built: Callable,
                                                      me_hosts: dict, tmp_path: Path) -> None:
    """|e1| = 0.8 meets b1(t) = 0.8 exp(-5 t) + 0.2 at t = ln(4/3)/5 = 0.0575 s: a state
    event (barrier_reached latches), the second the host counts (another indicator
    crosses before 0.05 s); memcheck finds no error and no leak. 70 steps: memcheck runs
    the 1036-state controller some 50 times slower."""
    if VALGRIND is None:
        pytest.skip("valgrind is not installed")
    fmu = built("Controller", fmi)
    cmd = _host_cmd(me_hosts[fmi], fmu, fmi, 1e-3, 0.07, {"q[1]": 0.8}, tmp_path)
    rows, events = _host_run(cmd, valgrind=True)
    assert events[0] == 0 and events[1] >= 2  # no time events outside mode pd
    assert rows.shape == (70, 1033) and np.all(np.isfinite(rows))
    plain, _ = _host_run(cmd)
    assert np.array_equal(rows, plain)  # valgrind's CPU gives the same doubles
