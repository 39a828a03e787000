"""A native FMU is a source FMU: it compiles from its own ``sources/`` alone.

Each FMU is unzipped into an empty folder, its binaries deleted, and rebuilt twice: with
fmpy's ``build_platform_binary`` (CMake, reading ``SourceFiles`` / ``buildDescription.xml``)
and with the compiler line of components/native/README.md. Both rebuilt binaries give
the shipped binary's numbers bit for bit.
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from ftcosim.fmubuild.native import CFLAGS, PLATFORMS, build_native, fmi_headers

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def unzip_without_binaries(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    shutil.rmtree(folder / "binaries")
    return folder


def simulate(folder: Path) -> np.ndarray:
    return simulate_fmu(str(folder), stop_time=0.5, output_interval=1e-3,
                        fmi_type="CoSimulation")


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", ["Plant", "Controller"])
def test_rebuilt_from_sources_gives_the_same_numbers(tmp_path: Path, name: str, fmi: int) -> None:
    fmu = build_native(name, tmp_path / "built", fmi=fmi)
    shipped = simulate(fmu)
    md = read_model_description(str(fmu))
    lib = f"binaries/{PLATFORMS[fmi]}/{name}.so"

    # 1. The documented compiler line, from sources/ and the standard FMI headers only.
    by_hand = unzip_without_binaries(fmu, tmp_path / "by_hand")
    sources = by_hand / "sources"
    c_files = sorted(p.name for p in sources.glob("*.c"))
    (by_hand / lib).parent.mkdir(parents=True)
    subprocess.run(["gcc", *CFLAGS, "-shared", f"-I{sources}", f"-I{fmi_headers()}",
                    *(str(sources / f) for f in c_files), "-o", str(by_hand / lib), "-lm"],
                   check=True, capture_output=True)
    # 2. fmpy's CMake route, which reads the source list from the FMU itself.
    if shutil.which("cmake") is not None:
        from fmpy.build import build_platform_binary

        with_cmake = unzip_without_binaries(fmu, tmp_path / "cmake")
        (tmp_path / "cmake_build").mkdir()
        build_platform_binary(str(with_cmake.resolve()), build_dir=str(tmp_path / "cmake_build"))
        assert (with_cmake / lib).is_file()
        rebuilt = [by_hand, with_cmake]
    else:
        rebuilt = [by_hand]
    for folder in rebuilt:
        again = simulate(folder)
        for col in shipped.dtype.names:
            np.testing.assert_array_equal(again[col], shipped[col], err_msg=f"{folder.name} {col}")
    assert md.coSimulation.modelIdentifier == name
