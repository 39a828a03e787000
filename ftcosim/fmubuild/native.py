"""Native FMUs: each component's C model on the shared C FMI layer, FMI 2.0 and FMI 3.0.

One source per component (``components/<name>/<name>.c``) and one FMI layer shared by
all (``components/native/``). The model description, the C header of value references
(:mod:`ftcosim.fmubuild.cconfig`) and the pythonfmu twin all come from the interface
table, so they cannot drift apart. Every native FMU is also a source FMU: ``sources/``
holds every file needed to compile it elsewhere (FMI 2: ``SourceFiles`` in the model
description; FMI 3: ``sources/buildDescription.xml``), and binaries are compiled here,
warnings as errors, only FMI symbols exported: linux64 with the system C compiler, and
win64 with the mingw-w64 cross compiler when it is installed (static runtime: the DLL
needs only Windows system DLLs), and aarch64 Linux with Debian's gcc-aarch64-linux-gnu
when it is installed (the linux64 flags; the library needs only libc and libm). Each FMU
also describes itself (:mod:`ftcosim.fmubuild.selfdoc`): documentation/index.html, icon,
display units, FMI 3 terminals, FMI-LS-REF reference results.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import uuid
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from xml.etree import ElementTree as ET

from ftcosim.fmubuild.build import (
    COMPONENTS,
    COMPONENTS_DIR,
    BuildError,
    _rewrite_zip,
    complete_model_description,
    interface_rows,
    load_interface,
    pretty_xml,
)
from ftcosim.fmubuild.build3 import _insert_definitions, _structure, _variable
from ftcosim.fmubuild.cconfig import config_header
from ftcosim.fmubuild.me_description import add_model_exchange2, add_model_exchange3
from ftcosim.fmubuild.selfdoc import add_display_units, add_mode_annotation, fmu_files
from ftcosim.fmubuild.selfdoc import inputs as selfdoc_inputs

__all__ = ["NATIVE_DIR", "CFLAGS", "PLATFORMS", "WIN64_CFLAGS", "WIN64_LDFLAGS", "TARGETS",
           "Target", "LOG_CATEGORIES", "build_native", "build_native_all", "native_token",
           "is_stale_native", "model_source", "source_files", "fmi_headers",
           "compile_binary", "default_platforms", "resolve_platforms", "cross_compiler",
           "AARCH64_CC", "AARCH64_FOLDER", "cross_compilers", "no_cross_message"]

NATIVE_DIR = COMPONENTS_DIR / "native"
#: The shared layer, in compile order; the front-end of the FMI version comes next.
FRAMEWORK = ("ftc_util.c", "ftc_instance.c")
HEADERS = ("ftc_model.h", "ftc_instance.h")
FRONTENDS = {2: "ftc_fmi2.c", 3: "ftc_fmi3.c"}
#: Binary folder of this platform (linux64, always built) per FMI version.
PLATFORMS = {2: "linux64", 3: "x86_64-linux"}
#: No fused multiply-add (-ffp-contract=off): the C models then round as the Python
#: oracle does, to the last bit where the operation order is the same.
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC",
          "-fvisibility=hidden", "-ffp-contract=off")
#: win64 (mingw-w64): the same language and warning flags. No -fPIC / -fvisibility: a PE
#: DLL exports exactly what is declared __declspec(dllexport), which the FMI headers do
#: for the FMI functions on _WIN32. -std=c99 makes mingw-w64 use its own C99 printf
#: family (__USE_MINGW_ANSI_STDIO), linked statically, so "%zu" prints right; the
#: layer's printf-like functions are checked against that dialect (FTC_PRINTF).
WIN64_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                "-ffp-contract=off")
#: Static runtime (no libgcc_s / libwinpthread DLL: imports are KERNEL32 and msvcrt
#: only). Stripped, without the PE time stamp and with the default image base (ld's
#: auto image base hashes the output path), so the same sources give the same bytes.
WIN64_LDFLAGS = ("-static", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp",
                 "-Wl,--disable-auto-image-base")
#: The cross compiler's default name (Debian/Ubuntu: gcc-mingw-w64-x86-64); WIN64_CC
#: in the environment overrides it.
WIN64_CC = "x86_64-w64-mingw32-gcc"
#: aarch64 Linux (Debian/Ubuntu: gcc-aarch64-linux-gnu); AARCH64_CC overrides it.
AARCH64_CC = "aarch64-linux-gnu-gcc"
#: Binary folder of aarch64 Linux in FMI 3.0 (platform tuple) and in FMI 2.0 too: FMI
#: 2.0.4 standardises linux64 as 64-bit *x86* only and says "for any other platforms the
#: platform tuples defined in the FMI 3.0 Specification ... should be used".
AARCH64_FOLDER = "aarch64-linux"


@dataclass(frozen=True)
class Target:
    """A platform the native build compiles for."""

    name: str                    # build_fmus.py --platform NAME
    folders: dict[int, str]      # binaries/<folder>/ per FMI version
    suffix: str                  # of the shared library
    cc_env: str                  # environment variable naming the compiler
    cc_default: str
    cflags: tuple[str, ...]
    ldflags: tuple[str, ...]
    hint: str                    # how to get the compiler


TARGETS = {
    "linux64": Target("linux64", PLATFORMS, ".so", "CC", "gcc", CFLAGS, (),
                      "set CC or install gcc"),
    "win64": Target("win64", {2: "win64", 3: "x86_64-windows"}, ".dll", "WIN64_CC",
                    WIN64_CC, WIN64_CFLAGS, WIN64_LDFLAGS,
                    "apt-get install gcc-mingw-w64-x86-64, or set WIN64_CC"),
    # The linux64 flags: an ELF shared object like the linux64 one, -fvisibility=hidden.
    "aarch64": Target("aarch64", {2: AARCH64_FOLDER, 3: AARCH64_FOLDER}, ".so", "AARCH64_CC",
                      AARCH64_CC, CFLAGS, (),
                      "apt-get install gcc-aarch64-linux-gnu, or set AARCH64_CC"),
}
#: The platforms built only when their (cross) compiler is installed.
CROSS = ("win64", "aarch64")
LOG_CATEGORIES = (
    ("logStatusWarning", "Messages with Warning status"),
    ("logStatusDiscard", "Messages with Discard status"),
    ("logStatusError", "Messages with Error status (always sent)"),
    ("logStatusFatal", "Messages with Fatal status (always sent)"),
    ("logAll", "Every message"),
)
_NAMESPACE = uuid.UUID("3d0f6c2e-8a41-4b7f-9e15-7c2b5a9d0e63")
_GENERATION_TOOL = "ftcosim native build (C99, components/native)"


def model_source(name: str) -> Path:
    """The C model of component ``name``."""
    folder = COMPONENTS[name].folder
    return COMPONENTS_DIR / folder / f"{folder}.c"


def source_files(name: str, fmi: int) -> list[Path]:
    """The hand-written C files compiled into the FMU, in compile order."""
    return [*(NATIVE_DIR / f for f in FRAMEWORK), NATIVE_DIR / FRONTENDS[fmi],
            model_source(name)]


def _config_name(name: str) -> str:
    return f"{COMPONENTS[name].folder}_config.h"


def fmi_headers() -> Path:
    """The standard FMI 2.0 / 3.0 headers fmpy ships (``fmpy/c-code``)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file() or not (path / "fmi3Functions.h").is_file():
        raise BuildError(f"the FMI headers are missing from {path} (fmpy's c-code folder)")
    return path


def native_token(name: str, fmi: int) -> str:
    """GUID / instantiationToken: a hash of every input of the build."""
    itf_file = COMPONENTS_DIR / COMPONENTS[name].folder / f"{COMPONENTS[name].interface_module}.py"
    # Every platform's flags, whichever binaries a given build carries: the token is a
    # function of the sources alone, not of the compilers installed.
    flags = " | ".join(f"{t.name}: {' '.join(t.cflags + t.ldflags)}" for t in TARGETS.values())
    digest = hashlib.sha256(f"native fmi{fmi} {flags}".encode())
    for path in [itf_file, *source_files(name, fmi), *(NATIVE_DIR / h for h in HEADERS),
                 Path(__file__), Path(config_header.__code__.co_filename),
                 Path(add_model_exchange2.__code__.co_filename),
                 *selfdoc_inputs(name)]:  # documentation, icon, terminals, references
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return "{" + str(uuid.uuid5(_NAMESPACE, digest.hexdigest())) + "}"


# -- model descriptions ----------------------------------------------------------
def _log_categories(root: ET.Element) -> None:
    cats = ET.SubElement(root, "LogCategories")
    for cname, text in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", name=cname, description=text)


def _default_experiment(root: ET.Element, itf: ModuleType) -> None:
    exp = itf.DEFAULT_EXPERIMENT
    ET.SubElement(root, "DefaultExperiment", startTime=repr(float(exp["start"])),
                  stopTime=repr(float(exp["stop"])), stepSize=repr(float(exp["step"])))


def model_description2(itf: ModuleType, token: str, c_files: list[str]) -> bytes:
    """FMI 2.0 model description of the native FMU (value reference = table row)."""
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=itf.MODEL_NAME,
                      guid=token, description=itf.DESCRIPTION,
                      generationTool=_GENERATION_TOOL, variableNamingConvention="structured",
                      numberOfEventIndicators="0")
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=itf.MODEL_NAME,
                       canNotUseMemoryManagementFunctions="true",
                       maxOutputDerivativeOrder="0", canRunAsynchronuously="false",
                       providesDirectionalDerivative="false")
    files = ET.SubElement(cs, "SourceFiles")
    for f in c_files:
        ET.SubElement(files, "File", name=f)
    _log_categories(root)
    _default_experiment(root, itf)
    mv = ET.SubElement(root, "ModelVariables")
    for vr, row in enumerate(itf.VARIABLES):
        attrs = {"name": row["name"], "valueReference": str(vr), "causality": row["causality"]}
        if row.get("description"):
            attrs["description"] = row["description"]
        ET.SubElement(mv, "ScalarVariable", attrs)
    ET.SubElement(root, "ModelStructure")
    xml = complete_model_description(ET.tostring(root), itf, token,
                                     needs_execution_tool=False)
    root = ET.fromstring(xml)
    add_model_exchange2(root, itf)  # the same binary serves both interfaces
    add_display_units(root)
    add_mode_annotation(root, itf)  # which parameters act in which mode
    return pretty_xml(root)


def model_description3(itf: ModuleType, token: str) -> bytes:
    """FMI 3.0 model description of the native FMU (value reference = table row + 1)."""
    state = "true" if getattr(itf, "CAN_GET_AND_SET_STATE", False) else "false"
    root = ET.Element("fmiModelDescription", fmiVersion="3.0", modelName=itf.MODEL_NAME,
                      instantiationToken=token, description=itf.DESCRIPTION,
                      generationTool=_GENERATION_TOOL, variableNamingConvention="structured")
    ET.SubElement(root, "CoSimulation", modelIdentifier=itf.MODEL_NAME,
                  needsExecutionTool="false", canBeInstantiatedOnlyOncePerProcess="false",
                  canGetAndSetFMUState=state, canSerializeFMUState=state,
                  providesDirectionalDerivatives="false", providesAdjointDerivatives="false",
                  canHandleVariableCommunicationStepSize="true", maxOutputDerivativeOrder="0",
                  providesIntermediateUpdate="false", hasEventMode="false")
    rows = interface_rows(itf)
    _log_categories(root)
    _default_experiment(root, itf)
    mv = ET.SubElement(root, "ModelVariables")
    # FMI 3.0 wants one independent variable: time at value reference 0, then row i at
    # i + 1 (the layout of the pythonfmu3 twin; the front-end maps them).
    ET.SubElement(mv, "Float64", name="time", valueReference="0", causality="independent",
                  variability="continuous", unit="s", description="Simulation time")
    for vr, row in enumerate(rows, start=1):
        mv.append(_variable(row, vr))
    _structure(ET.SubElement(root, "ModelStructure"), rows, first_vr=1)
    _insert_definitions(root, [*rows, {"unit": "s"}], getattr(itf, "ENUMERATIONS", {}))
    add_model_exchange3(root, itf)  # the same binary serves both interfaces
    add_display_units(root)
    add_mode_annotation(root, itf)  # which parameters act in which mode
    return pretty_xml(root)


def build_description3(identifier: str, c_files: list[str]) -> bytes:
    """``sources/buildDescription.xml`` of an FMI 3.0 source FMU."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier,
                           description="C99; link with the math library (-lm)")
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for f in c_files:
        ET.SubElement(files, "SourceFile", name=f)
    ET.SubElement(config, "Library", name="m", description="the C math library")
    return pretty_xml(root)


# -- compiling ---------------------------------------------------------------------
def _compiler(cc: str | None, target: str = "linux64") -> str:
    t = TARGETS[target]
    cc = cc or os.environ.get(t.cc_env) or t.cc_default
    found = shutil.which(cc)
    if found is None:
        raise BuildError(f"{t.name} binaries need the C compiler {cc!r}, which is not "
                         f"installed ({t.hint})")
    return found


def cross_compiler(target: str = "win64") -> str | None:
    """The cross compiler's path of ``target`` (win64, aarch64), or None when it is not
    installed."""
    t = TARGETS[target]
    return shutil.which(os.environ.get(t.cc_env) or t.cc_default)


def cross_compilers() -> dict[str, str | None]:
    """Every cross platform and its compiler's path (None: not installed)."""
    return {t: cross_compiler(t) for t in CROSS}


_warned_no_win64 = False


def default_platforms(warn: bool = True) -> tuple[str, ...]:
    """linux64, and each cross platform whose compiler is installed (for the others one
    warning, once)."""
    global _warned_no_win64
    found = cross_compilers()
    if warn and not _warned_no_win64 and None in found.values():
        _warned_no_win64 = True
        warnings.warn(no_cross_message(), stacklevel=3)
    return ("linux64", *(t for t in CROSS if found[t] is not None))


def no_win64_message() -> str:
    cc = os.environ.get("WIN64_CC") or WIN64_CC
    return (f"{cc} not found: native FMUs get linux64 binaries only, no win64 "
            f"({TARGETS['win64'].hint})")


def no_cross_message() -> str:
    """One line for every cross compiler not installed ('' when all are)."""
    parts = []
    for t, cc in cross_compilers().items():
        if cc is None:
            name = os.environ.get(TARGETS[t].cc_env) or TARGETS[t].cc_default
            parts.append(f"{name} not found: native FMUs get no {t} binaries "
                         f"({TARGETS[t].hint})")
    return "; ".join(parts)


def resolve_platforms(platforms: tuple[str, ...] | list[str] | None,
                      warn: bool = True) -> tuple[str, ...]:
    """The platforms of a build in a fixed order; None is :func:`default_platforms`.

    linux64 is always built (the FMUs are validated and run here); a platform asked for
    by name whose compiler is missing is a BuildError naming the compiler.
    """
    if platforms is None:
        return default_platforms(warn)
    unknown = sorted(set(platforms) - set(TARGETS))
    if unknown:
        raise BuildError(f"unknown platform(s) {', '.join(unknown)} "
                         f"(the native build makes {', '.join(TARGETS)})")
    chosen = tuple(t for t in TARGETS if t in platforms or t == "linux64")
    for t in chosen:
        _compiler(None, t)  # BuildError now, before anything is built
    return chosen


def _compile_cmd(src: Path, c_files: list[str], out: Path, cc: str | None, target: str,
                 extra: tuple[str, ...] = ()) -> list[str]:
    t = TARGETS[target]
    return [_compiler(cc, target), *t.cflags, *extra, "-shared", f"-I{src}",
            f"-I{fmi_headers()}", *(str(src / f) for f in c_files), "-o", str(out),
            *t.ldflags, "-lm"]


def compile_binary(src: Path, c_files: list[str], out: Path, cc: str | None = None,
                   extra: tuple[str, ...] = (), target: str = "linux64") -> Path:
    """Compile ``src/<c_files>`` into the shared library ``out``; BuildError on failure."""
    return _compile_all(src, c_files, {target: out}, {target: cc} if cc else {}, extra)[target]


def _compile_all(src: Path, c_files: list[str], outs: dict[str, Path],
                 ccs: dict[str, str], extra: tuple[str, ...] = ()) -> dict[str, Path]:
    """Compile for every target of ``outs`` at once (one process each); BuildError on the
    first failure, in target order."""
    cmds = {t: _compile_cmd(src, c_files, out, ccs.get(t), t, extra) for t, out in outs.items()}
    procs = {t: subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True) for t, cmd in cmds.items()}
    errors = {t: proc.communicate()[1] for t, proc in procs.items()}  # drains the pipes
    for t, err in errors.items():
        if procs[t].returncode != 0:
            raise BuildError(f"{outs[t].name} ({t}): compiling failed "
                             f"({' '.join(cmds[t])}):\n{err.strip()}")
    return outs


def _zip(fmu: Path, files: dict[str, bytes]) -> None:
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for arcname, data in files.items():
            zf.writestr(arcname, data)
    # Fixed dates and sorted entries: the same sources give the same bytes.
    with zipfile.ZipFile(fmu) as zf:
        md = zf.read("modelDescription.xml")
    _rewrite_zip(fmu, md)


def build_native(name: str, dest: Path, fmi: int = 2, cc: str | None = None,
                 platforms: tuple[str, ...] | list[str] | None = None,
                 validate: bool = True) -> Path:
    """Build ``dest/<name>.fmu``: a native FMI ``fmi`` (2 or 3) source FMU with binaries.

    ``platforms``: see :func:`resolve_platforms` (default: linux64, and each cross
    platform whose compiler is installed); ``cc`` is the linux64 compiler. ``validate``:
    fmpy's validator (minutes on the Controller's ME variables); only tests that check
    other things of FMUs validated elsewhere turn it off.
    """
    from fmpy.validation import validate_fmu

    if fmi not in FRONTENDS:
        raise BuildError(f"FMI version {fmi!r}: the native build makes 2 and 3")
    platforms = resolve_platforms(platforms)
    missing = [str(p) for p in source_files(name, fmi) if not p.is_file()]
    if missing:
        raise BuildError(f"{name}: native sources missing: {', '.join(missing)}")
    itf = load_interface(name)
    token = native_token(name, fmi)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    sources = {p.name: p.read_bytes() for p in source_files(name, fmi)}
    sources.update({h: (NATIVE_DIR / h).read_bytes() for h in HEADERS})
    sources[_config_name(name)] = config_header(itf, token).encode()
    c_files = [p.name for p in source_files(name, fmi)]
    with tempfile.TemporaryDirectory(prefix=f"ftcosim-native-{name}-") as tmp:
        src = Path(tmp)
        for fname, data in sources.items():
            (src / fname).write_bytes(data)
        outs = {t: src / t / f"{itf.MODEL_NAME}{TARGETS[t].suffix}" for t in platforms}
        for out in outs.values():
            out.parent.mkdir()
        libs = _compile_all(src, c_files, outs, {"linux64": cc} if cc else {})
        files = {"modelDescription.xml": (model_description2(itf, token, c_files) if fmi == 2
                                          else model_description3(itf, token))}
        for t, lib in libs.items():
            files[f"binaries/{TARGETS[t].folders[fmi]}/{lib.name}"] = lib.read_bytes()
    files.update({f"sources/{k}": v for k, v in sorted(sources.items())})
    if fmi == 3:
        files["sources/buildDescription.xml"] = build_description3(itf.MODEL_NAME, c_files)
    # documentation/index.html, icon, FMI 3 terminals, FMI-LS-REF reference results
    files.update(fmu_files(name, itf, fmi))
    fmu = dest / f"{name}.fmu"
    _zip(fmu, files)
    problems = validate_fmu(str(fmu)) if validate else []
    if problems:
        raise BuildError(f"{fmu}: fmpy.validation.validate_fmu reports {len(problems)} "
                         "problem(s): " + "; ".join(problems))
    return fmu


def is_stale_native(name: str, fmu_dir: Path, fmi: int = 2,
                    platforms: tuple[str, ...] | list[str] | None = None) -> bool:
    """True when ``fmu_dir/<name>.fmu`` is missing, not built from the current sources or
    without the binary of one of ``platforms`` (default: those a build here makes)."""
    path = Path(fmu_dir) / f"{name}.fmu"
    wanted = resolve_platforms(None, warn=False) if platforms is None else tuple(platforms)
    unknown = sorted(set(wanted) - set(TARGETS))
    if unknown:
        raise BuildError(f"unknown platform(s) {', '.join(unknown)}")
    try:
        with zipfile.ZipFile(path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
            held = set(zf.namelist())
    except (OSError, zipfile.BadZipFile, KeyError, ET.ParseError):
        return True
    key = "guid" if fmi == 2 else "instantiationToken"
    ident = name
    cs = root.find("CoSimulation")
    if cs is not None and cs.get("modelIdentifier"):
        ident = cs.get("modelIdentifier")
    for t in wanted:
        if f"binaries/{TARGETS[t].folders[fmi]}/{ident}{TARGETS[t].suffix}" not in held:
            return True
    return root.get(key) != native_token(name, fmi)


def build_native_all(dest: Path, names: list[str] | None = None, fmi: int = 2,
                     only_stale: bool = False, cc: str | None = None,
                     platforms: tuple[str, ...] | list[str] | None = None) -> list[Path]:
    """Build the named native FMUs (default: all four) into ``dest``."""
    platforms = resolve_platforms(platforms)
    built = []
    for name in names or list(COMPONENTS):
        if only_stale and not is_stale_native(name, dest, fmi, platforms):
            continue
        built.append(build_native(name, dest, fmi, cc, platforms))
    return built
