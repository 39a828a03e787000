"""Ctrl-C and SIGTERM during a run: the master stops at the next step boundary.

An FMI call is never interrupted. While a run is active, SIGINT and SIGTERM only set a
flag: a pythonfmu FMU runs its Python code in this interpreter, and a KeyboardInterrupt
raised inside it comes back as Fatal (and has corrupted the heap at exit), while a native
FMU cannot be interrupted at all. The stepping loops read the flag after every step and
raise :class:`Interrupted` there, so the run ends on a completed communication point.
A call that does not return is the watchdog's (:mod:`ftcosim.master.watchdog`): it sees
the signal on the wakeup pipe and ends the run 2 s later, or at once on a second signal.
"""
from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["Interrupted", "StopFlag", "deferred_signals", "SIGNALS"]

#: The signals a run defers. SIGTERM is what a batch system or ``kill`` sends.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A run stopped on SIGINT or SIGTERM at a step boundary (or before its first step).

    A KeyboardInterrupt, so code that handles Ctrl-C handles it. ``time`` is the last
    communication point reached (None when the run had not started); ``result`` is set by
    the runner to the results written up to there.
    """

    def __init__(self, signum: int, time: float | None = None):
        self.signum = signum
        self.time = time
        self.result: object = None
        self.during: tuple[str, str, float | None] | None = None
        """(component, FMI function, its time) when the run was ended inside a call that
        did not return (the watchdog's 2 s after a signal, or a second signal)."""
        where = "before the first step" if time is None else f"at t = {time:.9g} s"
        super().__init__(f"interrupted {where} ({signal.Signals(signum).name})")


class StopFlag:
    """Set by the deferred signal handler; read by the stepping loop after each step.

    ``due``: set by the watchdog (another thread) when the rows should go to disk; the
    next read of :attr:`signum` (a step boundary) calls ``on_due`` first. ``wakeup``: the
    read end of the signal wakeup pipe while signals are deferred (-1 otherwise): the
    watchdog sees a signal there even while the main thread is stuck in an FMU call.
    """

    __slots__ = ("_signum", "due", "on_due", "wakeup")

    def __init__(self) -> None:
        self._signum = 0
        self.due = False
        self.on_due: Callable[[], None] | None = None
        self.wakeup = -1

    @property
    def signum(self) -> int:
        if self.due:
            self.due = False
            if self.on_due is not None:
                self.on_due()
        return self._signum

    @signum.setter
    def signum(self, value: int) -> None:
        self._signum = value

    def __bool__(self) -> bool:
        return self._signum != 0


@contextmanager
def deferred_signals(flag: StopFlag) -> Iterator[StopFlag]:
    """Within the block SIGINT and SIGTERM set ``flag`` instead of acting.

    Handlers can only be installed from the main thread: elsewhere (a Dask worker thread,
    a thread of the caller's) the block defers nothing, and the signals keep their effect.
    A signal the process ignores stays ignored. The previous handlers are restored on
    leaving.
    """
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def defer(signum: int, _frame: object) -> None:
        # _signum, not signum: this may run between any two bytecodes of the loop, where
        # the flush that reading signum can trigger must not happen
        flag._signum = flag._signum or signum

    previous = {}
    read, write = os.pipe()
    os.set_blocking(read, False)
    os.set_blocking(write, False)
    old_wakeup = -1
    try:
        for sig in SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored (nohup, a background
                previous[sig] = signal.signal(sig, defer)    # job): stays ignored
        old_wakeup = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        flag.wakeup = read
        yield flag
    finally:
        flag.wakeup = -1
        signal.set_wakeup_fd(old_wakeup)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        os.close(read)
        os.close(write)
