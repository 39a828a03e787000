"""The aarch64 Linux binaries of the native FMUs: cross-compiled, run under qemu-user.

Each native FMU (FMI 2.0 and 3.0) carries ``binaries/aarch64-linux/<id>.so`` next to its
linux64 binary (FMI 2.0 too: FMI 2.0.4 names linux64 for 64-bit x86 only and the FMI 3.0
platform tuple for any other platform). Here:

* the library is an AArch64 ELF object that needs only libc and libm and exports exactly
  the FMI functions the linux64 binary exports;
* the C host of the Linux tests (tests/c_host/native_host.c), cross-compiled the same way,
  runs under ``qemu-aarch64 -L /usr/aarch64-linux-gnu`` the very script the wine test runs
  (every scenario of tests/test_native_host.py, the state cycle in two instances, a NaN
  input and its discarded step, a refused parameter, illegal calls). stderr (every log
  message) must be the same text; stdout the same lines, integers and times exactly,
  Reals within AARCH64_GAP_LIMIT of the variable's range (the counts are printed, ``-rP``
  shows them);
* the by-hand compiler line, from ``sources/`` alone, gives a library that runs the same;
* without the cross compiler the build still works (one warning), and asking for
  aarch64 is an error naming the compiler.

The FMUs are built without fmpy's validator (the Controller's takes minutes; the build of
fmus/ and tests/test_native_host.py validate the same model descriptions); the small ones
are validated here. Everything is written into pytest's temporary directories.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import warnings
import zipfile
from pathlib import Path

import pytest
import test_native_host as nh
import test_windows as tw
from fmpy.validation import validate_fmu

from ftcosim.fmubuild import native
from ftcosim.fmubuild.build import BuildError
from ftcosim.fmubuild.native import TARGETS, build_native, cross_compiler, fmi_headers

GCC_A64 = cross_compiler("aarch64")
QEMU = shutil.which("qemu-aarch64") or shutil.which("qemu-aarch64-static")
#: Where qemu finds the aarch64 dynamic loader, libc and libm (Debian: libc6-arm64-cross,
#: installed with gcc-aarch64-linux-gnu).
SYSROOT = Path(os.environ.get("QEMU_LD_PREFIX", "/usr/aarch64-linux-gnu"))
NM_A64 = shutil.which("aarch64-linux-gnu-nm")
READELF_A64 = shutil.which("aarch64-linux-gnu-readelf")
NAMES, VERSIONS = nh.NAMES, nh.VERSIONS
A64 = TARGETS["aarch64"]
PLATFORMS = ("linux64", "aarch64")

pytestmark = tw.on_linux_x86_64
needs_gcc_a64 = pytest.mark.skipif(GCC_A64 is None, reason="the aarch64 cross compiler "
                                   "(aarch64-linux-gnu-gcc, Debian gcc-aarch64-linux-gnu) "
                                   "is not installed")
needs_binutils = pytest.mark.skipif(NM_A64 is None or READELF_A64 is None,
                                    reason="aarch64-linux-gnu-nm / -readelf "
                                    "(binutils-aarch64-linux-gnu) are not installed")
needs_qemu = pytest.mark.skipif(QEMU is None or not (SYSROOT / "lib").is_dir(),
                                reason="qemu-user (qemu-aarch64, Debian qemu-user) or the "
                                f"aarch64 libc in {SYSROOT} is not installed")

#: Largest Real difference allowed between the qemu and the linux64 run, relative to the
#: variable's range: the win64 bound (tests/test_windows.py, GAP_LIMIT), which covers two
#: different math libraries. Measured (Debian 12, glibc 2.36 on both sides, qemu 7.2):
#: 3,382 Reals over the 8 FMUs, every one bit for bit (0 ulp): the same IEEE arithmetic,
#: no contraction on either side (-ffp-contract=off) and glibc's libm, whose sin, cos,
#: exp, log, pow, tanh give the same doubles on both. Another libm (musl, an older glibc)
#: may differ in the last bit, as mingw's does.
AARCH64_GAP_LIMIT = tw.GAP_LIMIT


@pytest.fixture(scope="module")
def targets(tmp_path_factory: pytest.TempPathFactory) -> nh.Targets:
    """Every native FMU with its linux64 and aarch64 binaries, unzipped once."""
    if GCC_A64 is None:
        pytest.skip("the aarch64 cross compiler is not installed")
    return nh.Targets(tmp_path_factory.mktemp("a64_fmus"), platforms=PLATFORMS,
                      validate=False)


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[int, Path]]:
    """The C host per FMI version for linux64 and, cross-compiled, for aarch64."""
    if GCC_A64 is None:
        pytest.skip("the aarch64 cross compiler is not installed")
    out = tmp_path_factory.mktemp("a64_host")
    return {"linux64": tw._compile_hosts(out, tw.GCC, "", ["-ldl"]),
            "aarch64": tw._compile_hosts(out, GCC_A64, ".aarch64", ["-ldl"])}


def shared_object(target: nh.Target) -> Path:
    return (target.unzipped / "binaries" / A64.folders[target.fmi]
            / f"{target.identifier}{A64.suffix}")


def run_qemu(host: Path, unzipped: Path, target: nh.Target, text: str,
             timeout: float = 120) -> subprocess.CompletedProcess:
    """The aarch64 host under qemu-user, from an empty environment as on Linux."""
    return subprocess.run(nh.env_i(QEMU, "-L", SYSROOT, host, unzipped, target.identifier,
                                   target.token, "-"),
                          input=text, capture_output=True, text=True, timeout=timeout)


def _tool(tool: str, *args: object) -> str:
    return subprocess.run([tool, *(str(a) for a in args)], capture_output=True, text=True,
                          check=True).stdout


# -- the shared objects ------------------------------------------------------------------------
@needs_gcc_a64
@needs_binutils
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_so_is_aarch64_needs_libc_libm_and_exports_only_fmi(name: str, fmi: int,
                                                            targets: nh.Targets) -> None:
    target = targets(name, fmi)
    so = shared_object(target)
    assert re.search(r"Machine:\s+AArch64", _tool(READELF_A64, "-h", so))
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[(\S+)\]",
                        _tool(READELF_A64, "-d", so))
    assert needed and set(needed) <= {"libc.so.6", "libm.so.6"}, needed
    exports = {ln.split()[-1] for ln in _tool(NM_A64, "-D", "--defined-only", so).splitlines()
               if ln.strip()}
    assert exports and all(e.startswith(f"fmi{fmi}") for e in exports), sorted(exports)
    if tw.NM is not None:  # the same FMI functions as the linux64 binary
        linux = {ln.split()[-1] for ln in
                 _tool(tw.NM, "-D", "--defined-only", target.binary).splitlines() if ln.strip()}
        assert exports == linux


@needs_gcc_a64
def test_aarch64_folder_in_every_fmu_and_small_fmus_validate(targets: nh.Targets) -> None:
    for name in NAMES:
        for fmi in VERSIONS:
            target = targets(name, fmi)
            fmu = target.unzipped.parent / f"{name}.fmu"
            with zipfile.ZipFile(fmu) as zf:
                binaries = sorted(n for n in zf.namelist() if n.startswith("binaries/"))
            assert binaries == sorted(f"binaries/{TARGETS[t].folders[fmi]}/{name}.so"
                                      for t in PLATFORMS), binaries
            if name != "Controller":  # its own build validates it (minutes)
                assert validate_fmu(str(fmu)) == [], f"{name} FMI {fmi}"


# -- qemu: the same script, the same text -----------------------------------------------------
@needs_gcc_a64
@needs_qemu
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_qemu_run_agrees_with_linux_run(name: str, fmi: int, targets: nh.Targets,
                                        hosts: dict[str, dict[int, Path]]) -> None:
    target = targets(name, fmi)
    ops = tw.windows_ops(target)
    text = nh.script(target, ops)
    linux = nh.run_host(hosts["linux64"][fmi], target, text)
    assert linux.returncode == 0, linux.stderr[-4000:]
    a64 = run_qemu(hosts["aarch64"][fmi], target.unzipped, target, text)
    assert a64.returncode == 0, f"exit code {a64.returncode}:\n{a64.stderr[-4000:]}"
    # the paths were all driven (messages of the FMU, logged through the host)
    assert f"{target.identifier}: 1 invalid parameter(s)" in a64.stderr
    assert "bad magic" in a64.stderr
    if target.inputs:
        assert "not finite" in a64.stderr
    agree = tw.agreement(target, ops, linux.stdout, a64.stdout)
    print(f"{name} FMI {fmi}, qemu aarch64 vs linux64: {agree}")
    assert agree.max_gap <= AARCH64_GAP_LIMIT
    assert not agree.problems, f"{name} FMI {fmi}: {agree}:\n" + "\n".join(agree.problems[:20])
    assert agree.values > 100
    assert a64.stderr == linux.stderr, "the log messages differ"


@needs_gcc_a64
@needs_qemu
def test_by_hand_line_builds_the_aarch64_binary_from_sources(
        tmp_path: Path, targets: nh.Targets, hosts: dict[str, dict[int, Path]]) -> None:
    """components/native/README.md's aarch64 line, from the FMU's sources/ alone, gives a
    library that runs the same as the shipped one, bit for bit."""
    target = targets("Controller", 3)
    folder = tmp_path / "by_hand"
    shutil.copytree(target.unzipped, folder)
    shutil.rmtree(folder / "binaries")
    sources = folder / "sources"
    out = folder / "binaries" / "aarch64-linux" / "Controller.so"
    out.parent.mkdir(parents=True)
    subprocess.run([GCC_A64, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                    "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off",
                    f"-I{fmi_headers()}", *sorted(str(f) for f in sources.glob("*.c")),
                    "-o", str(out), "-lm"], check=True, capture_output=True, cwd=sources)
    sc = nh.BY_NAME["Controller"]
    text = nh.script(target, sc.ops(target))
    runs = [run_qemu(hosts["aarch64"][3], d, target, text) for d in (target.unzipped, folder)]
    assert all(r.returncode == 0 for r in runs), runs[1].stderr[-2000:]
    assert runs[1].stdout == runs[0].stdout and runs[0].stdout.count("\n") > 3


# -- without the cross compiler -------------------------------------------------------------------
def test_without_aarch64_compiler_linux_builds_and_aarch64_is_an_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    missing = "aarch64-linux-gnu-gcc-not-installed"
    monkeypatch.setenv("AARCH64_CC", missing)
    with pytest.raises(BuildError, match=re.escape(missing)):
        build_native("Reference", tmp_path / "asked", platforms=("aarch64",), validate=False)
    assert not (tmp_path / "asked" / "Reference.fmu").exists()
    monkeypatch.setattr(native, "_warned_no_win64", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert "aarch64" not in native.default_platforms()
        assert "aarch64" not in native.default_platforms()
    assert len(caught) == 1 and str(caught[0].message) == native.no_cross_message()  # once
    assert missing in str(caught[0].message) and "no aarch64 binaries" in str(caught[0].message)
    fmu = build_native("Reference", tmp_path / "default", fmi=3, validate=False)
    with zipfile.ZipFile(fmu) as zf:
        assert not [n for n in zf.namelist() if n.startswith("binaries/aarch64-linux/")]
        assert "binaries/x86_64-linux/Reference.so" in zf.namelist()
