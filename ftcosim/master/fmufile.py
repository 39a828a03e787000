"""Reading an FMU file: a sound archive, FMI 2 or 3, a readable description, a binary here."""
from __future__ import annotations

import zipfile
import zlib
from collections import Counter
from pathlib import Path
from typing import Any

import fmpy
from fmpy import read_model_description
from fmpy.model_description import ModelDescription

__all__ = ["read_fmu"]


#: Archives whose every member was read back with a good CRC, by (path, size, mtime,
#: ctime): the check reads the whole FMU (a few ms), and a campaign checks the same FMUs
#: for every run. The ctime changes with every write, even one that keeps size and mtime
#: (os.utime itself sets it), so a rewritten archive is read again.
_SOUND_ARCHIVES: set[tuple[str, int, int, int]] = set()
#: What zipfile and zlib raise for a damaged archive or member (no common base class).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError,
               OSError, ValueError, KeyError)


def _check_archive(path: Path) -> None:
    """Every member of the zip ``path`` reads back intact (CRC); ValueError otherwise.

    Done before anything is instantiated: fmpy extracts the whole archive when the FMU
    is loaded, so a damaged member anywhere would fail the run only then.
    """
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if key in _SOUND_ARCHIVES:
        return
    member = None
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                member = info.filename
                with z.open(info) as fh:
                    while fh.read(1 << 20):
                        pass
    except _ZIP_ERRORS as exc:
        text = str(exc) or type(exc).__name__
        where = f" (member {member!r})" if member is not None and member not in text else ""
        raise ValueError(f"{path.name} is a damaged zip archive{where}: {text}") from None
    _SOUND_ARCHIVES.add(key)


def _declared_version(path: Path) -> str:
    """``fmiVersion`` of the model description's root element, read before fmpy parses it
    (fmpy reads an FMI 2 layout that claims 1.0 as FMI 1 and fails with an unrelated
    message)."""
    from xml.etree import ElementTree as ET

    try:
        with zipfile.ZipFile(path) as z, z.open("modelDescription.xml") as fh:
            # A document without an element raises ParseError ("no element found") here.
            root = next(el for _event, el in ET.iterparse(fh, events=("start",)))
    except KeyError:
        raise ValueError(f"{path.name} has no modelDescription.xml at the archive root") \
            from None
    except (ET.ParseError, LookupError) as exc:  # LookupError: an unknown encoding
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: not well-formed "
                         f"XML: {exc}") from None
    if root.tag != "fmiModelDescription":
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: root element "
                         f"<{root.tag}>, expected <fmiModelDescription>")
    version = root.get("fmiVersion")
    if version is None:
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: no fmiVersion")
    return version


def read_fmu(path: Path) -> ModelDescription:
    """The model description of ``path``; ValueError with a one-line reason otherwise."""
    try:
        found = path.is_file()
    except OSError as exc:  # a name too long for the file system
        raise ValueError(f"FMU file not found: {path} ({exc.strerror})") from None
    if not found:
        raise ValueError(f"FMU file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"not an FMU (not a zip file): {path}")
    _check_archive(path)
    version = _declared_version(path)
    if not version.startswith(("2.", "3.")):
        raise ValueError(f"{path.name} is FMI {version}; FMI 2.0 and 3.0 are supported")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for broken descriptions
        # fmpy's KeyError: a reference (e.g. a value reference in ModelStructure) to
        # something the description does not define
        text = str(exc) if not isinstance(exc, KeyError) else \
            f"refers to {exc.args[0] if exc.args else 'something'!r}, which it does not define"
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: {text}") from None
    if md.coSimulation is None and md.modelExchange is None:
        raise ValueError(f"{path.name} has neither a CoSimulation nor a ModelExchange "
                         "interface")
    twice = [name for name, n in Counter(v.name for v in md.modelVariables).items() if n > 1]
    if twice:
        raise ValueError(f"{path.name} declares the variable name "
                         f"{', '.join(repr(n) for n in twice)} more than once")
    _check_binary(path, md, md.coSimulation or md.modelExchange)
    return md


def _check_binary(path: Path, md: ModelDescription, interface: Any) -> None:
    """The shared library of ``interface`` (md.coSimulation or md.modelExchange) is there."""
    plat = fmpy.platform if md.fmiVersion.startswith("2.") else fmpy.platform_tuple
    lib = f"binaries/{plat}/{interface.modelIdentifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    if lib not in names:
        hint = "; it has sources only: compile them first" if any(
            n.startswith("sources/") for n in names) else ""
        raise ValueError(f"{path.name} has no binary for this platform ({lib}){hint}")
