"""The slave layer: one FMU instance behind a small interface the algorithms use.

fmpy does the FMI work (``extract``, ``FMU2Slave``, status checks raising
``FMICallException``); this layer adds what a master needs on top:

* the hot path (set Real inputs, doStep, get Real outputs, and the recorder's reads) calls
  the FMU's C functions through ctypes function pointers without ``argtypes``, on
  arguments built once (instance pointer, value-reference arrays, sizes, buffers and the
  time as a ``c_double`` updated in place): each call is ``fn(*args)`` with a prebuilt
  tuple and costs about a third of fmpy's typed call, and nothing is allocated per call
  but the status integer;
* FMU log messages routed to :mod:`logging` with the last lines kept for error reports;
* one exception type for every failed call;
* per process, one extraction per FMU file and one loaded fmpy object (shared library and
  resolved functions) per FMU file and instance, handed to the next run once the previous
  instance is freed (campaign workers run hundreds of runs per process).

The FMI 2 and FMI 3 slaves (``fmi2.py``, ``fmi3.py``) subclass :class:`Slave`;
``system.open_slave`` picks one.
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
from typing import Any, NamedTuple

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.model_description import ModelDescription

from ftcosim.master.process_exit import mark_embedded_python

__all__ = ["FmiCallFailed", "RawCall", "Reader", "Slave", "STATUS_NAMES", "array_arg",
           "double_view", "pointer_arg", "raw_function"]

STATUS_NAMES = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
_LOG_LEVELS = [logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
               logging.INFO]
LOG_TAIL = 20

class RawCall(NamedTuple):
    """One prebuilt call: ``status = fn(*args)``."""

    fn: Any
    args: tuple[Any, ...]
    name: str
    """The FMI function's name (for error messages)."""


class Reader(NamedTuple):
    """One typed get into ``buffer``; its values belong at ``positions`` of the value
    references the reader was made for."""

    fn: Any
    args: tuple[Any, ...]
    name: str
    buffer: Any
    positions: list[int]


class FmiCallFailed(Exception):
    """An FMI function returned Discard, Error or Fatal (or raised inside a Python FMU)."""

    def __init__(self, component: str, function: str, status: int | str, log: list[str]):
        self.component = component
        self.function = function
        self.status = STATUS_NAMES[status] if isinstance(status, int) and 0 <= status < 6 \
            else str(status)
        self.log = log
        super().__init__(f"{component}: {function} returned {self.status}")


_RELEASING = ctypes.CFUNCTYPE(ctypes.c_int)
_HOLDING = ctypes.PYFUNCTYPE(ctypes.c_int)


def raw_function(typed: Any, hold_gil: bool = False) -> Any:
    """The C function behind a ctypes function object, callable without ``argtypes``.

    Arguments must then be ctypes objects of the exact C types (``c_size_t``,
    ``c_double``, :func:`pointer_arg`, :func:`array_arg`): no conversion is looked up per
    call. The status is a C int. ``hold_gil``: call without releasing the GIL (about 300
    instructions saved per call): for the get and set functions, which compute little;
    doStep, where an FMU may run threads of its own that log, releases it.
    """
    fn = (_HOLDING if hold_gil else _RELEASING)(ctypes.cast(typed, ctypes.c_void_p).value)
    fn.argtypes = None
    fn.restype = ctypes.c_int
    return fn


def pointer_arg(addr: int) -> Any:
    """A prebuilt argument passing the pointer value ``addr`` (e.g. an FMU instance).

    ``byref`` of a zero-size view placed at ``addr`` is ctypes' ready-made argument object
    holding exactly that address: unlike a ``c_void_p``, it is not converted per call.
    """
    return ctypes.byref(ctypes.c_char.from_address(addr))


def array_arg(array: Any) -> Any:
    """A prebuilt argument passing a ctypes array's address (no conversion per call)."""
    return ctypes.byref(array)


def double_view(buf: Any) -> memoryview:
    """A memoryview of doubles over a ctypes double array (``sum`` over it is fast)."""
    return memoryview(buf).cast("B").cast("d")


class Slave(ABC):
    """One instance of an FMU, as the algorithms see it.

    Real inputs and outputs are exchanged through buffers fixed once by :meth:`bind_io`,
    so a communication step costs one set call and one get call per slave. The raw calls
    (``set_call``, ``get_call``, ``step_call``: see :data:`RawCall`) are what the stepper's
    compiled loop calls directly; :meth:`set_inputs`, :meth:`get_outputs` and
    :meth:`do_step` are the same calls with the status checked.
    """

    #: FMI function names of the hot path (also in error messages).
    SET_NAME = GET_NAME = STEP_NAME = ""
    #: The get/set functions take the number of values after the buffer (FMI 3: nValues).
    N_VALUES_ARG = False

    def __init__(self, name: str, path: Path, md: ModelDescription):
        self.name = name
        self.path = path
        self.md = md
        self.log_tail: deque[str] = deque(maxlen=LOG_TAIL)
        self.logger = logging.getLogger(f"ftcosim.fmu.{name}")
        self.in_buf: Any = None
        self.out_buf: Any = None
        self.in_mv: memoryview | None = None
        self.out_mv: memoryview | None = None
        self.set_call: RawCall | None = None
        self.get_call: RawCall | None = None
        self.step_call: RawCall | None = None
        self.step_flags: tuple[Any, Any] | None = None
        """FMI 3: (terminateSimulation, earlyReturn) as doStep left them; FMI 2: None."""
        self.t_arg = ctypes.c_double()
        self.h_arg = ctypes.c_double()
        self.fatal = False
        """After fmi2Fatal no FMI function may be called, fmi2FreeInstance included."""
        self._fmu: Any = None
        self._dir: str | None = None
        self._pool_key: tuple[Any, ...] | None = None
        self._instantiated = False
        self._c: Any = None
        """The instance pointer as a prebuilt argument (:func:`pointer_arg`)."""
        self._raw: dict[str, Any] = {}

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

    #: The model description element whose modelIdentifier names the library
    #: (Model Exchange members of :mod:`ftcosim.master.me` load "modelExchange").
    INTERFACE = "coSimulation"

    #: fmpy's (get, set, free) FMU-state functions of this FMI version.
    STATE_FUNCTIONS: tuple[str, str, str] = ("", "", "")

    @property
    def can_roll_back(self) -> bool:
        """The FMU declares canGetAndSetFMUstate (FMI 2) / canGetAndSetFMUState (FMI 3)."""
        cs = getattr(self.md, self.INTERFACE)
        return bool(cs is not None and getattr(cs, "canGetAndSetFMUstate", False))

    def save_state(self, state: ctypes.c_void_p) -> None:
        """Get the FMU's state into ``state`` (a NULL one is allocated, others reused)."""
        self._call(self.STATE_FUNCTIONS[0], self._fmu.component, ctypes.byref(state))

    def restore_state(self, state: ctypes.c_void_p) -> None:
        self._call(self.STATE_FUNCTIONS[1], self._fmu.component, state)

    def free_state(self, state: ctypes.c_void_p) -> None:
        """Free a state got by :meth:`save_state`; nothing after Fatal or once freed."""
        if not self.fatal and self._fmu is not None and state.value:
            self._call(self.STATE_FUNCTIONS[2], self._fmu.component, ctypes.byref(state))

    def _load(self, fmu_class: type) -> None:
        """Extract once per process; reuse an idle loaded fmpy object of this FMU or load one.

        A loaded object (``cdll.LoadLibrary`` plus fmpy's function table) is returned to the
        pool by :meth:`free` once its instance is freed; the next run instantiates on it.
        The library itself is loaded once per process either way (same file, same handle,
        never unloaded), so a reused object runs exactly as a freshly loaded one.
        """
        try:
            self._dir = unzipped_once(self.path)
        except Exception as exc:  # noqa: BLE001 - a bad zip, a full disk: the run fails
            raise self.failure(f"extracting {self.path.name} ({exc})", "failed") from None
        ident = getattr(self.md, self.INTERFACE).modelIdentifier
        key = (self._dir, ident, self.md.guid, fmu_class)
        idle = _POOL.get(key)
        if idle:
            fmu = idle.pop()
            fmu.instanceName = self.name
            fmu.component = None
        else:
            try:
                fmu = fmu_class(guid=self.md.guid, unzipDirectory=self._dir,
                                modelIdentifier=ident,
                                instanceName=self.name)
            except Exception as exc:  # fmpy raises bare Exceptions when loading fails
                raise self.failure(f"loading the shared library ({exc})", "failed") from None
        self._fmu = fmu
        self._pool_key = key

    def _release(self, reusable: bool) -> None:
        """Forget the fmpy object; back to the pool if its instance was freed cleanly."""
        fmu, key = self._fmu, self._pool_key
        self._fmu = None
        self._pool_key = None
        if reusable and fmu is not None and key is not None:
            fmu.component = None
            _POOL.setdefault(key, []).append(fmu)

    def use_clock(self, t_arg: Any, h_arg: Any) -> None:
        """Pass these ``c_double`` objects as time and step to doStep (shared by a run)."""
        self.t_arg, self.h_arg = t_arg, h_arg
        if self.step_call is not None:
            self.step_call = self._step_call()

    @abstractmethod
    def _step_call(self) -> RawCall: ...

    # ---- raw calls ---------------------------------------------------------------------
    def _fn(self, name: str) -> Any:
        """The library's function ``name`` as a :func:`raw_function` (resolved once)."""
        fn = self._raw.get(name)
        if fn is None:
            fn = self._raw[name] = raw_function(getattr(self._fmu.dll, name),
                                                hold_gil="DoStep" not in name)
        return fn

    def _array_call(self, name: str, vrs: Any, buf: Any) -> RawCall:
        """A get or set of the value references ``vrs`` (a ctypes array) into or from
        ``buf``, arguments prebuilt: ``(instance, vr, nvr, values[, nValues])``."""
        n = _size(len(vrs))
        args = (self._c, array_arg(vrs), n, array_arg(buf)) + ((n,) if self.N_VALUES_ARG else ())
        return RawCall(self._fn(name), args, name)

    def _reader(self, name: str, ctype: Any, vrs: list[int], positions: list[int]) -> Reader:
        buf = (ctype * len(positions))()
        refs = (ctypes.c_uint32 * len(positions))(*(vrs[p] for p in positions))
        fn, args, _ = self._array_call(name, refs, buf)
        return Reader(fn, args, name, buf, positions)

    def bind_io(self, in_vrs: list[int], out_vrs: list[int], out_buf: Any = None) -> None:
        """Fix the Real inputs and outputs of the hot path; ``out_buf`` (a ctypes double
        array of ``len(out_vrs)``) lets the caller place the outputs (e.g. in one block).

        The hot path calls the library's functions without fmpy's per-call Python wrapper
        and without ctypes argument conversion (:func:`raw_function`); the status is
        checked by the caller (above Warning fails, as fmpy checks).
        """
        # fmi2ValueReference and fmi3ValueReference are 32-bit unsigned, fmi2Real and
        # fmi3Float64 doubles
        self._in_vr = (ctypes.c_uint32 * len(in_vrs))(*in_vrs)
        self._out_vr = (ctypes.c_uint32 * len(out_vrs))(*out_vrs)
        self.in_buf = (ctypes.c_double * len(in_vrs))()
        self.out_buf = (ctypes.c_double * len(out_vrs))() if out_buf is None else out_buf
        self.in_mv, self.out_mv = double_view(self.in_buf), double_view(self.out_buf)
        self.set_call = self._array_call(self.SET_NAME, self._in_vr, self.in_buf)
        self.get_call = self._array_call(self.GET_NAME, self._out_vr, self.out_buf)
        self.step_call = self._step_call()

    # ---- the hot path, status checked --------------------------------------------------
    def set_inputs(self, values: Any = None) -> None:
        fn, args, name = self.set_call
        if values is not None:
            args = (*args[:3], values, *args[4:])
        status = fn(*args)
        if status > 1:
            raise self.failure(name, status)

    def get_outputs(self) -> None:
        fn, args, name = self.get_call
        status = fn(*args)
        if status > 1:
            raise self.failure(name, status)

    def do_step(self, t: float, h: float) -> None:
        self.t_arg.value = t
        self.h_arg.value = h
        fn, args, name = self.step_call
        status = fn(*args)
        if status > 1:
            raise self.failure(name, status)
        if self.step_flags is not None:
            self.check_step_flags()

    def check_step_flags(self) -> None:  # noqa: B027 - FMI 2 has no flags to check
        """FMI 3 doStep flags (terminateSimulation, earlyReturn); nothing for FMI 2."""

    def read(self, readers: list[Reader]) -> None:
        """Run typed readers (:meth:`typed_readers`) into their buffers."""
        for r in readers:
            status = r.fn(*r.args)
            if status > 1:
                raise self.failure(r.name, status)

    @abstractmethod
    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        """Readers of ``vrs`` of master type ``kind`` (Real, Integer, Boolean) into buffers."""

    # ---- the rest ----------------------------------------------------------------------
    @abstractmethod
    def instantiate(self, start: float, stop: float) -> None: ...

    @abstractmethod
    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None: ...

    def get_typed(self, kind: str, vrs: list[int]) -> list[Any]:
        """Values of ``vrs`` (master type ``kind``) as a list, in the order of ``vrs``."""
        if not vrs:
            return []
        if kind == "String":
            return self._call("getString", vrs)
        out: list[Any] = [None] * len(vrs)
        readers = self.typed_readers(kind, vrs)
        self.read(readers)
        for r in readers:
            for p, value in zip(r.positions, r.buffer):
                out[p] = value
        return out

    @abstractmethod
    def enter_initialization(self) -> None: ...

    @abstractmethod
    def exit_initialization(self) -> None: ...

    @abstractmethod
    def terminate(self) -> None: ...

    @abstractmethod
    def free(self) -> None: ...


def _size(n: int) -> ctypes.c_size_t:
    return ctypes.c_size_t(n)


_UNZIPPED: dict[tuple[str, int, int], str] = {}
_POOL: dict[tuple[Any, ...], list[Any]] = {}
"""Idle loaded fmpy objects (library loaded, functions resolved) per FMU and class."""


def _cleanup_unzipped() -> None:
    for folder in _UNZIPPED.values():
        shutil.rmtree(folder, ignore_errors=True)


def unzipped_once(path: Path) -> str:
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
        try:
            extract(str(path), unzipdir=folder)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        _UNZIPPED[key] = folder
    if (Path(folder) / "resources" / "slavemodule.txt").is_file():  # pythonfmu's marker
        mark_embedded_python(str(path))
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
