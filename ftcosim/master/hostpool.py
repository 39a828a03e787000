"""The parent's end of the isolated components' children: one :class:`Host` each, and their pool.

A :class:`Host` is one child process (:mod:`ftcosim.master.fmuhost`) with its pipes and
shared memory; the protocol is described in :mod:`ftcosim.master.isolate`. Children are
kept per FMU file after a clean ``free`` and serve the next run; :func:`shutdown_hosts`
ends the idle ones.
"""
from __future__ import annotations

import atexit
import mmap
import os
import pickle
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from ftcosim.master import fmuhost as proto

__all__ = ["Host", "describe_exit", "live_hosts", "prestart", "shutdown_hosts"]

SHM_BYTES = 4 << 20


class _Lost(Exception):
    """The reply pipe closed: the child has ended."""


def describe_exit(code: int | None) -> str:
    """A child's exit status as the one-line cause (``SIGSEGV``, ``exit 3``)."""
    if code is None:
        return "ended"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        if -code == signal.SIGKILL:
            return f"{name}: killed from outside, e.g. by the out-of-memory killer"
        return name
    return f"exit {code}"


def _env() -> dict[str, str]:
    """The child finds this very ftcosim package, whatever the parent's sys.path was."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


class Host:
    """The parent's end of one child: process, pipes, shared memory."""

    def __init__(self, key: tuple[Any, ...]):
        self.key = key
        self.sink: Any = None
        """``record_log(status, category, message)`` of the slave using this host."""
        self.buf = b""
        mem = os.memfd_create("ftcosim-fmu") if hasattr(os, "memfd_create") else None
        if mem is None:  # not Linux: an unlinked temporary file serves as well
            import tempfile

            mem = os.dup(tempfile.TemporaryFile().fileno())
        fds: list[int] = [mem]
        try:
            os.ftruncate(mem, SHM_BYTES)
            self.mm = mmap.mmap(mem, SHM_BYTES)
            r1, w1 = os.pipe()
            fds += [r1, w1]
            r2, w2 = os.pipe()
            fds += [r2, w2]
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "ftcosim.master.fmuhost", str(r1), str(w2), str(mem),
                 str(SHM_BYTES), str(os.getpid())],
                pass_fds=(r1, w2, mem), stdin=subprocess.DEVNULL, stdout=sys.stderr.fileno()
                if _has_fileno(sys.stderr) else None, env=_env(), process_group=0)
        except BaseException:
            for fd in fds:
                os.close(fd)
            raise
        for fd in (r1, w2, mem):
            os.close(fd)
        self.req, self.resp = w1, r2
        self.ints = memoryview(self.mm)[:proto.HEADER].cast("i")
        self.clock = memoryview(self.mm)[:16].cast("d")
        self.killed: tuple[str, str] | None = None
        """(kind, cause) when the master killed the child (timeouts, interrupts)."""

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.req >= 0 and self.proc.poll() is None

    # ---- the pipes -------------------------------------------------------------------
    def send(self, data: bytes) -> None:
        try:
            view, done = memoryview(data), 0
            while done < len(data):
                done += os.write(self.req, view[done:])
        except (BrokenPipeError, OSError):
            raise _Lost from None

    def wait(self, kind: bytes, data: bytes = b"") -> bytes:
        """Read replies until one of ``kind``; log records go to :attr:`sink` on the way."""
        buf = self.buf + data
        while True:
            while buf:
                tag = buf[:1]
                if tag == b"D":
                    self.buf = buf[1:]
                    if kind == b"D":
                        return b""
                    continue
                if len(buf) < 5:
                    break
                size = int.from_bytes(buf[1:5], "little")
                if len(buf) < 5 + size:
                    break
                payload, buf = buf[5:5 + size], buf[5 + size:]
                if tag == b"L":
                    self._log(payload)
                elif tag == b"R" and kind == b"R":
                    self.buf = buf
                    return payload
            chunk = os.read(self.resp, 65536)
            if not chunk:
                self.buf = b""
                raise _Lost
            buf += chunk

    def _log(self, payload: bytes) -> None:
        status, category, message = payload.decode("utf-8", "replace").split("\0", 2)
        if self.sink is not None:
            self.sink(int(status), category, message)

    def control(self, op: str, *args: Any) -> Any:
        payload = pickle.dumps((op, args))
        self.send(bytes([proto.CONTROL]) + len(payload).to_bytes(4, "little") + payload)
        return pickle.loads(self.wait(b"R"))

    # ---- ending --------------------------------------------------------------------------
    def kill(self, kind: str, cause: str) -> None:
        """End the child now (from any thread); the waiting call sees its pipe close."""
        if self.killed is None:
            self.killed = (kind, cause)
        try:
            self.proc.kill()
        except OSError:
            pass

    def reap(self) -> int | None:
        """Close the pipes and collect the child's exit status (it is ending or dead)."""
        for fd in (self.req, self.resp):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.req = self.resp = -1
        try:
            return self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def close(self) -> None:
        """End an idle child: EOF on its request pipe, then kill if it lingers."""
        if self.req >= 0:
            try:
                os.close(self.req)
            except OSError:
                pass
            self.req = -1
        try:
            self.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.reap()
        self.release_memory()

    def release_memory(self) -> None:
        self.ints.release()
        self.clock.release()
        try:
            self.mm.close()
        except BufferError:  # views of a slave still alive: the mapping goes with them
            pass


def _has_fileno(stream: Any) -> bool:
    try:
        stream.fileno()
        return True
    except (AttributeError, OSError, ValueError):
        return False

_IDLE: dict[tuple[Any, ...], list[Host]] = {}
_LIVE: set[Host] = set()
_LOCK = threading.Lock()


def live_hosts() -> list[Host]:
    """Children started by this process and not yet ended (busy or idle)."""
    with _LOCK:
        return list(_LIVE)


def _key(path: Path) -> tuple[Any, ...]:
    st = path.stat()
    return (str(path.resolve()), st.st_mtime_ns, st.st_size)


def prestart(path: Path) -> None:
    """Start a child for ``path`` now unless one is idle, so that the children of a run
    start side by side (a child takes 0.5 to 2 s to import fmpy and numpy) rather than one
    after the other at instantiation."""
    try:
        key = _key(path)
    except OSError:
        return  # instantiate reports it
    with _LOCK:
        if any(h.alive() for h in _IDLE.get(key, [])):
            return
        if not _LIVE:
            atexit.register(shutdown_hosts)
    try:
        host = Host(key)
    except OSError:
        return
    with _LOCK:
        _LIVE.add(host)
        _IDLE.setdefault(key, []).append(host)


def _acquire(path: Path) -> Host:
    key = _key(path)
    with _LOCK:
        idle = _IDLE.get(key, [])
        while idle:
            host = idle.pop()
            if host.alive():
                return host
            _LIVE.discard(host)
            host.reap()
            host.release_memory()
        if not _LIVE:
            atexit.register(shutdown_hosts)
    host = Host(key)
    with _LOCK:
        _LIVE.add(host)
    return host


def _release(host: Host, reusable: bool) -> None:
    with _LOCK:
        if reusable and host.alive():
            host.sink = None
            _IDLE.setdefault(host.key, []).append(host)
            return
        _LIVE.discard(host)
    if host.alive():
        host.close()
    else:
        host.reap()
        host.release_memory()


def shutdown_hosts() -> None:
    """End every idle child (busy ones belong to a run, which frees them)."""
    with _LOCK:
        hosts = [h for idle in _IDLE.values() for h in idle]
        _IDLE.clear()
        for h in hosts:
            _LIVE.discard(h)
    for h in hosts:
        h.close()
