"""Each FMU driven by a non-Python host: a small C program that dlopens the binary.

This is how C and C++ FMI tools load an FMU. A pythonfmu binary leaves the libpython
symbols unresolved, so the host process needs libpython preloaded (LD_PRELOAD on
Linux) and a Python path that holds numpy; the test sets both, as the README tells
users to.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from ftcosim.fmubuild.build import COMPONENTS, build_one

HERE = Path(__file__).resolve().parent
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
LIBPYTHON = Path(sysconfig.get_config_var("LIBDIR") or "") / (
    sysconfig.get_config_var("LDLIBRARY") or "")

pytestmark = [
    pytest.mark.skipif(sys.platform != "linux", reason="the host uses dlopen and LD_PRELOAD"),
    pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to build the host"),
    pytest.mark.skipif(not LIBPYTHON.name.endswith(".so") or not LIBPYTHON.is_file(),
                       reason=f"this Python has no shared libpython ({LIBPYTHON})"),
]

STEPS, H = 500, 1e-3


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("host") / "fmu_host"
    subprocess.run(["gcc", "-O1", "-Wall", "-Werror", f"-I{FMI_HEADERS}",
                    str(HERE / "c_host" / "fmu_host.c"), "-o", str(exe), "-ldl"], check=True)
    return exe


def host_env() -> dict[str, str]:
    env = dict(os.environ)
    env["LD_PRELOAD"] = str(LIBPYTHON)
    # The embedded interpreter starts from the base installation; point it at the
    # environment that has numpy (the venv running these tests).
    paths = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


@pytest.mark.parametrize("name", sorted(COMPONENTS))
def test_c_host_runs_fmu_like_fmpy(name: str, host: Path, tmp_path: Path) -> None:
    if not (Path(COMPONENTS[name].sources()[0])).is_file():
        pytest.skip(f"{name} wrapper not written yet")
    fmu = build_one(name, tmp_path)
    md = read_model_description(str(fmu))
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    unzip = tmp_path / "unzipped"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    proc = subprocess.run(
        [str(host), str(unzip), md.coSimulation.modelIdentifier, md.guid, repr(H), str(STEPS),
         *(str(v.valueReference) for v in outputs)],
        capture_output=True, text=True, env=host_env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    version, t_end, *values = proc.stdout.split()
    assert version == "2.0"
    assert float(t_end) == pytest.approx(STEPS * H)

    ref = run_in_fmpy(fmu, md, [v.valueReference for v in outputs], tmp_path / "fmpy")
    assert len(values) == len(ref) == len(outputs) > 0  # zip() would drop missing values
    for v, got, want in zip(outputs, values, ref, strict=True):
        # Same binary, same Python model code, same call sequence: bit-identical.
        assert float(got) == want, v.name


def run_in_fmpy(fmu: Path, md, vrs: list[int], unzip: Path) -> list[float]:
    """The host's exact call sequence, through fmpy (extracted into ``unzip``)."""
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(unzip)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    for k in range(STEPS):
        slave.doStep(k * H, H)
    values = slave.getReal(vrs)
    slave.terminate()
    slave.freeInstance()
    return values
