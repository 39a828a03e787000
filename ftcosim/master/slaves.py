"""The slave layer: one FMU instance behind a small interface the algorithms use.

fmpy does the FMI work (``extract``, ``FMU2Slave``, status checks raising
``FMICallException``); this layer adds what a master needs on top: batched Real I/O through
preallocated ctypes arrays (fmpy's ctypes call overhead dominates a Python master), FMU log
messages routed to :mod:`logging` with the last lines kept for error reports, and one
exception type for every failed call. The FMI 2 and FMI 3 slaves (``fmi2.py``,
``fmi3.py``) subclass :class:`Slave`; ``system.open_slave`` picks one.
"""
from __future__ import annotations

import atexit
import ctypes
import logging
import shutil
import tempfile
from abc import ABC, abstractmethod
from collections import deque
from pathlib import Path
from typing import Any

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.model_description import ModelDescription

__all__ = ["FmiCallFailed", "Slave", "STATUS_NAMES"]

STATUS_NAMES = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
_LOG_LEVELS = [logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
               logging.INFO]
LOG_TAIL = 20


class FmiCallFailed(Exception):
    """An FMI function returned Discard, Error or Fatal (or raised inside a Python FMU)."""

    def __init__(self, component: str, function: str, status: int | str, log: list[str]):
        self.component = component
        self.function = function
        self.status = STATUS_NAMES[status] if isinstance(status, int) and 0 <= status < 6 \
            else str(status)
        self.log = log
        super().__init__(f"{component}: {function} returned {self.status}")


class Slave(ABC):
    """One instance of an FMU, as the algorithms see it.

    Real inputs and outputs are exchanged through buffers fixed once by :meth:`bind_io`,
    so a communication step costs one set call and one get call per slave.
    """

    def __init__(self, name: str, path: Path, md: ModelDescription):
        self.name = name
        self.path = path
        self.md = md
        self.log_tail: deque[str] = deque(maxlen=LOG_TAIL)
        self.logger = logging.getLogger(f"ftcosim.fmu.{name}")
        self.in_buf: Any = None
        self.out_buf: Any = None
        self.fatal = False
        """After fmi2Fatal no FMI function may be called, fmi2FreeInstance included."""

    def record_log(self, status: int, category: str, message: str) -> None:
        label = STATUS_NAMES[status] if 0 <= status < 6 else str(status)
        self.log_tail.append(f"[{label}] {message}")
        self.logger.log(_LOG_LEVELS[status] if 0 <= status < 6 else logging.ERROR,
                        "[%s] %s", category, message)

    def failure(self, function: str, status: int | str) -> FmiCallFailed:
        if status == 4:
            self.fatal = True
        return FmiCallFailed(self.name, function, status, list(self.log_tail))

    def _call(self, function: str, *args: Any) -> Any:
        """Call fmpy's wrapper method ``function`` on ``self._fmu``; failures named."""
        try:
            return getattr(self._fmu, function)(*args)
        except FMICallException as exc:
            raise self.failure(exc.function, exc.status) from None

    def _load(self, fmu_class: type) -> None:
        """Extract once per process and load the shared library into ``self._fmu``."""
        self._dir = _unzipped(self.path)
        try:
            self._fmu = fmu_class(guid=self.md.guid, unzipDirectory=self._dir,
                                  modelIdentifier=self.md.coSimulation.modelIdentifier,
                                  instanceName=self.name)
        except Exception as exc:  # fmpy raises bare Exceptions when loading fails
            raise self.failure(f"loading the shared library ({exc})", "failed") from None

    @abstractmethod
    def instantiate(self, start: float, stop: float) -> None: ...

    @abstractmethod
    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None: ...

    @abstractmethod
    def get_typed(self, kind: str, vrs: list[int]) -> list[Any]: ...

    @abstractmethod
    def enter_initialization(self) -> None: ...

    @abstractmethod
    def exit_initialization(self) -> None: ...

    @abstractmethod
    def bind_io(self, in_vrs: list[int], out_vrs: list[int]) -> None: ...

    @abstractmethod
    def set_inputs(self, values: Any = None) -> None: ...

    @abstractmethod
    def get_outputs(self) -> None: ...

    @abstractmethod
    def do_step(self, t: float, h: float) -> None: ...

    @abstractmethod
    def terminate(self) -> None: ...

    @abstractmethod
    def free(self) -> None: ...


_UNZIPPED: dict[tuple[str, int, int], str] = {}


def _cleanup_unzipped() -> None:
    for folder in _UNZIPPED.values():
        shutil.rmtree(folder, ignore_errors=True)


def _unzipped(path: Path) -> str:
    """One extraction per FMU file (and version of it) per process.

    The shared libraries are never unloaded (see ``Fmi2Slave.free``); extracting again for
    every run would load one more copy of each library per run, and copies of a pythonfmu
    library left loaded side by side corrupt the heap at interpreter exit.
    """
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    folder = _UNZIPPED.get(key)
    if folder is None or not Path(folder).is_dir():
        if not _UNZIPPED:
            atexit.register(_cleanup_unzipped)
        folder = tempfile.mkdtemp(prefix=f"ftcosim-{path.stem}-")
        extract(str(path), unzipdir=folder)
        _UNZIPPED[key] = folder
    return folder


_LIVE: dict[str, Slave] = {}
"""Instantiated slaves by instance name, for the log dispatcher."""
_CALLBACKS: Any = None
_TARGET: Any = None


def _dispatch_log(env: Any, instance: bytes, status: int, category: bytes,
                  message: bytes) -> None:
    name = (instance or b"").decode("utf-8", "replace")
    text = (message or b"").decode("utf-8", "replace")
    cat = (category or b"").decode("utf-8", "replace")
    slave = _LIVE.get(name)
    if slave is not None:
        slave.record_log(status, cat, text)
    else:
        logging.getLogger(f"ftcosim.fmu.{name}").log(
            _LOG_LEVELS[status] if 0 <= status < 6 else logging.ERROR, "[%s] %s", cat, text)


def _shared_callbacks() -> Any:
    """One callbacks struct for all FMUs, dispatching log messages by instance name.

    fmpy's native logger proxy (which formats the printf-style varargs ctypes cannot pass
    to Python) keeps a single Python target per process: every ``addLoggerProxy`` call,
    ours or anyone's, redirects the messages of every FMU in the process. So per-FMU
    callbacks would all end up in the last one registered, and a target registered by other
    code and since garbage-collected crashes the next log message. Hence one dispatcher,
    registered again before every instantiation.
    """
    global _CALLBACKS, _TARGET
    from fmpy.logging import addLoggerProxy

    if _CALLBACKS is None:
        from fmpy.fmi2 import (
            calloc,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            free,
        )

        _TARGET = fmi2CallbackLoggerTYPE(_dispatch_log)
        cb = fmi2CallbackFunctions()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _CALLBACKS = cb
    _CALLBACKS.logger = _TARGET  # the proxy reads its target from here, then replaces it
    addLoggerProxy(ctypes.byref(_CALLBACKS))
    return _CALLBACKS
