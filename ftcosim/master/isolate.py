"""Out-of-process components: an FMU in a child process of its own, behind a proxy slave.

:class:`IsolatedSlave` is a :class:`~ftcosim.master.slaves.Slave` whose raw calls
(``set_call``, ``get_call``, ``step_call``, the recorder's readers) are Python callables
returning the FMI status, so the reference methods, the compiled loop and step control
run it unchanged. The child (:mod:`ftcosim.master.fmuhost`) loads the FMU with the same
``Fmi2Slave`` / ``Fmi3Slave`` as in process, so its results are the same bits.

Protocol (Linux first: ``memfd_create``, ``PR_SET_PDEATHSIG``; any POSIX works):

* shared memory (a memfd, 4 MiB of address space, pages used on touch): the clock, the
  statuses, FMI 3's doStep flags, then the input, output and typed-read buffers;
* a request pipe: one byte per hot request, the bits of :data:`fmuhost.SET`, ``STEP``,
  ``GET``, ``READ``; ``CONTROL`` + length + pickle for everything else;
* a reply pipe: ``D`` (done), ``L`` + log record (sent as the FMU logs, so it survives a
  crash that follows), ``R`` + pickled result. The child's death closes it: that is how a
  crash, ``exit``, ``abort`` or OOM kill is seen, without any polling.

One round trip per step and component: the master's set call only marks the inputs (they
are written in place, in shared memory), doStep applies them, steps and reads the outputs
and the recorder's typed values at once; the master's get call and reads then copy what
is there, unless an input was set since (a feedthrough refresh), which makes a round trip
of its own. An input set that failed is reported at the next call under its own name.

Children are kept per FMU file after a clean ``free`` and serve the next run (a campaign
starts each child once per process), in :mod:`ftcosim.master.hostpool`.
"""
from __future__ import annotations

import ctypes
import os
import threading
import time
from pathlib import Path
from typing import Any

from fmpy.model_description import ModelDescription

from ftcosim.master import fmuhost as proto
from ftcosim.master.hostpool import (
    _LIVE,
    _LOCK,
    Host,
    _acquire,
    _Lost,
    _release,
    describe_exit,
    prestart,
)
from ftcosim.master.slaves import STATUS_NAMES, FmiCallFailed, RawCall, Reader, Slave, double_view

__all__ = ["ComponentLost", "IsolatedSlave"]

_OPS = [bytes([i]) for i in range(16)]
_NAMES = {False: ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2Instantiate",
                  "fmi2FreeInstance", ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")),
          True: ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep",
                 "fmi3InstantiateCoSimulation", "fmi3FreeInstance",
                 ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState"))}


class ComponentLost(FmiCallFailed):
    """The component's process ended in a call: crashed, exited, or killed by the master.

    ``kind``: ``"crashed"`` (signal or exit of its own, ``cause`` says which),
    ``"call_timeout"`` or ``"run_timeout"`` (the master killed it, ``cause`` says after how
    long). ``time``: the doStep's communication point, or None for other calls.
    """

    def __init__(self, component: str, fmu: str, function: str, kind: str, cause: str,
                 time: float | None, log: list[str]):
        self.fmu = fmu
        self.kind = kind
        self.cause = cause
        self.time = time
        super().__init__(component, function, cause, log)

    def __str__(self) -> str:
        return self.describe()

    def describe(self, when: str | None = None) -> str:
        where = when if when is not None else \
            (f"t = {self.time:.9g} s" if self.time is not None else "")
        at = f" at {where}" if where else ""
        if self.kind == "crashed":
            return (f"component '{self.component}' ({self.fmu}) crashed in {self.function}"
                    f"{at} ({self.cause})")
        return (f"component '{self.component}' ({self.fmu}) did not return from "
                f"{self.function}{at} within {self.cause}; its process was killed")


GATE = threading.Lock()
#: ``busy_since`` of a wait that ``call_timeout`` does not cover (the child's start).
UNTIMED = float("inf")
"""Held by the watchdog while it writes rows during a long isolated call: the call's
return waits for it, so the recorder is never touched from two threads at once."""


class IsolatedSlave(Slave):
    """An FMI 2 or FMI 3 Co-Simulation FMU in a child process (``process = "separate"``).

    ``call_timeout``: seconds a call may take before the watchdog kills the child
    (:mod:`ftcosim.master.watchdog`); None: no limit.
    """

    def __init__(self, name: str, path: Path, md: ModelDescription,
                 call_timeout: float | None = None):
        super().__init__(name, path, md)
        self.fmi3 = md.fmiVersion.startswith("3.")
        names = _NAMES[self.fmi3]
        self.SET_NAME, self.GET_NAME, self.STEP_NAME = names[:3]
        self.STATE_FUNCTIONS = names[5]
        self.N_VALUES_ARG = self.fmi3
        self.call_timeout = call_timeout
        self.busy: str | None = None
        """The FMI function the child is in (for the watchdog); None between calls."""
        self.busy_since = 0.0
        self.host: Host | None = None
        self._dirty = False
        self._out_fresh = False
        self._rd_fresh = False
        self._failed_as: str | None = None
        self._shm_out: memoryview | None = None
        self._n_readers = 0
        prestart(path)

    # ---- calls -------------------------------------------------------------------------
    def _lost(self, function: str) -> BaseException:
        """The exception for a child that ended during ``function``."""
        host, self.host = self.host, None
        self.busy = None
        self.fatal = True  # nothing more may be called on this instance
        assert host is not None
        killed = host.killed
        code = host.reap()
        host.release_memory()
        with _LOCK:
            _LIVE.discard(host)
        t = self.t_arg.value if function == self.STEP_NAME else None
        if killed is not None and killed[0] == "interrupted":
            from ftcosim.master.interrupts import Interrupted

            stop = Interrupted(int(killed[1]))
            stop.during = (self.name, function, t)
            return stop
        if killed is not None:
            return ComponentLost(self.name, self.path.name, function, killed[0], killed[1], t,
                                 list(self.log_tail))
        return ComponentLost(self.name, self.path.name, function, "crashed", describe_exit(code),
                             t, list(self.log_tail))

    def _control(self, function: str, op: str, *args: Any, timed: bool = True) -> Any:
        """A control request; ``timed = False``: busy (Ctrl-C kills the child) but not
        counted against ``call_timeout``."""
        host = self.host
        if host is None:
            raise self.failure(function, "failed (its process has ended)")
        if self._dirty and op not in ("free",):
            self._flush_inputs(function)
        self._out_fresh = self._rd_fresh = False
        self.busy, self.busy_since = function, time.monotonic() if timed else UNTIMED
        try:
            answer = host.control(op, *args)
        except _Lost:
            raise self._lost(function) from None
        finally:
            self.busy = None
        if answer[0] == "ok":
            return answer[1]
        if answer[0] == "fmi":
            status = answer[2]
            code = STATUS_NAMES.index(status) if status in STATUS_NAMES else status
            raise self.failure(answer[1], code)
        raise self.failure(f"{function} ({answer[1]})", "failed")

    def _hot(self, op: int, function: str) -> int:
        """One hot request; the status of its first failing call (the input set first)."""
        host = self.host
        if host is None:
            return 4
        if self._dirty:
            op |= proto.SET
            self._dirty = False
        self.busy, self.busy_since = function, time.monotonic()
        try:
            os.write(host.req, _OPS[op])
            data = os.read(host.resp, 65536)
            if data != b"D":
                host.wait(b"D", data)
        except (_Lost, OSError):
            raise self._lost(function) from None
        finally:
            if GATE.locked():  # the watchdog is writing rows: wait until it is done
                with GATE:
                    pass
            self.busy = None
        if op & proto.SET:
            st = host.ints[proto.SET_ST]
            if st > 1:
                self._failed_as = self.SET_NAME
                return st
        return 0

    def _flush_inputs(self, function: str) -> None:
        st = self._hot(0, self.SET_NAME)
        if st > 1:
            raise self.failure(self.SET_NAME, st)

    def failure(self, function: str, status: int | str) -> FmiCallFailed:
        if self._failed_as is not None:  # a deferred input set failed: name it
            function, self._failed_as = self._failed_as, None
        return super().failure(function, status)

    # ---- the hot path (raw calls: Python callables returning the status) ----------------
    def _set(self) -> int:
        self._dirty = True
        self._out_fresh = self._rd_fresh = False
        return 0

    def _step(self) -> int:
        clock = self.host.clock if self.host is not None else None
        if clock is not None:
            clock[0] = self.t_arg.value
            clock[1] = self.h_arg.value
        op = proto.STEP | proto.GET | (proto.READ if self._n_readers else 0)
        st = self._hot(op, self.STEP_NAME)
        if st > 1:
            return st
        ints = self.host.ints
        st = ints[proto.STEP_ST]
        self._out_fresh = self._rd_fresh = st <= 1
        return st

    def _get(self) -> int:
        if not self._out_fresh:
            st = self._hot(proto.GET, self.GET_NAME)
            if st > 1:
                return st
            self._out_fresh = True
        self.out_mv[:] = self._shm_out
        return self.host.ints[proto.GET_ST] if self.host is not None else 4

    def _reader(self, index: int) -> Any:
        ints = None

        def read() -> int:
            nonlocal ints
            if not self._rd_fresh:
                st = self._hot(proto.READ, self._reader_names[index])
                if st > 1:
                    return st
                self._rd_fresh = True
            if ints is None:
                ints = self.host.ints
            return ints[proto.READ_ST0 + index]
        return read

    def _step_call(self) -> RawCall:
        return RawCall(self._step, (), self.STEP_NAME)

    def bind_io(self, in_vrs: list[int], out_vrs: list[int], out_buf: Any = None) -> None:
        in_off, out_off = self._control(self.SET_NAME, "bind_io", list(in_vrs), list(out_vrs))
        mm = self.host.mm
        self.in_buf = (ctypes.c_double * len(in_vrs)).from_buffer(mm, in_off)
        shm_out = (ctypes.c_double * len(out_vrs)).from_buffer(mm, out_off)
        self.out_buf = (ctypes.c_double * len(out_vrs))() if out_buf is None else out_buf
        self.in_mv, self.out_mv = double_view(self.in_buf), double_view(self.out_buf)
        self._shm_out = double_view(shm_out)
        self.set_call = RawCall(self._set, (), self.SET_NAME)
        self.get_call = RawCall(self._get, (), self.GET_NAME)
        self.step_call = self._step_call()
        self._n_readers = 0
        self._reader_names: list[str] = []
        if self.fmi3:
            self.step_flags = (ctypes.c_bool.from_buffer(mm, proto.FLAGS_OFF + 1),
                               ctypes.c_bool.from_buffer(mm, proto.FLAGS_OFF + 2))

    def set_inputs(self, values: Any = None) -> None:
        if values is not None:
            self.in_buf[:] = values
        super().set_inputs()

    def check_step_flags(self) -> None:
        if self.step_flags is None or self.host is None:
            return
        if self.step_flags[0].value:
            raise self.failure("fmi3DoStep", "terminateSimulation")
        if self.step_flags[1].value:
            last = ctypes.c_double.from_buffer(self.host.mm, proto.LAST_T_OFF).value
            raise self.failure("fmi3DoStep", f"early return at t = {last!r}")

    def typed_readers(self, kind: str, vrs: list[int]) -> list[Reader]:
        groups = self._control(self.GET_NAME, "readers", kind, list(vrs))
        mm = self.host.mm
        out: list[Reader] = []
        for name, code, off, index, positions in groups:
            ctype = {"d": ctypes.c_double, "i": ctypes.c_int, "?": ctypes.c_bool,
                     "q": ctypes.c_longlong, "l": ctypes.c_long}[code]
            buf = (ctype * len(positions)).from_buffer(mm, off)
            while len(self._reader_names) <= index:
                self._reader_names.append(name)
            self._reader_names[index] = name
            out.append(Reader(self._reader(index), (), name, buf, positions))
        self._n_readers = len(self._reader_names)
        return out

    def read(self, readers: list[Reader]) -> None:
        for fn, _args, name, _buf, _pos in readers:
            status = fn()
            if status > 1:
                raise self.failure(name, status)

    # ---- the rest ----------------------------------------------------------------------
    def instantiate(self, start: float, stop: float) -> None:
        name = _NAMES[self.fmi3][3]
        try:
            self.host = _acquire(self.path)
        except OSError as exc:
            raise self.failure(f"starting its process ({exc})", "failed") from None
        self.host.sink = self.record_log
        self._instantiated = True
        # The child's start (Python, fmpy, numpy: seconds on a loaded machine), the model
        # description and the extraction are not the FMU's call: call_timeout starts after.
        self._control(f"{name} (loading the FMU)", "load", str(self.path), timed=False)
        self._control(name, "instantiate", self.name, str(self.path), start, stop)

    def set_typed(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        if vrs:
            setter = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean",
                      "String": "String"}[kind] if self.fmi3 else kind
            self._control(f"fmi{3 if self.fmi3 else 2}Set{setter}", "call", "set_typed", kind,
                          list(vrs), list(values))

    def get_typed(self, kind: str, vrs: list[int]) -> list[Any]:
        if not vrs:
            return []
        getter = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean",
                  "String": "String"}[kind] if self.fmi3 else kind
        return self._control(f"fmi{3 if self.fmi3 else 2}Get{getter}", "call", "get_typed",
                             kind, list(vrs))

    def enter_initialization(self) -> None:
        self._control(f"fmi{3 if self.fmi3 else 2}EnterInitializationMode", "call",
                      "enter_initialization")

    def exit_initialization(self) -> None:
        self._control(f"fmi{3 if self.fmi3 else 2}ExitInitializationMode", "call",
                      "exit_initialization")

    def terminate(self) -> None:
        self._control(f"fmi{3 if self.fmi3 else 2}Terminate", "call", "terminate")

    def save_state(self, state: ctypes.c_void_p) -> None:
        state.value = self._control(self.STATE_FUNCTIONS[0], "save_state", state.value or 0)

    def restore_state(self, state: ctypes.c_void_p) -> None:
        self._control(self.STATE_FUNCTIONS[1], "restore_state", state.value or 0)

    def free_state(self, state: ctypes.c_void_p) -> None:
        if not self.fatal and self.host is not None and state.value:
            self._control(self.STATE_FUNCTIONS[2], "free_state", state.value)
            state.value = None

    def free(self) -> None:
        host, self.host = self.host, None
        self._instantiated = False
        self.step_flags = None
        if host is None:
            return
        clean = False
        try:
            if not self.fatal:
                self.host = host
                self._dirty = False
                clean = bool(self._control(_NAMES[self.fmi3][4], "free"))
        except (FmiCallFailed, KeyboardInterrupt):
            clean = False
        finally:
            self.host = None
            _release(host, clean)
