"""The child side of an out-of-process component: ``python -m ftcosim.master.fmuhost``.

It loads the FMU with the master's own :class:`~ftcosim.master.fmi2.Fmi2Slave` /
:class:`~ftcosim.master.fmi3.Fmi3Slave` and serves the calls of
:class:`ftcosim.master.isolate.IsolatedSlave` (the protocol is described there). Values of
the hot path live in the shared memory the parent created (a memfd passed as a
descriptor); the child's own raw calls read and write them in place, so a step costs the
same C calls as in process plus one request byte in and one reply byte out.

A crash of the FMU ends this process only; the parent sees the reply pipe close and reads
the cause from the exit status. The process ends with its parent (``PR_SET_PDEATHSIG``)
and when the request pipe closes.
"""
from __future__ import annotations

import ctypes
import os
import pickle
import signal
import struct
import sys
from pathlib import Path
from typing import Any

HEADER = 256
"""Bytes of the fixed part of the shared memory: clock, statuses, FMI 3 doStep flags."""
T_OFF, H_OFF = 0, 8
SET_ST, STEP_ST, GET_ST = 4, 5, 6  # int32 indices
FLAGS_OFF, LAST_T_OFF = 32, 40  # FMI 3: eventHandlingNeeded, terminate, earlyReturn; time
READ_ST0 = 16  # int32 index of the first reader's status
MAX_READERS = (HEADER // 4) - READ_ST0
#: Request bits of a hot-path request (one byte); CONTROL is followed by a pickle.
SET, STEP, GET, READ, CONTROL = 1, 2, 4, 8, 128
#: Reply records: b"D" a hot request done; b"L" + length + log record; b"R" + length + pickle.
_LEN = struct.Struct("<I")


def _die_with_parent(parent: int) -> None:
    """SIGKILL this process when the parent ends (a hung FMU would outlive it)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the request pipe's EOF ends it
        pass
    if os.getppid() != parent:  # the parent ended before prctl took effect
        os._exit(0)


def _read_exact(fd: int, n: int) -> bytes | None:
    parts, left = [], n
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            return None
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


class Host:
    """One FMU instance at a time, served over the pipes; reused for the next run."""

    def __init__(self, req: int, resp: int, mem_fd: int, size: int):
        import mmap

        self.req, self.resp = req, resp
        self.mm = mmap.mmap(mem_fd, size)
        os.close(mem_fd)
        self.ints = memoryview(self.mm)[:HEADER].cast("i")
        self.t_arg = ctypes.c_double.from_buffer(self.mm, T_OFF)
        self.h_arg = ctypes.c_double.from_buffer(self.mm, H_OFF)
        self.slave: Any = None
        self.models: dict[str, Any] = {}
        self.readers: list[tuple[Any, tuple[Any, ...]]] = []
        self.top = HEADER
        self.hot: dict[int, Any] = {}

    # ---- replies -----------------------------------------------------------------------
    def send(self, kind: bytes, payload: bytes) -> None:
        data = kind + _LEN.pack(len(payload)) + payload
        view, done = memoryview(data), 0
        while done < len(data):
            done += os.write(self.resp, view[done:])

    def forward_log(self, status: int, category: str, message: str) -> None:
        """The FMU's log record to the parent now (it survives a crash that follows)."""
        self.send(b"L", f"{status}\0{category}\0{message}".encode("utf-8", "replace"))

    # ---- shared memory -----------------------------------------------------------------
    def alloc(self, ctype: Any, n: int) -> tuple[Any, int]:
        size = max(8, ctypes.sizeof(ctype) * n)
        off = self.top
        if off + size > len(self.mm):
            raise MemoryError(f"shared memory of {len(self.mm)} bytes is full")
        self.top = off + (size + 7) // 8 * 8
        return (ctype * max(1, n)).from_buffer(self.mm, off), off

    # ---- control calls -------------------------------------------------------------------
    def op_load(self, path: str) -> None:
        """All that comes before the FMU's own instantiate: the imports, the model
        description, the extraction (the parent does not count it against call_timeout)."""
        from fmpy import read_model_description

        import ftcosim.master.fmi2
        import ftcosim.master.fmi3  # noqa: F401
        from ftcosim.master.slaves import unzipped_once

        try:
            if path not in self.models:
                self.models[path] = read_model_description(path, validate=False)
            unzipped_once(Path(path))
        except Exception:  # noqa: BLE001, S110 - instantiate does both again and names it
            pass

    def op_instantiate(self, name: str, path: str, start: float, stop: float) -> None:
        from fmpy import read_model_description

        from ftcosim.master.fmi2 import Fmi2Slave
        from ftcosim.master.fmi3 import Fmi3Slave

        md = self.models.get(path)
        if md is None:
            md = self.models[path] = read_model_description(path, validate=False)
        fmi3 = md.fmiVersion.startswith("3.")
        slave = (Fmi3Slave if fmi3 else Fmi2Slave)(name, Path(path), md)
        slave.record_log = self.forward_log  # type: ignore[method-assign]
        self.top = HEADER
        self.readers = []
        self.ints[SET_ST] = self.ints[STEP_ST] = self.ints[GET_ST] = 0
        if fmi3:
            # doStep's flags where the parent reads them
            slave._flags = (ctypes.c_bool.from_buffer(self.mm, FLAGS_OFF),
                            ctypes.c_bool.from_buffer(self.mm, FLAGS_OFF + 1),
                            ctypes.c_bool.from_buffer(self.mm, FLAGS_OFF + 2),
                            ctypes.c_double.from_buffer(self.mm, LAST_T_OFF))
            slave.step_flags = (slave._flags[1], slave._flags[2])
        self.slave = slave
        slave.instantiate(start, stop)

    def op_bind_io(self, in_vrs: list[int], out_vrs: list[int]) -> tuple[int, int]:
        s = self.slave
        out_buf, out_off = self.alloc(ctypes.c_double, len(out_vrs))
        in_buf, in_off = self.alloc(ctypes.c_double, len(in_vrs))
        s.bind_io(in_vrs, out_vrs, out_buf)
        s.in_buf = in_buf  # the parent writes the inputs here
        s.set_call = s._array_call(s.SET_NAME, s._in_vr, in_buf)
        s.use_clock(self.t_arg, self.h_arg)
        self.hot = {}
        return in_off, out_off

    def op_readers(self, kind: str, vrs: list[int]) -> list[tuple[str, str, int, int, list[int]]]:
        from ftcosim.master.slaves import array_arg

        out = []
        for fn, args, name, buf, positions in self.slave.typed_readers(kind, vrs):
            if len(self.readers) >= MAX_READERS:
                raise ValueError(f"more than {MAX_READERS} typed reads of one component")
            ctype = buf._type_
            shared, off = self.alloc(ctype, len(positions))
            self.readers.append((fn, (*args[:3], array_arg(shared), *args[4:])))
            out.append((name, ctype._type_, off, len(self.readers) - 1, positions))
        self.hot = {}
        return out

    def op_save_state(self, handle: int) -> int:
        state = ctypes.c_void_p(handle or None)
        self.slave.save_state(state)
        return int(state.value or 0)

    def op_restore_state(self, handle: int) -> None:
        self.slave.restore_state(ctypes.c_void_p(handle))

    def op_free_state(self, handle: int) -> None:
        self.slave.free_state(ctypes.c_void_p(handle))

    def op_call(self, method: str, *args: Any) -> Any:
        return getattr(self.slave, method)(*args)

    def op_free(self) -> bool:
        slave, self.slave = self.slave, None
        self.readers, self.hot = [], {}
        if slave is not None:
            slave.free()
            return not slave.fatal
        return True

    def control(self, payload: bytes) -> None:
        from ftcosim.master.slaves import FmiCallFailed

        op, args = pickle.loads(payload)
        try:
            value = getattr(self, f"op_{op}")(*args)
            answer: tuple[Any, ...] = ("ok", value)
        except FmiCallFailed as exc:
            answer = ("fmi", exc.function, exc.status, exc.log)
        except Exception as exc:  # noqa: BLE001 - the parent names it
            answer = ("error", f"{type(exc).__name__}: {exc}")
        self.send(b"R", pickle.dumps(answer))

    # ---- the hot path --------------------------------------------------------------------
    def _program(self, op: int) -> Any:
        """The function serving request ``op`` (made once per bound instance and op)."""
        s, ints, readers = self.slave, self.ints, self.readers
        set_fn, set_args = s.set_call[0], s.set_call[1]
        step_fn, step_args = s.step_call[0], s.step_call[1]
        get_fn, get_args = s.get_call[0], s.get_call[1]
        resp, write = self.resp, os.write
        numbered = list(enumerate(readers, start=READ_ST0))

        def serve() -> None:
            if op & SET:
                st = ints[SET_ST] = set_fn(*set_args)
                if st > 1:
                    write(resp, b"D")
                    return
            if op & STEP:
                st = ints[STEP_ST] = step_fn(*step_args)
                if st > 1:
                    write(resp, b"D")
                    return
            if op & GET:
                ints[GET_ST] = get_fn(*get_args)
            if op & READ:
                for i, (fn, args) in numbered:
                    ints[i] = fn(*args)
            write(resp, b"D")

        return serve

    def serve(self) -> None:
        req = self.req
        hot = self.hot
        while True:
            head = os.read(req, 1)
            if not head:
                return
            op = head[0]
            if op & CONTROL:
                size = _read_exact(req, 4)
                payload = _read_exact(req, _LEN.unpack(size)[0]) if size else None
                if payload is None:
                    return
                self.control(payload)
                hot = self.hot
                continue
            fn = hot.get(op)
            if fn is None:
                fn = hot[op] = self._program(op)
            fn()


def main(argv: list[str]) -> None:
    req, resp, mem_fd, size, parent = (int(a) for a in argv[:5])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the master handles Ctrl-C
    _die_with_parent(parent)
    code = 0
    try:
        Host(req, resp, mem_fd, size).serve()
    except BaseException:  # noqa: BLE001 - a bug of the host: say it, the parent names the exit
        import traceback

        traceback.print_exc()
        code = 1
    # os._exit: a pythonfmu library loaded here would crash a normal exit
    # (ftcosim.master.process_exit); nothing is buffered that needs flushing.
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main(sys.argv[1:])
