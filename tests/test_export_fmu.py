"""``ftcosim export-fmu``: the paper loop as one FMI 3.0 container FMU (FMPy 0.3.32).

Layers: the container's contract (fmpy's validator, its variables); the container run
by our master as one component against the scenario run by our master with the
container's semantics (Jacobi, feedthrough refreshed: the container copies its
connections once per step in feedthrough order), bit for bit; the container with the
signals inside run by a plain C host under ``env -i`` (no Python anywhere), the same
doubles. libcosim refuses FMI 3.0 (docs/interop.md), so it is not run here.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import FmuBuilds, available
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from ftcosim.fmubuild.native import fmi_headers
from ftcosim.master.errors import ScenarioError
from ftcosim.master.runner import run
from ftcosim.ssp.container import export_fmu

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_ffdsc.toml"
HOST = ROOT / "tests" / "c_host" / "native_host.c"
STOP = 0.5
COMPONENTS = ("Reference", "Controller", "Actuator", "Plant")

pytestmark = pytest.mark.skipif(not all(available(n) for n in COMPONENTS),
                                reason="the paper loop needs every component")


@pytest.fixture(scope="module")
def short(native_fmus: FmuBuilds, tmp_path_factory: pytest.TempPathFactory) -> Path:
    lines = [f'extends = "{PAPER}"', "[experiment]", f"stop = {STOP}", 'algorithm = "jacobi"']
    for name in COMPONENTS:
        lines += [f"[components.{name.lower()}]", f'fmu = "{native_fmus.path(name)}"']
    path = tmp_path_factory.mktemp("export_fmu") / "short.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def loop(short: Path) -> tuple[Path, object]:
    out = short.with_name("Loop.fmu")
    return out, export_fmu(short, out)


def test_container_contract(loop: tuple[Path, object]) -> None:
    path, report = loop
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert (md.fmiVersion, md.coSimulation.modelIdentifier) == ("3.0", "container_fmu")
    assert float(md.coSimulation.fixedInternalStepSize) == 1e-3
    by = {v.name: v for v in md.modelVariables}
    assert md.modelVariables[0].name == "time" and md.modelVariables[0].valueReference == 0
    # The scenario's settings are its parameters, with the scenario's values.
    assert by["plant.paper_eq50"].causality == "parameter" and by["plant.paper_eq50"].start \
        in ("true", True)
    assert by["controller.mode"].start == "1"  # ffdsc
    # Default: the signal-driven inputs in, the [record] variables out.
    assert report.inputs == ["plant.tau_ext[1]", "plant.tau_ext[2]"]
    assert by["plant.tau_ext[1]"].start == "1.0"  # the sine's offset at t0
    assert {"plant.q[1]", "controller.e1[2]"} <= set(report.outputs)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        config = json.loads(zf.read("resources/container.json"))
    assert "Container.zip" not in names  # fmpy zips its own folder into itself: dropped
    assert not any(n.endswith(".py") for n in names)
    assert [c["name"] for c in config["components"]] == report.components
    # Feedthrough order: v -> actuator.v is copied before actuator.tau is read.
    srcs = [(config["components"][c["srcComponent"]]["name"], c["srcValueReferences"][0])
            for c in config["connections"]]
    dsts = [config["components"][c["dstComponent"]]["name"] for c in config["connections"]]
    first_into_actuator = dsts.index("actuator")
    first_out_of_actuator = [name for name, _ in srcs].index("actuator")
    assert first_into_actuator < first_out_of_actuator


def test_master_with_the_container_equals_the_scenario(short: Path, loop: tuple[Path, object],
                                                       tmp_path: Path) -> None:
    """Our master, Loop.fmu as its one component and the scenario's sine on its inputs,
    against the scenario itself under Jacobi: the same doubles at every step."""
    path, report = loop
    toml = tmp_path / "loop.toml"
    toml.write_text("\n".join([
        "[experiment]", "start = 0.0", f"stop = {STOP}", "step = 1e-3",
        "[components.loop]", f'fmu = "{path}"', '[signals."loop.plant.tau_ext"]',
        'type = "sine"', "amplitude = 0.5", "omega = 1.0",
        "phase = [0.0, 1.5707963267948966]", "offset = [1.0, 0.5]"]) + "\n",
        encoding="utf-8")
    ours, theirs = run(short).data, run(toml).data
    assert len(ours) == len(theirs) == round(STOP / 1e-3) + 1
    for name in report.outputs:
        np.testing.assert_array_equal(theirs[f"loop.{name}"], ours[name], err_msg=name)
    assert np.ptp(ours["plant.q[1]"]) > 0.1  # the loop moves
    # Gauss-Seidel (the paper's master) is another semantics: far from equal.
    gs = run(short, algorithm="gauss-seidel").data
    assert np.max(np.abs(gs["plant.q[2]"] - ours["plant.q[2]"])) > 1e-3


@pytest.mark.skipif(sys.platform != "linux" or shutil.which("gcc") is None,
                    reason="the C host needs Linux (dlopen) and gcc")
def test_closed_container_runs_in_a_c_host_under_env_i(short: Path, tmp_path: Path) -> None:
    closed = tmp_path / "Closed.fmu"
    report = export_fmu(short, closed, signals_inside=True, expose=["plant.q", "controller.e1"])
    assert report.inputs == [] and report.components[-1] == "signals"
    assert validate_fmu(str(closed)) == []
    host = tmp_path / "host3"
    subprocess.run(["gcc", "-std=c99", "-O2", "-DFMI_VERSION=3", f"-I{fmi_headers()}",
                    str(HOST), "-o", str(host), "-ldl"], check=True, capture_output=True)
    unzipped = tmp_path / "closed"
    with zipfile.ZipFile(closed) as zf:
        zf.extractall(unzipped)
    md = read_model_description(str(closed))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    names = ["plant.q[1]", "plant.q[2]", "controller.e1[1]", "controller.e1[2]"]
    steps = round(STOP / 1e-3)
    script = tmp_path / "script.txt"
    script.write_text("instantiate\ninit 0\n" + "".join(
        f"step {k} 0.001\nget {' '.join(str(vrs[n]) for n in names)}\n" for k in range(steps))
        + "terminate\nfree\n", encoding="utf-8")
    env = shutil.which("env") or "/usr/bin/env"
    proc = subprocess.run([env, "-i", str(host), str(unzipped), "container_fmu",
                           md.instantiationToken, str(script)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = np.array([[float(x) for x in line.split()] for line in proc.stdout.splitlines()
                    if line.strip()])
    ours = run(short).data
    want = np.column_stack([ours[n][1:] for n in names])
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)


def test_bad_choices_are_named(short: Path, tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="plant.nothing: component 'plant' has no output"):
        export_fmu(short, tmp_path / "x.fmu", expose=["plant.nothing"])
    with pytest.raises(ScenarioError, match="controller.q\\[1\\] is connected inside"):
        export_fmu(short, tmp_path / "x.fmu", inputs=["controller.q"])
    assert not (tmp_path / "x.fmu").exists()


def test_cli_export_fmu(short: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ftcosim.cli import main

    out = tmp_path / "cli.fmu"
    assert main(["export-fmu", str(short), "-o", str(out), "--expose", "plant.q",
                 "--set", "controller.mode=fdsc"]) == 0
    text = capsys.readouterr().out
    assert "FMI 3.0 container of 4 components" in text and "2 outputs" in text
    by = {v.name: v for v in read_model_description(str(out)).modelVariables}
    assert by["controller.mode"].start == "2"
