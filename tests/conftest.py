"""Shared fixtures: each available FMU built once per session, fmpy instances with log capture.

Every test that takes ``fmus`` (or ``instantiate``) runs twice: against the native C FMU
and against its pythonfmu twin (FMI 2.0 both), which share one interface contract.

A component is *available* when its wrapper script exists; its tests are skipped only until
then. Once the script exists, a build failure is a test failure, not a skip.
"""
from __future__ import annotations

import atexit
import fcntl
import itertools
import logging
import os
import shutil
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

# Before any pythonfmu FMU is loaded: its embedded interpreter puts the FMU's resources on
# sys.path, and a first ``import pythonfmu`` from there would find the FMU's bundled copy
# (no builder binaries), breaking every later build whichever test happened to run first.
import pythonfmu.builder  # noqa: F401
from fixtures.mock_fmus import mock_dir
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription
from hypothesis import settings

from ftcosim.fmubuild.build import COMPONENTS, COMPONENTS_DIR, build_one
from ftcosim.fmubuild.native import build_native

FLAVOURS = ("native", "python")

# Property tests: no example database (it would be written into the work tree), no
# per-example deadline (a timed assertion on a shared machine), and examples derived from
# each test's name so that every run, in any order, checks the same cases.
settings.register_profile("ftcosim", database=None, deadline=None, derandomize=True,
                          max_examples=60)
settings.load_profile("ftcosim")


def _remove_emptied_temp_root(root: Path) -> None:
    try:
        root.rmdir()  # only when empty: a failed test's folder, or other runs', stay
    except OSError:
        pass


@pytest.hookimpl(trylast=True)  # after the tmp_path plugin has set up its factory
def pytest_configure(config: pytest.Config) -> None:
    # Started as a background job of a script, the test process inherits SIGINT ignored
    # (and Python then installs no handler); the Ctrl-C tests, and every ftcosim child
    # they start, need the usual KeyboardInterrupt handler.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # hypothesis also caches data (constants, unicode tables) in ./.hypothesis: keep it in
    # this run's temporary folder, never in the work tree.
    from hypothesis.configuration import set_hypothesis_home_dir

    set_hypothesis_home_dir(config._tmp_path_factory.mktemp("hypothesis", numbered=False))
    # pytest removes the passing tests' folders at exit (tmp_path_retention_policy): this
    # handler, registered before that one, runs after it and removes pytest's emptied
    # per-user folder (atexit is last-in first-out).
    root = config._tmp_path_factory.getbasetemp().parent  # pytest-of-<user>
    atexit.register(_remove_emptied_temp_root, root)

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")


def wrapper_path(name: str) -> Path:
    comp = COMPONENTS[name]
    return COMPONENTS_DIR / comp.folder / comp.script


def available(name: str) -> bool:
    return wrapper_path(name).is_file()


def component_params(names: list[str] | None = None) -> list[Any]:
    """pytest params over components, skipped (with the reason) while a wrapper is missing."""
    params = []
    for name in names or list(COMPONENTS):
        missing = not available(name)
        reason = f"{wrapper_path(name).relative_to(COMPONENTS_DIR.parent)} does not exist yet"
        params.append(pytest.param(name, id=name,
                                   marks=pytest.mark.skipif(missing, reason=reason)))
    return params


#: How an FMU refuses bad parameters at fmi2ExitInitializationMode: pythonfmu 0.7.0 turns
#: every Python exception into fmi2Fatal (docs/design.md); the native FMUs return fmi2Error
#: and stay freeable.
REFUSAL = {"native": (3, "ERROR"), "python": (4, "FATAL")}


@contextmanager
def _exclusive(lock: Path) -> Iterator[None]:
    """Hold an exclusive lock on the file ``lock`` (created if missing)."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


class FmuBuilds:
    """Builds an FMU the first time it is asked for, then hands out the same file.

    Lazy per component so that one broken component fails its own tests only. A failed
    build is remembered and re-raised, never retried (a retry would cost time and could
    hide a nondeterministic build). Under pytest-xdist the workers of a run share one
    ``root``: the first to ask builds (a lock per FMU), the others take its file.
    """

    def __init__(self, root: Path, flavour: str = "python", local: Path | None = None) -> None:
        self.root = root  # the builds (shared by the workers of a run)
        #: this process's unzipped copies (pythonfmu imports from them); default: root
        self.local = root if local is None else local
        self.flavour = flavour
        self._paths: dict[str, Path] = {}
        self._errors: dict[str, BaseException] = {}
        self._unzipped: dict[str, tuple[str, ModelDescription]] = {}

    def _build(self, name: str) -> Path:
        done = self.root / f"{name}.built"  # written after the build: holds its path
        with _exclusive(self.root / f"{name}.lock"):
            if done.is_file():
                return Path(done.read_text(encoding="utf-8"))
            build = self.root / "build"
            path = (build_native(name, build) if self.flavour == "native"
                    else build_one(name, build))
            done.write_text(str(path), encoding="utf-8")
            return path

    def path(self, name: str) -> Path:
        if name in self._errors:
            raise self._errors[name]
        if name not in self._paths:
            try:
                self._paths[name] = self._build(name)
            except Exception as exc:  # remembered and re-raised for every test of name
                self._errors[name] = exc
                raise
        return self._paths[name]

    def unzipped(self, name: str) -> tuple[str, ModelDescription]:
        """(unzip directory, model description); one extraction per process and FMU."""
        if name not in self._unzipped:
            path = self.path(name)
            self._unzipped[name] = (extract(str(path), str(self.local / f"unzip_{name}")),
                                    read_model_description(str(path)))
        return self._unzipped[name]


def _shared_builds(factory: pytest.TempPathFactory) -> Path | None:
    """The folder of the FMU builds shared by the pytest-xdist workers of this run (a
    worker's basetemp is ``<the run's basetemp>/<worker id>``); None without xdist."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return None
    return factory.getbasetemp().parent / SHARED_BUILDS


#: The shared builds' folder in the run's basetemp (removed by the xdist controller).
SHARED_BUILDS = "fmu-builds"


@pytest.fixture(scope="session")
def _fmu_builds(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, FmuBuilds]]:
    """One FmuBuilds per flavour for the whole session, created on first use.

    Kept beside the parametrised ``fmus`` so that a flavour's builds survive when pytest
    (random order) tears ``fmus`` down and sets it up again, and so that ``native_fmus``
    shares the native builds.
    """
    builds: dict[str, FmuBuilds] = {}
    yield builds
    # pythonfmu instances keep the unzip dirs' modules imported; removing them is safe
    # only because every instance is freed by the fixtures below. Shared builds are the
    # xdist controller's to remove (pytest_sessionfinish), once every worker is done.
    shared = _shared_builds(tmp_path_factory) is not None
    for b in builds.values():
        shutil.rmtree(b.local, ignore_errors=True)
        if not shared:
            shutil.rmtree(b.root, ignore_errors=True)


def _builds_of(store: dict[str, FmuBuilds], factory: pytest.TempPathFactory,
               flavour: str) -> FmuBuilds:
    if flavour not in store:
        local = factory.mktemp(f"fmus_{flavour}")
        shared = _shared_builds(factory)
        store[flavour] = FmuBuilds(local if shared is None else shared / flavour, flavour,
                                   local)
    return store[flavour]


def pytest_sessionfinish(session: pytest.Session) -> None:
    """The xdist controller removes the builds its workers shared."""
    factory = getattr(session.config, "_tmp_path_factory", None)
    if os.environ.get("PYTEST_XDIST_WORKER") or factory is None:
        return
    shutil.rmtree(factory.getbasetemp() / SHARED_BUILDS, ignore_errors=True)


@pytest.fixture(scope="session", params=FLAVOURS)
def fmus(request: pytest.FixtureRequest, _fmu_builds: dict[str, FmuBuilds],
         tmp_path_factory: pytest.TempPathFactory) -> FmuBuilds:
    return _builds_of(_fmu_builds, tmp_path_factory, request.param)


@pytest.fixture(scope="session")
def native_fmus(_fmu_builds: dict[str, FmuBuilds],
                tmp_path_factory: pytest.TempPathFactory) -> FmuBuilds:
    """The native FMUs of this session, for tests that need one flavour only (the
    reproduction, whose stored references hold for the compiled models)."""
    return _builds_of(_fmu_builds, tmp_path_factory, "native")


@pytest.fixture(scope="session")
def python_fmus(_fmu_builds: dict[str, FmuBuilds],
                tmp_path_factory: pytest.TempPathFactory) -> FmuBuilds:
    """The pythonfmu twins of this session, for tests of that flavour alone."""
    return _builds_of(_fmu_builds, tmp_path_factory, "python")


@dataclass
class Instance:
    """One fmpy FMU2Slave with its model description, value references and log messages."""

    fmu: FMU2Slave
    md: ModelDescription
    vr: dict[str, int]
    messages: list[tuple[str, str]] = field(default_factory=list)  # (status, message)
    _callbacks: Any = None  # keep ctypes callbacks alive as long as the instance

    def set(self, values: dict[str, Any]) -> None:
        """Set values by name, grouped by type (value references looked up, never literal)."""
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        types = {v.name: v.type for v in self.md.modelVariables}
        for name, value in values.items():
            refs, vals = by_type.setdefault(types[name], ([], []))
            refs.append(self.vr[name])
            vals.append(value)
        for typ, (refs, vals) in by_type.items():
            if typ == "Real":
                self.fmu.setReal(refs, [float(v) for v in vals])
            elif typ == "Boolean":
                self.fmu.setBoolean(refs, [bool(v) for v in vals])
            elif typ in ("Integer", "Enumeration"):
                self.fmu.setInteger(refs, [int(v) for v in vals])
            else:
                self.fmu.setString(refs, [str(v) for v in vals])

    def get(self, names: list[str] | tuple[str, ...]) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def log_text(self) -> str:
        return "\n".join(f"[{s}] {m}" for s, m in self.messages)


# fmpy's native logger proxy (it formats the printf-style varargs ctypes cannot pass) keeps
# ONE target per process: every addLoggerProxy call, ours, ftcosim's or fmpy's, redirects
# the messages of every FMU in the process to the last target registered. A per-instance
# ctypes callback would therefore (a) collect other instances' messages and (b) dangle once
# its instance is garbage-collected, and the next message of any FMU in the process then
# jumps into freed memory (measured: SIGILL / SIGSEGV inside logging.so:logMessage in a
# later test of the master). So: one target that lives as long as the process, dispatching
# by instance name, registered again before every instantiation.
_SINKS: dict[str, list[tuple[str, str]]] = {}
_COUNTER = itertools.count(1)


def _dispatch(_env: Any, inst: bytes, status: int, _cat: bytes, message: bytes) -> None:
    name = (inst or b"").decode("utf-8", "replace")
    text = (message or b"").decode("utf-8", "replace")
    label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
    sink = _SINKS.get(name)
    if sink is not None:
        sink.append((label, text))
    else:  # an FMU instantiated by other code while our target was the registered one
        logging.getLogger(f"tests.fmu.{name}").warning("[%s] %s", label, text)


_TARGET = fmi2CallbackLoggerTYPE(_dispatch)
_CALLBACKS = fmi2CallbackFunctions()


def _callbacks() -> fmi2CallbackFunctions:
    from fmpy import calloc, free

    if not _CALLBACKS.allocateMemory:
        _CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        _CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    _CALLBACKS.logger = _TARGET  # the proxy takes its target from here, then replaces it
    addLoggerProxy(byref(_CALLBACKS))
    return _CALLBACKS


def open_instance(fmus: FmuBuilds, name: str, instance_name: str | None = None) -> Instance:
    """Instantiate ``name`` with a logger that records every message (not initialised).

    The FMI instance name is made unique (``<instance_name or name>-<n>``) because log
    messages are dispatched by it.
    """
    unzipdir, md = fmus.unzipped(name)
    unique = f"{instance_name or name}-{next(_COUNTER)}"
    messages: list[tuple[str, str]] = []
    _SINKS[unique] = messages
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=unique)
    fmu.instantiate(callbacks=_callbacks(), loggingOn=True)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return Instance(fmu, md, vr, messages, _CALLBACKS)


@pytest.fixture
def instantiate(fmus: FmuBuilds) -> Iterator[Callable[..., Instance]]:
    """Factory ``instantiate(name, start_values=None, initialize=True, instance_name=None)``.

    Instances are freed at teardown, after a terminate when they were initialised. An
    instance that reported fmi2Fatal is leaked on purpose: FMI 2.0 allows no further call
    after fmi2Fatal, and pythonfmu 0.7.0 already released the slave's Python objects
    (``handle_py_exception`` -> ``cleanPyObject``) without clearing its pointers, so
    fmi2FreeInstance would release them a second time. That double Py_DECREF corrupts the
    interpreter's heap and crashes a later garbage collection (measured: segfaults in
    about 1 run in 4 of this suite before the leak).
    """
    opened: list[tuple[Instance, list[bool]]] = []

    def make(name: str, start_values: dict[str, Any] | None = None, initialize: bool = True,
             instance_name: str | None = None, start_time: float = 0.0) -> Instance:
        inst = open_instance(fmus, name, instance_name)
        flags = [False]
        opened.append((inst, flags))
        inst.fmu.setupExperiment(startTime=start_time)
        if start_values:
            inst.set(start_values)
        if initialize:
            inst.fmu.enterInitializationMode()
            inst.fmu.exitInitializationMode()
            flags[0] = True
        return inst

    yield make
    for inst, (initialised,) in reversed(opened):
        if any(status == "FATAL" for status, _ in inst.messages):
            continue  # see the docstring: leak, never free after fmi2Fatal
        try:
            if initialised:
                inst.fmu.terminate()
        except Exception:  # noqa: S110 - teardown after a test that already failed
            pass
        try:
            inst.fmu.freeInstance()
        except Exception:  # noqa: S110
            pass


@pytest.fixture(scope="session")
def mocks() -> Path:
    """Folder of the small pythonfmu mock FMUs of tests/fixtures (built once per session)."""
    return mock_dir()


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    """Name the random test order (pytest-randomly) even under -q, which hides the header."""
    seed = getattr(config.option, "randomly_seed", None)
    if seed is not None and config.pluginmanager.has_plugin("randomly") \
            and getattr(config.option, "randomly_reorganize", True):
        terminalreporter.write_line(f"test order: pytest-randomly seed {seed} "
                                    f"(the same order again: --randomly-seed={seed})")
