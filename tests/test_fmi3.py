"""FMI 3.0: pythonfmu3 builds of the components, and FMI 3.0 slaves in the master.

The FMI 3 FMUs come from the same model and wrapper code as the FMI 2 ones
(``ftcosim.fmubuild.build3``), so the two must agree on the contract and, run by the master, on
every recorded value (bit for bit: the same Python arithmetic runs behind both APIs).
"""
from __future__ import annotations

import textwrap
import zipfile
from collections.abc import Callable
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import FmuBuilds, available, component_params
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.build import BuildError, load_interface
from ftcosim.fmubuild.build3 import build3_one, fmi3_script
from ftcosim.fmubuild.native import build_native
from ftcosim.master.runner import run
from ftcosim.master.variables import feedthrough_map

pytest.importorskip("pythonfmu3", reason="pythonfmu3 (extra 'fmi3') is not installed")

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def fmus3(fmus: FmuBuilds, tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Path]:
    """The FMI 3.0 build of the flavour under test (native C, or pythonfmu3)."""
    root = tmp_path_factory.mktemp(f"fmus3_{fmus.flavour}")
    built: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in built:
            built[name] = (build_native(name, root, fmi=3) if fmus.flavour == "native"
                           else build3_one(name, root))
        return built[name]

    return get


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def test_fmi3_script_rewrites_import_and_base() -> None:
    src = "import x\nfrom ftcfmu_support import InterfaceSlave, rk4_steps\n\n\nclass Plant(" \
          "InterfaceSlave):\n    pass\n"
    out = fmi3_script(src, "Plant")
    assert "from ftcfmu3_support import InterfaceSlave, rk4_steps, Fmi3Slave\n" in out
    assert "class Plant(InterfaceSlave, Fmi3Slave):" in out
    with pytest.raises(BuildError, match="class Other"):
        fmi3_script(src, "Other")


@pytest.mark.parametrize("name", component_params())
def test_fmi3_build_is_valid_and_has_the_fmi2_contract(name: str, fmus: FmuBuilds,
                                                       fmus3: Callable[[str], Path]) -> None:
    path3 = fmus3(name)
    assert validate_fmu(str(path3)) == []
    md3 = read_model_description(str(path3))
    md2 = read_model_description(str(fmus.path(name)))
    assert md3.fmiVersion == "3.0"
    assert md3.coSimulation.modelIdentifier == md2.coSimulation.modelIdentifier == name
    assert md3.coSimulation.needsExecutionTool is (fmus.flavour == "python")

    def contract(md):  # noqa: ANN001, ANN202 - fmpy types
        return [(v.name, v.causality, v.variability, v.unit, v.declaredType and
                 [(i.name, int(i.value)) for i in v.declaredType.items])
                for v in md.modelVariables if v.causality != "independent"]

    assert contract(md3) == contract(md2)
    assert feedthrough_map(md3) == feedthrough_map(md2)
    itf = load_interface(name)
    rows = [r for r in itf.VARIABLES if r["causality"] == "output"]
    # Model Exchange (native only) adds its states and derivatives (tests/test_me_native.py)
    table = {r["name"] for r in itf.VARIABLES}
    assert sorted(u.variable.name for u in md3.initialUnknowns if u.variable.name in table) \
        == sorted(r["name"] for r in rows if r.get("initial") != "exact")


def test_fmi3_plant_matches_fmi2_in_one_process(tmp_path: Path, fmus: FmuBuilds,
                                                fmus3: Callable[[str], Path]) -> None:
    """FMI 2 and FMI 3 instances of the same component side by side in one master run."""
    scenario = write(tmp_path / "mixed.toml", f"""
        [experiment]
        stop = 0.5
        step = 0.01
        algorithm = "jacobi"
        [components.p2]
        fmu = "{fmus.path('Plant')}"
        parameters = {{ paper_eq50 = true, "q0[2]" = 0.5 }}
        [components.p3]
        fmu = "{fmus3('Plant')}"
        parameters = {{ paper_eq50 = true, "q0[2]" = 0.5 }}
        [signals]
        "p2.tau" = {{ type = "ramp", slope = [1.0, -2.0] }}
        "p3.tau" = {{ type = "ramp", slope = [1.0, -2.0] }}
        "p2.tau_ext" = {{ type = "sine", amplitude = 0.5, offset = 1.0 }}
        "p3.tau_ext" = {{ type = "sine", amplitude = 0.5, offset = 1.0 }}
    """)
    result = run(scenario)
    d = result.data
    assert result.meta["fmus"]["p3"]["fmiVersion"] == "3.0"
    for var in ("q[1]", "q[2]", "dq[1]", "dq[2]"):
        np.testing.assert_array_equal(d[f"p3.{var}"], d[f"p2.{var}"])
    assert abs(d["p3.q[2]"][-1] - 0.5) > 1e-3  # it moved


@pytest.mark.skipif(not available("Actuator"), reason="Actuator wrapper missing")
def test_fmi3_enumeration_parameter_is_set(tmp_path: Path, fmus: FmuBuilds,
                                           fmus3: Callable[[str], Path]) -> None:
    """``fault[1].kind = "stuck"`` reaches the FMI 3 actuator (fmi3SetInt64, not Int32)."""
    body = """
        [experiment]
        stop = 0.6
        step = 0.01
        [components.a2]
        fmu = "{a2}"
        parameters = {{ "fault[1].kind" = "{kind}", "fault[1].start" = 0.2 }}
        [components.a3]
        fmu = "{a3}"
        parameters = {{ "fault[1].kind" = "{kind}", "fault[1].start" = 0.2 }}
        [signals]
        "a2.v" = {{ type = "sine", amplitude = 5.0, omega = 3.0 }}
        "a3.v" = {{ type = "sine", amplitude = 5.0, omega = 3.0 }}
    """
    out = {}
    for kind in ("abrupt", "stuck"):
        sc = write(tmp_path / f"{kind}.toml", body.format(a2=fmus.path("Actuator"),
                                                           a3=fmus3("Actuator"), kind=kind))
        d = run(sc).data
        for var in ("tau[1]", "tau[2]", "phi[1]", "phi[2]"):
            np.testing.assert_array_equal(d[f"a3.{var}"], d[f"a2.{var}"])
        out[kind] = d["a3.tau[1]"]
    # Stuck holds tau from the window start (t = 0.2 s, row 20) on; abrupt does not.
    assert np.ptp(out["stuck"][21:]) == 0.0
    assert np.ptp(out["abrupt"][21:]) > 0.0


@pytest.mark.skipif(not (PAPER.is_file() and all(
    available(n) for n in ("Controller", "Reference", "Actuator"))),
    reason="paper loop needs every component wrapper (Controller.py not written yet)")
def test_fmi3_controller_swapped_into_fmi2_paper_loop(tmp_path: Path, fmus: FmuBuilds,
                                                      fmus3: Callable[[str], Path]) -> None:
    """The FMI 2.0 paper loop with only the controller as FMI 3.0 gives the same run."""
    comps = ("reference", "controller", "actuator", "plant")

    def scenario(controller: Path, stem: str) -> Path:
        lines = [f'extends = "{PAPER}"', "[experiment]", "stop = 1.0", "[record]", "every = 1"]
        for c in comps:
            fmu = controller if c == "controller" else fmus.path(c.capitalize())
            lines += [f"[components.{c}]", f'fmu = "{fmu}"']
        return write(tmp_path / f"{stem}.toml", "\n".join(lines) + "\n")

    d2 = run(scenario(fmus.path("Controller"), "fmi2")).data
    d3 = run(scenario(fmus3("Controller"), "fmi3")).data
    assert d2.dtype.names == d3.dtype.names
    for name in d2.dtype.names:
        np.testing.assert_array_equal(d3[name], d2[name], err_msg=name)


def test_info_shows_fmi3_contract(fmus3: Callable[[str], Path],
                                  capsys: pytest.CaptureFixture[str]) -> None:
    from ftcosim.cli import main

    assert main(["info", str(fmus3("Plant"))]) == 0
    out = capsys.readouterr().out
    assert "FMI 3.0 CS" in out
    assert "Float64" in out and "tau_ext[1]" in out and "N.m" in out
    assert "q[1] <- (none)" in out


@pytest.mark.parametrize("name", component_params(["Plant", "Controller"]))
def test_fmi3_state_round_trip(name: str, fmus3: Callable[[str], Path],
                               tmp_path: Path) -> None:
    """The FMU claims canGetAndSetFMUState: get, step, set, step reproduces bit for bit."""
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    path = fmus3(name)
    md = read_model_description(str(path))
    with zipfile.ZipFile(path) as zf:  # fmpy 0.3.32 does not read this FMI 3 attribute
        cs = ET.fromstring(zf.read("modelDescription.xml")).find("CoSimulation")
    assert cs.get("canGetAndSetFMUState") == "true"
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "u")),
                    modelIdentifier=name, instanceName=f"{name}3")
    fmu.instantiate()
    state = None  # bound before the try: the finally must not mask an earlier failure
    try:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outs = [v.valueReference for v in md.modelVariables
                if v.causality == "output" and v.type == "Float64"]
        inputs = [v.valueReference for v in md.modelVariables
                  if v.causality == "input" and v.type == "Float64"]
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.setFloat64(inputs, [0.3 + 0.1 * i for i in range(len(inputs))])
        for k in range(5):
            fmu.doStep(k * 0.01, 0.01)
        state = fmu.getFMUState()
        runs = []
        for _ in range(2):
            for k in range(5, 10):
                fmu.doStep(k * 0.01, 0.01)
            runs.append(fmu.getFloat64(outs))
            fmu.setFMUState(state)
        assert runs[0] == runs[1]
        assert "time" in vr
    finally:
        if state is not None:
            fmu.freeFMUState(state)
        fmu.terminate()
        fmu.freeInstance()


def test_build_fmus_cli_fmi3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "build_fmus.py"
    spec = importlib.util.spec_from_file_location("build_fmus_cli", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--fmi", "3", "--only", "Plant", "--dest", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("(0 validator problems)") == 2, out
    for folder, tool in (("fmi3", "ftcosim native"), ("python/fmi3", "PythonFMU3")):
        md = read_model_description(str(tmp_path / folder / "Plant.fmu"))
        assert md.fmiVersion == "3.0" and md.generationTool.startswith(tool)
    assert not (tmp_path / "Plant.fmu").exists()  # FMI 2.0 was not asked for


def test_fmi3_failure_is_reported_and_freed_safely(tmp_path: Path, fmus: FmuBuilds,
                                                   fmus3: Callable[[str], Path]) -> None:
    """A bad parameter fails fmi3ExitInitializationMode (Error native, Fatal pythonfmu3):
    one SimulationError naming the component and the FMU's message; after Fatal the
    instance is not freed (pythonfmu3 would free the Python slave twice), so repeated
    failures do not crash."""
    import gc

    from ftcosim.master.errors import SimulationError

    scenario = write(tmp_path / "bad.toml", f"""
        [experiment]
        stop = 0.05
        step = 0.01
        [components.arm]
        fmu = "{fmus3('Plant')}"
        parameters = {{ m1 = 0.0 }}  # within the declared min 0; the model needs m1 > 0
    """)
    for _ in range(10):
        with pytest.raises(SimulationError) as info:
            run(scenario)
        gc.collect()
    err = info.value
    expected = "Error" if fmus.flavour == "native" else "Fatal"
    assert err.component == "arm" and err.status == expected
    assert "m1 = 0.0" in str(err)
