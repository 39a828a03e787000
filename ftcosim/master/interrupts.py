"""Ctrl-C and SIGTERM during a run: the master stops at the next step boundary.

An FMI call is never interrupted. While a run is active, SIGINT and SIGTERM only set a
flag: a pythonfmu FMU runs its Python code in this interpreter, and a KeyboardInterrupt
raised inside it comes back as Fatal (and has corrupted the heap at exit), while a native
FMU cannot be interrupted at all. The stepping loops read the flag after every step and
raise :class:`Interrupted` there, so the run ends on a completed communication point.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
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
        where = "before the first step" if time is None else f"at t = {time:.9g} s"
        super().__init__(f"interrupted {where} ({signal.Signals(signum).name})")


class StopFlag:
    """Set by the deferred signal handler; read by the stepping loop after each step."""

    __slots__ = ("signum",)

    def __init__(self) -> None:
        self.signum = 0

    def __bool__(self) -> bool:
        return self.signum != 0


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
        flag.signum = flag.signum or signum

    previous = {}
    try:
        for sig in SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored (nohup, a background
                previous[sig] = signal.signal(sig, defer)    # job): stays ignored
        yield flag
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
