"""Issue 25, item 2: SSP archives with no Python inside (the native Signals FMU).

Layers: the native Signals FMU against its pythonfmu twin (same doubles, every source
kind); an exported paper archive holds no Python; it runs under ``env -i`` in libcosim
and, as a container FMU made from the archive itself, in our plain C host, equal to our
master running the archive.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import FmuBuilds, available
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.native import fmi_headers
from ftcosim.fmubuild.nativesignals import build_native_signals_fmu
from ftcosim.fmubuild.sourcefmu import SignalOutput, build_signals_fmu
from ftcosim.master.runner import run
from ftcosim.ssp.container import export_fmu
from ftcosim.ssp.export import export_ssp

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
ENV = shutil.which("env") or "/usr/bin/env"
COMPONENTS = ("Reference", "Controller", "Actuator", "Plant")
STOP = 0.3

OUTPUTS = [
    SignalOutput("plant.tau_ext[1]", "N.m", "sine",
                 dict(amplitude=0.5, omega=1.0, phase=0.3, offset=1.0)),
    SignalOutput("a.step", None, "step", dict(time=0.25, after=1.0, before=-0.5)),
    SignalOutput("a.ramp", None, "ramp",
                 dict(slope=2.0, start=0.1, offset=0.3, stop=float("inf"))),
    SignalOutput("a.ramp2", None, "ramp", dict(slope=-1.5, start=0.0, offset=0.0, stop=0.2)),
    SignalOutput("a.c", "rad", "constant", dict(value=3.0)),
    SignalOutput("a.tab", None, "table",
                 dict(times=[0.0, 0.1, 0.35, 1.0], values=[0.0, 1.0, -2.0, 0.5])),
]


def test_native_signals_equal_the_pythonfmu_ones(tmp_path: Path) -> None:
    exp = (0.0, 1.0, 1e-3)
    native = build_native_signals_fmu(OUTPUTS, tmp_path / "n" / "Signals.fmu",
                                      scenario="x.toml", experiment=exp)
    python = build_signals_fmu(OUTPUTS, tmp_path / "p" / "Signals.fmu", scenario="x.toml",
                               experiment=exp)
    assert validate_fmu(str(native)) == []
    md = read_model_description(str(native))
    assert md.coSimulation.needsExecutionTool is False
    assert {v.name: v.unit for v in md.modelVariables}["plant.tau_ext[1]"] == "N.m"
    with zipfile.ZipFile(native) as zf:
        names = zf.namelist()
    assert "binaries/linux64/Signals.so" in names and "sources/signals_data.h" in names
    assert not any(n.endswith(".py") for n in names)
    a = simulate_fmu(str(native), stop_time=1.0, step_size=1e-3, output_interval=1e-3)
    b = simulate_fmu(str(python), stop_time=1.0, step_size=1e-3, output_interval=1e-3)
    for o in OUTPUTS:
        np.testing.assert_array_equal(a[o.name], b[o.name], err_msg=o.name)
    step = a["a.step"]
    assert step[249] == -0.5 and step[250] == 1.0  # switches on the grid point 0.25


@pytest.fixture(scope="module")
def paper_ssp(native_fmus: FmuBuilds, tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not all(available(n) for n in COMPONENTS):
        pytest.skip("the paper loop needs every component")
    folder = tmp_path_factory.mktemp("native_ssp")
    lines = [f'extends = "{ROOT / "scenarios" / "paper_fdsc.toml"}"', "[experiment]",
             f"stop = {STOP}", 'algorithm = "jacobi"']
    for name in COMPONENTS:
        lines += [f"[components.{name.lower()}]", f'fmu = "{native_fmus.path(name)}"']
    toml = folder / "fdsc.toml"
    toml.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ssp = folder / "fdsc.ssp"
    report = export_ssp(toml, ssp, integer_enums=True)
    assert report.signals_fmu == "signals"
    return ssp


def test_the_archive_holds_no_python(paper_ssp: Path) -> None:
    with zipfile.ZipFile(paper_ssp) as zf:
        fmus = [n for n in zf.namelist() if n.endswith(".fmu")]
        assert len(fmus) == 5
        for name in fmus:
            inner = zipfile.ZipFile(zf.open(name))
            entries = inner.namelist()
            assert not any(e.endswith(".py") or "pythonfmu" in e for e in entries), name
            cs = ET.fromstring(inner.read("modelDescription.xml")).find("CoSimulation")
            assert cs.get("needsExecutionTool") == "false", name


def test_the_archive_runs_in_libcosim_under_env_i(paper_ssp: Path) -> None:
    pytest.importorskip("libcosimpy", reason="libcosimpy (extra 'interop') is not installed")
    names = ["plant.q[1]", "plant.q[2]", "controller.e1[1]"]
    steps = round(STOP / 1e-3)
    proc = subprocess.run([ENV, "-i", sys.executable, str(HERE / "test_libcosim_ssp.py"),
                           str(paper_ssp), json.dumps(names), str(steps)],
                          capture_output=True, text=True, timeout=120, cwd=paper_ssp.parent)
    assert proc.returncode == 0, proc.stderr
    rows = np.array(json.loads(proc.stdout.splitlines()[-1])["rows"])
    assert rows.shape == (steps, 3) and np.all(np.isfinite(rows))
    ours = run(paper_ssp).data  # our Jacobi; libcosim differs by its feedthrough delay
    assert np.max(np.abs(rows[:, 0] - ours["plant.q[1]"][1:])) < 0.05
    assert np.max(np.abs(rows[:, 0] - ours["plant.q[1]"][1:])) > 0  # not our run


@pytest.mark.skipif(sys.platform != "linux" or shutil.which("gcc") is None,
                    reason="the C host needs Linux (dlopen) and gcc")
def test_the_archive_as_a_container_runs_in_the_c_host_under_env_i(paper_ssp: Path,
                                                                  tmp_path: Path) -> None:
    """export-fmu reads the archive itself (its Signals FMU is a component): the C host,
    with an empty environment, gives the doubles our master gives for the archive."""
    loop = tmp_path / "Loop.fmu"
    report = export_fmu(paper_ssp, loop, expose=["plant.q"])
    assert report.inputs == [] and "signals" in report.components
    host = tmp_path / "host3"
    subprocess.run(["gcc", "-std=c99", "-O2", "-DFMI_VERSION=3", f"-I{fmi_headers()}",
                    str(HERE / "c_host" / "native_host.c"), "-o", str(host), "-ldl"],
                   check=True, capture_output=True)
    with zipfile.ZipFile(loop) as zf:
        zf.extractall(tmp_path / "loop")
    md = read_model_description(str(loop))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    steps = round(STOP / 1e-3)
    script = tmp_path / "script.txt"
    script.write_text("instantiate\ninit 0\n" + "".join(
        f"step {k} 0.001\nget {vrs['plant.q[1]']} {vrs['plant.q[2]']}\n"
        for k in range(steps)) + "terminate\nfree\n", encoding="utf-8")
    proc = subprocess.run([ENV, "-i", str(host), str(tmp_path / "loop"), "container_fmu",
                           md.instantiationToken, str(script)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = np.array([[float(x) for x in line.split()] for line in proc.stdout.splitlines()
                    if line.strip()])
    ours = run(paper_ssp).data
    np.testing.assert_array_equal(got, np.column_stack([ours["plant.q[1]"][1:],
                                                        ours["plant.q[2]"][1:]]))


_ECOS = """
import json, sys
from ecospy import EcosSimulation
sim = EcosSimulation(step_size=1e-3, ssp_path=sys.argv[1])
sim.init(0, sys.argv[2]) if len(sys.argv) > 2 else sim.init()
flags = [sim.get_bool("plant::paper_eq50"), sim.get_bool("controller::paper_eq50")]
sim.step(10)
print(json.dumps({"flags": flags, "q": sim.get_real("plant::q[1]")}))
sim.terminate()
sim.free()
"""


def test_ecos_applies_the_bindings_when_the_shared_set_is_named(paper_ssp: Path) -> None:
    """ecos (ecospy 0.7.2) applies one parameter set, the one named at init: every .ssv
    of ours is named "parameters", so init(0, "parameters") applies them all."""
    try:
        import ecospy  # noqa: F401  (loads libtbb.so.12)
    except (ImportError, OSError) as exc:
        pytest.skip(f"ecospy not usable: {exc}")

    def ecos(*args: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", _ECOS, str(paper_ssp), *args],
                              capture_output=True, text=True, timeout=120,
                              cwd=paper_ssp.parent)  # whatever ecos writes stays there
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.splitlines()[-1])

    assert ecos()["flags"] == [False, False]  # not asked: the FMUs' own start values
    named = ecos("parameters")
    assert named["flags"] == [True, True]
    assert np.isfinite(named["q"])
