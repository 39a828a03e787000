"""Ending a process that has loaded a pythonfmu library, without its crash at exit.

pythonfmu 0.7.0 (and pythonfmu3 0.3.4, whose binaries have the same static and destructor by
their symbols) keep their interpreter guard in
a static ``std::shared_ptr``. ``exit()`` destroys it through the C++ runtime's exit
handlers and then runs the library's ELF destructor, which releases it a second time: a
use-after-free in every process that instantiated such an FMU (valgrind memcheck: one
``Invalid read ... finalizePythonInterpreter`` per library loaded), which aborts the process
with ``corrupted double-linked list`` whenever the freed block has been reused; measured 1
abort in the first 50-run pass of tests/test_exit_after_errors.py. The master cannot reach
the library's static state, so such a process ends here instead: Python's exit handlers run
and the standard streams are flushed, then ``os._exit`` skips the C-level exit handlers.
Processes that loaded no such library exit normally.
"""
from __future__ import annotations

import atexit
import os
import sys

__all__ = ["embedded_python_loaded", "exit_code", "mark_embedded_python", "end_worker"]

_loaded: list[str] = []


def mark_embedded_python(fmu: str) -> None:
    """Note that a pythonfmu / pythonfmu3 FMU's library is (about to be) loaded."""
    if fmu not in _loaded:
        _loaded.append(fmu)


def embedded_python_loaded() -> bool:
    return bool(_loaded)


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):  # closed or a broken pipe: nothing more to say
            pass


def exit_code(code: int) -> int:
    """``code`` to return from a main function; or, with a pythonfmu library loaded, the
    end of the process with that code (atexit handlers run, streams flushed)."""
    if not _loaded:
        return code
    atexit._run_exitfuncs()
    _flush()
    os._exit(code)


def _end_worker_at_exit() -> None:
    if _loaded:
        _flush()
        os._exit(0)


def end_worker() -> None:
    """In a pool worker's initializer: end it like :func:`exit_code` at interpreter exit.

    atexit runs last-in first-out: handlers registered after the worker started (the FMU
    extraction clean-up among them) run before this one. A worker shutting down normally
    ends with 0.
    """
    atexit.register(_end_worker_at_exit)
