"""The watchdog of a run: call and run timeouts, Ctrl-C that always works, timed flushes.

A thread per run (started by the runner) wakes every :data:`TICK` seconds, or at once
when SIGINT/SIGTERM arrives (the signal wakeup pipe of :mod:`interrupts` is written by
Python's C-level handler even while the main thread is stuck in an FMU call). It:

* asks the main thread to put the rows on disk every :data:`FLUSH_INTERVAL` seconds
  (``StopFlag.due``: done at the next step boundary, never from this thread);
* ends a call that has not returned after ``call_timeout``, the run after
  ``run_timeout``, and the run 2 s (:data:`GRACE`) after a signal, or at once after a
  second one, if a call is still running then:

  - an out-of-process component (:mod:`isolate`) is killed; the main thread sees its pipe
    close and ends the run as usual (files on the last completed step, other FMUs freed);
  - a call in this process cannot be stopped: from this thread the files are closed on
    the last completed step, the JSON is finalised, one line is printed and the process
    exits (130 interrupted, 1 timeout). Only for runs in the main thread; the other FMUs
    are not freed (the process ends).

Which call is running: isolated slaves say it (``busy``). In process it is read off the
main thread's Python frames (the instruction it is in and the ctypes function it calls),
and a call counts as the same call while that instruction and the recorder's progress
stay the same from one tick to the next. Limits (docs/scenarios.md): a call that holds the
GIL (the hot path's get and set functions do, doStep does not) cannot be watched at all in
process; many retries of one step at one place without a recorded point look like one
call. Isolate the component (``process = "separate"``) to have every case covered.

:func:`crash_handler` is the in-process counterpart for a crash: a C-level handler of
SIGSEGV, SIGBUS, SIGILL, SIGFPE and SIGABRT (through ctypes) that writes the rows, the
JSON and the line, then lets the signal end the process as it would have.
"""
from __future__ import annotations

import bisect
import ctypes
import dis
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from ftcosim.master.interrupts import SIGNALS, StopFlag
from ftcosim.master.slaves import Slave

__all__ = ["Call", "FLUSH_INTERVAL", "GRACE", "TICK", "Watchdog", "crash_handler",
           "current_call", "start_guard"]

TICK = 0.05
#: Rows reach the disk at most this long after they were computed (timed flush).
FLUSH_INTERVAL = 0.5
#: After the first SIGINT/SIGTERM, a call still running this long is ended anyway.
GRACE = 2.0

#: An emergency end: ``finish(status, error) -> "; results up to t = ... s in ..."``.
Finisher = Callable[[str, str], str]


class Call:
    """The FMU call the main thread is in: slave, FMI function, since when."""

    __slots__ = ("slave", "function", "since", "isolated", "t")

    def __init__(self, slave: Slave, function: str, since: float, isolated: bool,
                 t: float | None):
        self.slave, self.function, self.since = slave, function, since
        self.isolated, self.t = isolated, t

    def where(self) -> str:
        at = f" at t = {self.t:.9g} s" if self.t is not None else ""
        return f"component '{self.slave.name}' ({self.slave.path.name}) in {self.function}{at}"


# ---- which call is the main thread in ---------------------------------------------------
_LOADS = {"LOAD_FAST", "LOAD_GLOBAL", "LOAD_DEREF", "LOAD_NAME", "LOAD_CLOSURE"}
_CODE: dict[Any, tuple[list[int], list[dis.Instruction]]] = {}


def _instructions(code: Any) -> tuple[list[int], list[dis.Instruction]]:
    found = _CODE.get(code)
    if found is None:
        instrs = list(dis.get_instructions(code))
        found = _CODE[code] = ([i.offset for i in instrs], instrs)
    return found


def _value(frame: Any, ins: dis.Instruction) -> Any:
    name = ins.argval
    if ins.opname == "LOAD_GLOBAL":
        return frame.f_globals.get(name)
    return frame.f_locals.get(name)


def _callee(frame: Any, registry: dict[int, tuple[Slave, str]]) -> tuple[Slave, str] | None:
    """The registered raw function the frame's current instruction calls, if any."""
    offsets, instrs = _instructions(frame.f_code)
    i = bisect.bisect_right(offsets, frame.f_lasti) - 1
    for j in range(i, max(-1, i - 12), -1):
        ins = instrs[j]
        value: Any = None
        if ins.opname in _LOADS:
            value = _value(frame, ins)
        elif ins.opname in ("LOAD_ATTR", "LOAD_METHOD") and j > 0 and \
                instrs[j - 1].opname in _LOADS:
            value = getattr(_value(frame, instrs[j - 1]), str(ins.argval), None)
        hit = registry.get(id(value)) if value is not None else None
        if hit is not None:
            return hit
    return None


def _registry(slaves: list[Slave]) -> dict[int, tuple[Slave, str]]:
    out: dict[int, tuple[Slave, str]] = {}
    for s in slaves:
        for name, fn in getattr(s, "_raw", {}).items():
            out[id(fn)] = (s, name)
        for raw in (s.set_call, s.get_call, s.step_call):
            if raw is not None:
                out.setdefault(id(raw[0]), (s, raw[2]))
    return out


def _method_call(frame: Any) -> tuple[Slave, str] | None:
    """A slave method's frame: the FMI function it stands for (fmpy's wrapped calls)."""
    self = frame.f_locals.get("self")
    if not isinstance(self, Slave):
        return None
    fmi = "fmi3" if getattr(self.md, "fmiVersion", "2").startswith("3") else "fmi2"
    name = frame.f_code.co_name
    if name == "_call":
        function = str(frame.f_locals.get("function", "a call"))
        return self, fmi + function[:1].upper() + function[1:]
    names = {"instantiate": f"{fmi}Instantiate", "free": f"{fmi}FreeInstance",
             "do_step": self.STEP_NAME, "set_inputs": self.SET_NAME,
             "get_outputs": self.GET_NAME}
    return (self, names[name]) if name in names else None


def current_call(frame: Any, slaves: list[Slave]) -> tuple[Slave, str, Any] | None:
    """(slave, FMI function, the frame making the call) the frame stack is in, if any."""
    registry: dict[int, tuple[Slave, str]] | None = None
    fallback = None
    while frame is not None:
        if registry is None:
            registry = _registry(slaves)
        hit = _callee(frame, registry)
        if hit is not None:
            return hit[0], hit[1], frame
        if fallback is None:
            found = _method_call(frame)
            if found is not None:
                fallback = (found[0], found[1], frame)
        frame = frame.f_back
    return fallback


# ---- the thread ---------------------------------------------------------------------------
class Watchdog:
    """One run's watchdog; :meth:`stop` before the run's files are finalised."""

    def __init__(self, slaves: list[Slave], recorder: Any, flag: StopFlag, *,
                 call_timeout: float | None, call_timeouts: dict[str, float | None],
                 run_timeout: float | None, finish: Finisher | None,
                 flush: bool = True, point_time: Callable[[], float] | None = None):
        self.slaves = slaves
        self.recorder = recorder
        self.flag = flag
        self.timeouts = {name: t if t is not None else call_timeout
                         for name, t in call_timeouts.items()}
        self.run_timeout = run_timeout
        self.finish = finish
        self.flush = flush
        self.point_time = point_time or (lambda: float("nan"))
        self.main = threading.current_thread() is threading.main_thread()
        self.main_ident = threading.main_thread().ident
        self.lock = threading.Lock()
        self.active = True
        self.timed_out: str | None = None
        """Set when run_timeout passed between calls: the runner ends the run as failed."""
        self._done = threading.Event()
        self._signals: list[int] = []
        self._first_signal = 0.0
        self._site: tuple[Any, int, Any] | None = None
        self._site_since = 0.0
        self._killed: set[int] = set()
        self.stack: Any = None
        """Other guards of the run (the crash handler), closed by :meth:`stop`."""
        self._thread = threading.Thread(target=self._run, name="ftcosim-watchdog", daemon=True)
        #: (read, write) of a pipe that wakes the thread's select at stop: without it every
        #: run's end waited out the tick in progress (measured 44 ms of a 1.3 s run).
        self._wake: tuple[int, int] | None = None

    def start(self) -> None:
        self._start = time.monotonic()
        if self.flag.wakeup >= 0:
            self._wake = os.pipe()
        self._thread.start()

    def stop(self) -> None:
        with self.lock:
            self.active = False
        self._done.set()
        if self._wake is not None:
            try:
                os.write(self._wake[1], b"x")
            except OSError:
                pass
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)
        if self._wake is not None and not self._thread.is_alive():
            for fd in self._wake:
                os.close(fd)
            self._wake = None
        if self.stack is not None:
            self.stack.close()
            self.stack = None

    # ---- one tick ------------------------------------------------------------------------
    def _wait(self) -> bool:
        """Sleep a tick (or until a signal); False once stopped."""
        fd = self.flag.wakeup
        if fd >= 0:
            wake = self._wake
            try:
                ready, _, _ = select.select([fd] if wake is None else [fd, wake[0]], [], [],
                                            TICK)
            except (OSError, ValueError):
                ready = []
            if fd in ready:
                try:
                    data = os.read(fd, 64)
                except OSError:
                    data = b""
                sigs = [b for b in data if b in SIGNALS]
                if sigs and not self._signals:
                    self._first_signal = time.monotonic()
                self._signals += sigs
                if sigs and not self.flag:
                    self.flag.signum = sigs[0]
        else:
            self._done.wait(TICK)
        return not self._done.is_set()

    def _progress(self) -> Any:
        rec = self.recorder
        return (rec.n, rec.pending, getattr(rec, "_i", 0))

    def call(self, now: float) -> Call | None:
        """The call running now, with its start (in process: first seen unchanged)."""
        for s in self.slaves:
            busy = getattr(s, "busy", None)
            if busy is not None:
                t = s.t_arg.value if busy == s.STEP_NAME else self.point_time()
                return Call(s, busy, s.busy_since, True, t)
        frame = sys._current_frames().get(self.main_ident) if self.main else None
        try:
            found = current_call(frame, self.slaves) if frame is not None else None
        except Exception:  # noqa: BLE001 - see below
            # The main thread runs on while its frames are read (f_locals of a running
            # frame, a slave being freed): a failed read names no call this tick; the
            # next tick reads again, 50 ms later.
            import logging

            logging.getLogger("ftcosim").debug("watchdog: frames unreadable", exc_info=True)
            found = None
        del frame
        if found is None:
            self._site = None
            return None
        slave, function, site = found
        key = (site, site.f_lasti, self._progress())
        if self._site is None or self._site[0] is not key[0] or self._site[1:] != key[1:]:
            self._site, self._site_since = key, now
            return None  # seen once: it may be one call among many
        t = slave.t_arg.value if function == slave.STEP_NAME else self.point_time()
        return Call(slave, function, self._site_since, False, t)

    def _run(self) -> None:
        last_flush = time.monotonic()
        while self._wait():
            now = time.monotonic()
            if self.flush and now - last_flush >= FLUSH_INTERVAL:
                self.flag.due = True
                last_flush = now
                self._flush_during_call()
            try:
                self._check(now)
            except Exception:  # noqa: BLE001 - a watchdog bug must not end the run
                import logging

                logging.getLogger("ftcosim").exception("watchdog")

    def _flush_during_call(self) -> None:
        """Rows to disk now if the main thread waits on an isolated child (it cannot touch
        the recorder before passing the gate); in process, at the next step boundary."""
        if self.flag.on_due is None or not any(getattr(s, "busy", None) for s in self.slaves):
            return
        from ftcosim.master.isolate import GATE

        with GATE:
            if any(getattr(s, "busy", None) for s in self.slaves) and self.flag.due:
                self.flag.due = False
                self.flag.on_due()

    def _check(self, now: float) -> None:
        call = self.call(now)
        reason: tuple[str, str] | None = None
        if len(self._signals) >= 2 or (self._signals and now - self._first_signal >= GRACE):
            reason = ("interrupted", str(self._signals[0]))
        elif self.run_timeout is not None and now - self._start >= self.run_timeout:
            reason = ("run_timeout", f"run_timeout = {self.run_timeout:g} s")
        elif call is not None:
            limit = self.timeouts.get(call.slave.name)
            if limit is not None and now - call.since >= limit:
                reason = ("call_timeout", f"call_timeout = {limit:g} s")
        if reason is None:
            return
        if call is None:
            if reason[0] == "run_timeout" and not self.timed_out:
                self.timed_out = reason[1]  # between calls: the step boundary ends it
                if not self.flag:
                    self.flag.signum = signal.SIGALRM
            return
        if call.isolated:
            host = getattr(call.slave, "host", None)
            if host is not None and id(host) not in self._killed:
                self._killed.add(id(host))
                host.kill(*reason)
            return
        if self.main and self.finish is not None:
            self._end_in_process(call, reason)

    def _end_in_process(self, call: Call, reason: tuple[str, str]) -> None:
        with self.lock:
            if not self.active:
                return
            self.active = False
            for s in self.slaves:  # their processes would follow us anyway (PDEATHSIG)
                host = getattr(s, "host", None)
                if host is not None:
                    host.kill("interrupted", reason[1])
            kind, cause = reason
            at = f" at t = {call.t:.9g} s" if call.t is not None else ""
            who = f"component '{call.slave.name}' ({call.slave.path.name})"
            if kind == "interrupted":
                line = f"interrupted while component '{call.slave.name}' was in {call.function}{at}"
                status, code = "interrupted", 130
            else:
                line = (f"{who} did not return from {call.function}{at} within {cause}; a "
                        "call in the master's process cannot be stopped, so the master ends")
                status, code = "failed", 1
            tail = ""
            try:
                assert self.finish is not None
                tail = self.finish(status, line)
            finally:
                _say(f"ftcosim: {'error: ' if code == 1 else ''}{line}{tail}")
                os._exit(code)


def _say(line: str) -> None:
    data = (line + "\n").encode("utf-8", "replace")
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    try:
        os.write(2, data)
    except OSError:
        pass


# ---- crashes in process ---------------------------------------------------------------------
_FATAL = tuple(getattr(signal, n) for n in ("SIGSEGV", "SIGBUS", "SIGILL", "SIGFPE", "SIGABRT")
               if hasattr(signal, n))
_HANDLER_TYPE = ctypes.CFUNCTYPE(None, ctypes.c_int)


@contextmanager
def crash_handler(slaves: list[Slave], finish: Finisher,
                  point_time: Callable[[], float]) -> Iterator[None]:
    """Within the block a crash of an FMU in this process still writes the results.

    On SIGSEGV, SIGBUS, SIGILL, SIGFPE or SIGABRT the handler (a ctypes callback, run on
    the crashing thread) names the call from the Python frames, closes the files on the
    last completed step, finalises the JSON as ``failed``, prints one line, restores the
    default action and returns: the faulting instruction runs again (``abort`` raises
    again) and the process ends by the signal, as it would have.

    Not async-signal-safe, knowingly: it runs Python (takes the GIL, allocates, formats
    text, calls write(2)). That works when the FMU crashed in its own code with the
    interpreter's heap intact (a NULL pointer, abort, a failed assert); it can deadlock or
    crash again when the fault is in malloc's or Python's own state (heap corruption), and
    does nothing for a stack overflow (no alternate stack). A second fault inside the
    handler gets the default action at once. Only in the main thread; nothing elsewhere.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        libc = ctypes.CDLL(None)
        install = libc.signal
    except (OSError, AttributeError):
        yield
        return
    install.restype = ctypes.c_void_p
    install.argtypes = [ctypes.c_int, ctypes.c_void_p]
    previous: dict[int, int | None] = {}
    fired = [False]

    def on_fatal(signum: int) -> None:
        for sig in _FATAL:  # a fault from here on ends the process at once
            install(sig, None)
        if fired[0]:
            return
        fired[0] = True
        try:
            frame = sys._getframe(1)
            found = current_call(frame, slaves)
            del frame
            name = signal.Signals(signum).name
            if found is not None:
                slave, function, _site = found
                t = slave.t_arg.value if function == slave.STEP_NAME else point_time()
                line = (f"component '{slave.name}' ({slave.path.name}) crashed in {function}"
                        f" at t = {t:.9g} s ({name})")
            else:
                line = f"the master's process crashed ({name})"
            tail = finish("failed", line)
            _say(f"ftcosim: error: {line}{tail}")
        except BaseException:  # noqa: BLE001, S110 - the signal must still end the process
            pass

    handler = _HANDLER_TYPE(on_fatal)
    address = ctypes.cast(handler, ctypes.c_void_p).value
    for sig in _FATAL:
        previous[sig] = install(sig, address)
    try:
        yield
    finally:
        for sig, old in previous.items():
            install(sig, old)
        del handler


def start_guard(system: Any, recorder: Any, flag: StopFlag, finish: Finisher | None,
                flush: bool) -> Watchdog:
    """The watchdog of one run (started), with the crash handler when an FMU is in
    process; :meth:`Watchdog.stop` ends both."""
    from contextlib import ExitStack

    exp = system.wiring.scenario.experiment
    comps = system.wiring.scenario.components
    slaves = [n.slave for n in system.nodes]
    per = {n.name: getattr(comps.get(n.name), "call_timeout", None) for n in system.nodes}
    dog = Watchdog(slaves, recorder, flag, call_timeout=getattr(exp, "call_timeout", None),
                   call_timeouts=per, run_timeout=getattr(exp, "run_timeout", None),
                   finish=finish, flush=flush, point_time=recorder.last_point_time)
    stack = ExitStack()
    if finish is not None and any(not hasattr(s, "host") for s in slaves):
        stack.enter_context(crash_handler(slaves, finish, recorder.last_point_time))
    dog.stack = stack
    dog.start()
    return dog
