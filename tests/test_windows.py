"""The win64 binaries of the native FMUs: cross-compiled with mingw-w64, run under wine.

Each native FMU (FMI 2.0 and 3.0) carries ``binaries/win64/<id>.dll`` (FMI 3.0:
``binaries/x86_64-windows/``) next to its linux64 binary. Here:

* the DLLs import nothing but Windows system DLLs and export exactly the FMI functions
  the linux64 binary exports;
* the C host of the Linux tests (tests/c_host/native_host.c, cross-compiled: LoadLibrary
  instead of dlopen) runs under wine the same script as the Linux host runs against the
  linux64 binary: every scenario of tests/test_native_host.py, a state get/set/serialize
  round trip in two instances, a NaN input and its discarded step, a parameter refused at
  exit of initialisation and illegal calls. stderr (every log message) must be the same
  text; stdout (every value as %.17g) the same lines, integers and times exactly, Reals
  bit for bit or within GAP_LIMIT of the variable's range, because the math libraries
  differ in the last bit (see GAP_LIMIT; the counts are printed, ``-rP`` shows them);
* the README's by-hand compiler line, from ``sources/`` alone, gives a DLL that runs the
  same, bit for bit;
* without the cross compiler the Linux build still works (one warning), and asking for
  win64 is an error naming the compiler.

One wine prefix per module (created while the FMUs build) and one wine process per FMU.
Everything is written into pytest's temporary directories, never into the repository.
"""
from __future__ import annotations

import math
import os
import platform
import re
import shutil
import struct
import subprocess
import sys
import warnings
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import test_native_host as nh

from ftcosim.fmubuild import native
from ftcosim.fmubuild.build import BuildError
from ftcosim.fmubuild.native import (
    TARGETS,
    build_native,
    cross_compiler,
    fmi_headers,
    is_stale_native,
    native_token,
)

ROOT = Path(__file__).resolve().parents[1]
MINGW = cross_compiler()
OBJDUMP = shutil.which("x86_64-w64-mingw32-objdump")
NM = shutil.which("nm")
WINE = shutil.which("wine") or shutil.which("wine64")
WINESERVER = shutil.which("wineserver")
GCC = shutil.which("gcc")
NAMES, VERSIONS = nh.NAMES, nh.VERSIONS

on_linux_x86_64 = [
    pytest.mark.skipif(sys.platform != "linux" or platform.machine() != "x86_64",
                       reason="the native FMUs are built on Linux x86_64"),
    pytest.mark.skipif(GCC is None, reason="gcc is needed"),
]
needs_mingw = pytest.mark.skipif(MINGW is None, reason="the mingw-w64 cross compiler "
                                 "(x86_64-w64-mingw32-gcc, Debian gcc-mingw-w64-x86-64) "
                                 "is not installed")
needs_objdump = pytest.mark.skipif(OBJDUMP is None, reason="x86_64-w64-mingw32-objdump "
                                   "(binutils-mingw-w64-x86-64) is not installed")
needs_wine = pytest.mark.skipif(WINE is None or WINESERVER is None,
                                reason="wine (Debian wine64) is not installed")
pytestmark = on_linux_x86_64

#: DLLs every Windows has: the DLL may import these only.
SYSTEM_DLLS = re.compile(r"(kernel32|msvcrt|ucrtbase|api-ms-win-crt-[a-z0-9-]+)\.dll", re.I)
WIN = TARGETS["win64"]


# -- FMUs, hosts, wine -----------------------------------------------------------------------
class Wine:
    """A private wine prefix (WINEPREFIX under tmp) with its own persistent wineserver."""

    def __init__(self, root: Path) -> None:
        self.prefix = root / "prefix"
        self.prefix.mkdir()
        self.env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(root),
                    "WINEPREFIX": str(self.prefix), "WINEDEBUG": "-all", "LANG": "C",
                    "WINEDLLOVERRIDES": "mscoree,mshtml="}  # no Mono / Gecko set-up
        # One server for every run (lingering 60 s after the last client at most); the
        # prefix is filled meanwhile, while the FMUs build.
        subprocess.run([WINESERVER, "-p60"], env=self.env, check=True, timeout=60)
        # (wine's own services inherit wineboot's output and outlive it: a file, no pipe)
        self._log = root / "wineboot.log"
        with self._log.open("w") as log:
            self._boot: subprocess.Popen | None = subprocess.Popen(
                [WINE, "wineboot", "--init"], env=self.env, stdin=subprocess.DEVNULL,
                stdout=log, stderr=subprocess.STDOUT)

    def ready(self) -> None:
        if self._boot is not None:
            code = self._boot.wait(timeout=180)
            assert code == 0, f"wineboot --init failed:\n{self._log.read_text()}"
            self._boot = None
            assert (self.prefix / "dosdevices" / "z:").exists(), "no Z: drive for /"

    @staticmethod
    def path(p: Path) -> str:
        """A Linux path as wine's Windows programs see it (Z: is /)."""
        return "Z:" + str(Path(p).resolve()).replace("/", "\\")

    def run(self, exe: Path, args: list[str], text: str,
            timeout: float = 120) -> subprocess.CompletedProcess:
        self.ready()
        return subprocess.run([WINE, str(exe), *args], env=self.env, input=text,
                              capture_output=True, text=True, timeout=timeout)

    def close(self) -> None:
        if self._boot is not None and self._boot.poll() is None:
            self._boot.kill()
            self._boot.wait()
        subprocess.run([WINESERVER, "-k"], env=self.env, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def wine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Wine]:
    if WINE is None or WINESERVER is None:
        pytest.skip("wine (Debian wine64) is not installed")
    w = Wine(tmp_path_factory.mktemp("wine"))
    yield w
    w.close()


@pytest.fixture(scope="module")
def targets(tmp_path_factory: pytest.TempPathFactory,
            request: pytest.FixtureRequest) -> nh.Targets:
    """Every native FMU, built (both binaries) and unzipped once for this module."""
    if MINGW is None:
        pytest.skip("the mingw-w64 cross compiler is not installed")
    if WINE is not None and WINESERVER is not None:
        request.getfixturevalue("wine")  # the prefix fills while the FMUs build
    t = nh.Targets(tmp_path_factory.mktemp("win_fmus"))
    for name in NAMES:
        for fmi in VERSIONS:
            try:
                t(name, fmi)
            except Exception:  # remembered by Targets: that FMU's own tests fail
                pass
    return t


def dll(target: nh.Target) -> Path:
    return (target.unzipped / "binaries" / WIN.folders[target.fmi]
            / f"{target.identifier}{WIN.suffix}")


def _compile_hosts(out: Path, cc: str, suffix: str, extra: list[str]) -> dict[int, Path]:
    exes = {fmi: out / f"native_host_fmi{fmi}{suffix}" for fmi in VERSIONS}
    cmds = {fmi: [cc, "-std=c99", "-O1", "-Wall", "-Wextra", "-pedantic", "-Werror",
                  f"-DFMI_VERSION={fmi}", f"-I{fmi_headers()}", str(nh.HOST_SOURCE),
                  "-o", str(exe), *extra] for fmi, exe in exes.items()}
    procs = {fmi: subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True) for fmi, cmd in cmds.items()}
    for fmi, proc in procs.items():
        out_text, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, f"{' '.join(cmds[fmi])}\n{out_text}"
    return exes


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[int, Path]]:
    """The C host for each FMI version, for Linux (dlopen) and for Windows (LoadLibrary)."""
    if MINGW is None:
        pytest.skip("the mingw-w64 cross compiler is not installed")
    out = tmp_path_factory.mktemp("win_host")
    return {"linux64": _compile_hosts(out, GCC, "", ["-ldl"]),
            # static runtime, as the FMUs: the host needs only system DLLs too
            "win64": _compile_hosts(out, MINGW, ".exe", ["-static", "-static-libgcc"])}


# -- the script: every path the Linux tests drive, in one process ----------------------------
def windows_ops(target: nh.Target) -> list[tuple]:
    """Every scenario of the component (slot 7, freed after each), then what the valgrind
    test of tests/test_native_host.py runs: the state cycle (instances 0 and 1, serialize,
    deserialize, corrupt blob), a NaN input with its discarded step (2), a parameter
    refused at exit-init and illegal calls (3), a refused instantiation (4)."""
    ops: list[tuple] = []
    for i, sc in enumerate(s for s in nh.SCENARIOS if s.name == target.name):
        ops += [("select", 7), *sc.ops(target, f"s{i}"), ("raw", "free")]
    return ops + [op for op in nh.valgrind_ops(target) if op != ("raw", "keep-loaded")]


def objdump(path: Path) -> str:
    return subprocess.run([OBJDUMP, "-p", str(path)], capture_output=True, text=True,
                          check=True).stdout


def dll_imports(text: str) -> list[str]:
    return re.findall(r"^\s*DLL Name: (\S+)", text, re.M)


def dll_exports(text: str) -> list[str]:
    table = text.split("[Ordinal/Name Pointer] Table", 1)
    assert len(table) == 2, "no export table"
    return re.findall(r"^\s*\[\s*\d+\]\s+(\S+)", table[1].split("\n\n", 1)[0], re.M)


def _ordered(x: float) -> int:
    u = struct.unpack("<Q", struct.pack("<d", x))[0]
    return u if u < 1 << 63 else (1 << 63) - u  # negative doubles below the positive ones


def ulps(a: float, b: float) -> int:
    """How many doubles apart a and b are (0: the same value; +0 and -0 count as 0)."""
    return abs(_ordered(a) - _ordered(b))


@dataclass
class Agreement:
    """Real outputs of two host runs side by side (integers, booleans, times: exact)."""

    values: int = 0
    same_bits: int = 0
    max_ulps: int = 0
    max_gap: float = 0.0          # |linux - win| / the variable's largest |value| in the run
    problems: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        return (f"{self.values} Reals, {self.same_bits} bit for bit, "
                f"{self.values - self.same_bits} differ (at most {self.max_ulps} ulp; "
                f"largest gap {self.max_gap:.2g} of the variable's range)")


def agreement(target: nh.Target, ops: list[tuple], linux: str, win: str) -> Agreement:
    """Compare the printed lines of two runs of the same script, op by op."""
    la, lw = linux.splitlines(), win.splitlines()
    out = Agreement()
    reads = [op for op in ops if op[0] == "get" or op == ("raw", "lasttime")]
    if not len(la) == len(lw) == len(reads):
        out.problems.append(f"{len(la)} lines on Linux, {len(lw)} under wine, "
                            f"{len(reads)} reads in the script")
        return out
    pairs: dict[str, list[tuple[float, float]]] = {}
    for op, a, w in zip(reads, la, lw):
        if op[0] != "get" or target.kind[op[1][0]] != "":
            if a != w:
                out.problems.append(f"{op}: {a!r} vs {w!r}")
            continue
        for n, x, y in zip(op[1], a.split(), w.split(), strict=True):
            pairs.setdefault(n, []).append((float(x), float(y)))
    for n, xy in pairs.items():
        scale = max((abs(x) for x, _ in xy if math.isfinite(x)), default=0.0) or 1.0
        for x, y in xy:
            out.values += 1
            if math.isnan(x) or math.isnan(y):
                ok = math.isnan(x) and math.isnan(y)
                out.same_bits += ok
                if not ok:
                    out.problems.append(f"{n}: {x!r} vs {y!r}")
                continue
            d = ulps(x, y)
            out.same_bits += d == 0
            out.max_ulps = max(out.max_ulps, d)
            gap = abs(x - y) / scale
            out.max_gap = max(out.max_gap, gap)
            if gap > GAP_LIMIT:
                out.problems.append(f"{n}: {x!r} vs {y!r}")
    return out


#: Largest Real difference allowed between the two runs, relative to the variable's range
#: (measured: 2.7e-16). The two binaries do the same IEEE arithmetic (SSE2, no fused
#: multiply-add) but not the same math library: glibc's libm on Linux, mingw-w64's static
#: one (x87 based) and msvcrt's tanh on Windows, which differ in the last bit for some
#: arguments (sin, cos, exp, log, pow about 0.1 %, log1p 7 %, tanh 4 % of random
#: arguments) and near zeros of sin and cos by more ulps, but not more than 1e-16 of
#: the value's range (the argument reduction).
GAP_LIMIT = 1e-13


# -- the DLLs ---------------------------------------------------------------------------------
@needs_mingw
@needs_objdump
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_dll_needs_only_system_dlls_and_exports_only_fmi(name: str, fmi: int,
                                                         targets: nh.Targets) -> None:
    target = targets(name, fmi)
    text = objdump(dll(target))
    imports = dll_imports(text)
    assert imports, text[:2000]
    foreign = [d for d in imports if not SYSTEM_DLLS.fullmatch(d)]
    assert not foreign, f"{dll(target).name} imports {foreign} (static runtime expected)"
    assert "file format pei-x86-64" in text, text[:300]
    exports = dll_exports(text)
    assert exports and all(e.startswith(f"fmi{fmi}") for e in exports), exports
    if NM is not None:  # the same FMI functions as the linux64 binary
        proc = subprocess.run([NM, "-D", "--defined-only", str(target.binary)],
                              capture_output=True, text=True, check=True)
        linux = {ln.split()[-1] for ln in proc.stdout.splitlines() if ln.strip()}
        assert set(exports) == linux


@needs_mingw
def test_win64_binaries_are_in_every_fmu_and_validate(targets: nh.Targets) -> None:
    for name in NAMES:
        for fmi in VERSIONS:
            target = targets(name, fmi)
            assert dll(target).is_file() and target.binary.is_file()
            fmu = target.unzipped.parent / f"{name}.fmu"
            with zipfile.ZipFile(fmu) as zf:
                binaries = sorted(n for n in zf.namelist() if n.startswith("binaries/"))
            # (and aarch64's when its cross compiler is installed: tests/test_aarch64.py)
            assert binaries == sorted(
                f"binaries/{TARGETS[t].folders[fmi]}/{name}{TARGETS[t].suffix}"
                for t in native.resolve_platforms(None, warn=False)), binaries
    # Validation: build_native ran fmpy's validator on every one of these FMUs and refuses
    # any problem (targets() re-raises a refused build), a minute for the controller's two.


@needs_mingw
def test_win64_build_is_reproducible(tmp_path: Path, targets: nh.Targets) -> None:
    first = targets("Actuator", 3).unzipped.parent / "Actuator.fmu"
    # the same platforms as the first build (every cross compiler installed: aarch64 too)
    again = build_native("Actuator", tmp_path, fmi=3)
    assert "binaries/x86_64-windows/Actuator.dll" in zipfile.ZipFile(again).namelist()
    assert again.read_bytes() == first.read_bytes()  # no PE time stamp, no path in it


# -- wine: the same script, the same text -------------------------------------------------
@needs_mingw
@needs_wine
@pytest.mark.parametrize("fmi", VERSIONS, ids=lambda v: f"fmi{v}")
@pytest.mark.parametrize("name", NAMES)
def test_wine_run_agrees_with_linux_run(name: str, fmi: int, targets: nh.Targets,
                                        hosts: dict[str, dict[int, Path]], wine: Wine) -> None:
    target = targets(name, fmi)
    ops = windows_ops(target)
    text = nh.script(target, ops)
    linux = nh.run_host(hosts["linux64"][fmi], target, text)
    assert linux.returncode == 0, linux.stderr[-4000:]
    win = wine.run(hosts["win64"][fmi], [wine.path(target.unzipped), target.identifier,
                                        target.token, "-"], text)
    assert win.returncode == 0, f"exit code {win.returncode}:\n{win.stderr[-4000:]}"
    # the paths were all driven (messages of the FMU, logged through the host)
    assert f"{target.identifier}: 1 invalid parameter(s)" in win.stderr
    assert "bad magic" in win.stderr
    if target.inputs:
        assert "not finite" in win.stderr
    agree = agreement(target, ops, linux.stdout, win.stdout)
    print(f"{name} FMI {fmi}, wine vs linux64: {agree}")
    assert not agree.problems, f"{name} FMI {fmi}: {agree}:\n" + "\n".join(agree.problems[:20])
    assert agree.values > 100
    # every message (values in them included) is the same text
    assert win.stderr == linux.stderr, "the log messages differ"


@needs_mingw
@needs_wine
def test_readme_line_builds_the_dll_from_sources(tmp_path: Path, targets: nh.Targets,
                                                 hosts: dict[str, dict[int, Path]],
                                                 wine: Wine) -> None:
    """The by-hand line of the README, from the FMU's sources/ alone, gives a DLL that
    runs the same as the shipped one, bit for bit."""
    target = targets("Controller", 2)
    folder = tmp_path / "by_hand"
    shutil.copytree(target.unzipped, folder)
    shutil.rmtree(folder / "binaries")
    sources = folder / "sources"
    out = folder / "binaries" / "win64" / "Controller.dll"
    out.parent.mkdir(parents=True)
    subprocess.run([MINGW, "-std=c99", "-O2", "-ffp-contract=off", "-shared", "-static",
                    "-static-libgcc", "-s", f"-I{fmi_headers()}",
                    *sorted(str(f) for f in sources.glob("*.c")), "-o", str(out), "-lm"],
                   check=True, capture_output=True, cwd=sources)
    sc = nh.BY_NAME["Controller"]
    text = nh.script(target, sc.ops(target))
    runs = [wine.run(hosts["win64"][2], [wine.path(d), "Controller", target.token, "-"], text)
            for d in (target.unzipped, folder)]
    assert all(r.returncode == 0 for r in runs), runs[1].stderr[-2000:]
    assert runs[1].stdout == runs[0].stdout and runs[0].stdout.count("\n") > 3


# -- without the cross compiler -----------------------------------------------------------------
def _build_fmus(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), *args],
                          capture_output=True, text=True, env=env, timeout=300)


def test_without_cross_compiler_linux_builds_and_win64_is_an_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    missing = "x86_64-w64-mingw32-gcc-not-installed"
    # no cross compiler at all (aarch64's too): the one warning line names both
    env = {**os.environ, "WIN64_CC": missing, "AARCH64_CC": "aarch64-linux-gnu-gcc-not-here"}
    common = ("--flavour", "native", "--only", "Reference")
    # asked for by name: an error naming the compiler, nothing built
    proc = _build_fmus(*common, "--platform", "win64", "--dest", str(tmp_path / "w"), env=env)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "error:" in proc.stderr and missing in proc.stderr and "win64" in proc.stderr
    assert not (tmp_path / "w").exists()
    # by default: linux64 only, and one warning line for the two FMUs
    proc = _build_fmus(*common, "--dest", str(tmp_path / "d"), env=env)
    assert proc.returncode == 0, proc.stderr
    warning = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(warning) == 1 and "warning:" in warning[0] and missing in warning[0], warning
    for fmi, folder in ((2, tmp_path / "d"), (3, tmp_path / "d" / "fmi3")):
        fmu = folder / "Reference.fmu"
        with zipfile.ZipFile(fmu) as zf:
            binaries = [n for n in zf.namelist() if n.startswith("binaries/")]
            md = zf.read("modelDescription.xml").decode()
        assert binaries == [f"binaries/{TARGETS['linux64'].folders[fmi]}/Reference.so"]
        # the token depends on the sources only, not on the compilers installed
        assert native_token("Reference", fmi) in md
        assert not is_stale_native("Reference", folder, fmi, platforms=("linux64",))
        assert is_stale_native("Reference", folder, fmi, platforms=("linux64", "win64"))
    # the library: the same error, and one warning for the default
    monkeypatch.setenv("WIN64_CC", missing)
    monkeypatch.setenv("AARCH64_CC", env["AARCH64_CC"])
    with pytest.raises(BuildError, match=re.escape(missing)):
        build_native("Reference", tmp_path / "lib", platforms=("win64",))
    monkeypatch.setattr(native, "_warned_no_win64", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert native.default_platforms() == ("linux64",)
        assert native.default_platforms() == ("linux64",)
    assert [str(w.message) for w in caught] == [native.no_cross_message()]  # once
    assert missing in str(caught[0].message)
