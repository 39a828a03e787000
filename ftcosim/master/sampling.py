"""The recorder: chosen variables every n-th communication point, sampled into chunks.

Real outputs are copied from the block the algorithm has just read them into
(:attr:`System.stage`, one row copy per point, no extra FMI call); other variables
(inputs, locals, Integer/Boolean outputs) cost one extra get per component and type per
point, through the slaves' raw readers into preallocated buffers.

Rows go into a preallocated chunk (``chunk_rows`` rows); a full chunk is assembled into
one float64 block and handed to the sinks (:mod:`ftcosim.master.sinks`), so memory does
not grow with the stop time (unless the caller keeps the data: ``keep=True``, the default
of the Python API). The point just completed is always held, recorded or not, so that a
failed run's results end on its last good step whatever ``record.every`` is
(:meth:`Recorder.commit_pending`).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ftcosim.master.system import NonFinite, System

__all__ = ["CHUNK_BYTES", "Recorder"]

#: Bytes of float64 per chunk (rows = this / 8 / columns, at least 64 rows).
CHUNK_BYTES = 1 << 20


class Recorder:
    """Records ``system.wiring.record`` every ``every``-th point into chunks.

    ``sinks`` receive every full chunk (see :func:`open_sinks`); ``keep`` also keeps the
    chunks for :meth:`array`. ``n_steps`` only sizes a small run's chunk.
    """

    def __init__(self, system: System, n_steps: int, every: int, *,
                 sinks: Sequence[Any] = (), keep: bool = True, chunk_rows: int | None = None):
        self.system = system
        self.every = every
        self.names = ["time"] + [p.name for p in system.wiring.record]
        self.sinks = list(sinks)
        self.keep = keep
        self.sync: Any = None
        """``sync(node, j)`` sets a node's changed inputs before its values are read."""
        width = len(self.names)
        cap = chunk_rows or max(64, CHUNK_BYTES // (8 * width))
        self.cap = max(1, min(cap, max(0, n_steps) // max(1, every) + 3))
        self.n = 0
        """Rows recorded (committed) so far."""
        self.pending = -1
        """Point index of the uncommitted row held in the chunk (-1: none)."""
        self._i = 0
        self._last_t = math.nan
        self._kept: list[np.ndarray] = []
        self._closed = False
        nodes = {n.name: n for n in system.nodes}
        self._outs: list[tuple[str, int, int]] = []   # (component, output index, column)
        extra: dict[tuple[str, str], list[tuple[int, str, int]]] = {}
        for col, port in enumerate(system.wiring.record, start=1):
            node = nodes[port.component]
            if port.var.name in node.out_names:
                self._outs.append((port.component, node.out_names.index(port.var.name), col))
            else:
                kind = "Integer" if port.var.type == "Enumeration" else port.var.type
                extra.setdefault((port.component, kind), []).append(
                    (port.var.valueReference, port.var.name, col))
        self._extra_spec = [(nodes[comp], kind, items) for (comp, kind), items in extra.items()]
        self._extras: list[tuple[Any, str, list[Any], list[str], Any]] = []
        self._groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._t = np.empty(self.cap)
        self._f = np.empty((self.cap, 0))
        self._stage = np.empty(0)
        self._out_idx = np.empty(0, dtype=np.intp)
        self._out_cols = np.empty(0, dtype=np.intp)

    # ---- setup ---------------------------------------------------------------------------
    def bind(self) -> None:
        """Views of the output block and readers of the other variables (slaves bound)."""
        system = self.system
        if system.stage is None:
            raise RuntimeError("Recorder.bind: the system's slaves are not bound")
        nodes = {n.name: n for n in system.nodes}
        self._stage = np.ctypeslib.as_array(system.stage)
        self._f = np.empty((self.cap, len(self._stage)))
        self._out_idx = np.array([nodes[c].out_offset + i for c, i, _ in self._outs],
                                 dtype=np.intp)
        self._out_cols = np.array([col for _, _, col in self._outs], dtype=np.intp)
        self._extras, self._groups = [], []
        for node, kind, items in self._extra_spec:
            vrs = [vr for vr, _, _ in items]
            readers = node.slave.typed_readers(kind, vrs)
            names = [name for _, name, _ in items]
            real_view = None
            if kind == "Real":
                from ftcosim.master.slaves import double_view

                real_view = [double_view(r[3]) for r in readers]
            self._extras.append((node, kind, readers, names, real_view))
            for _fn, _args, _name, buf, positions in readers:
                view = np.ctypeslib.as_array(buf)
                chunk = np.empty((self.cap, len(positions)), dtype=view.dtype)
                cols = np.array([items[p][2] for p in positions], dtype=np.intp)
                self._groups.append((view, chunk, cols))

    # ---- per point -----------------------------------------------------------------------
    def read_extras(self, j: int) -> None:
        """Read the variables that are not exchanged outputs (sync first) at point j."""
        sync = self.sync
        for node, _kind, readers, names, real_view in self._extras:
            if sync is not None:
                sync(node, j)
            slave = node.slave
            for fn, args, name, _buf, _pos in readers:
                status = fn(*args)
                if status > 1:
                    raise slave.failure(name, status)
            if real_view is not None:
                for mv in real_view:
                    s = sum(mv)
                    if s - s != 0.0:  # NaN or Inf (or an overflowing sum: checked below)
                        bad = [n for n, v in zip(names, _merge(readers, len(names)))
                               if not math.isfinite(v)]
                        if bad:
                            raise NonFinite(node, bad)
                        break

    def sample(self, k: int, t: float, final: bool = False) -> None:
        """Point k (time t) is complete: record it if due, else hold it as pending."""
        if self._extras:
            self.read_extras(k)
        i = self._i
        if final or k % self.every == 0:
            if self.n and t == self._last_t:
                return
            self._t[i] = t
            self._f[i] = self._stage
            for view, chunk, _cols in self._groups:
                chunk[i] = view
            self._last_t = t
            self.pending = -1
            self.n += 1
            self._i = i + 1
            if self._i == self.cap:
                self.flush()
        else:
            self._t[i] = t
            self._f[i] = self._stage
            for view, chunk, _cols in self._groups:
                chunk[i] = view
            self.pending = k

    def compiled_sample(self) -> Callable[[int, float, bool], None]:
        """:meth:`sample` as a function written for this recorder (the compiled loop's).

        The same reads, checks and copies as :meth:`sample`, with the extras' loops
        unrolled and ``every`` decided once. ``sync`` is ``Stepper.sync_inputs`` (the
        compiled loop runs only with it), so it is called only when it would set something.
        """
        ns: dict[str, Any] = {"REC": self, "T": self._t, "F": self._f, "STAGE": self._stage,
                              "CAP": self.cap, "EVERY": self.every, "SYNC": self.sync,
                              "NonFinite": NonFinite, "_merge": _merge, "isfinite": math.isfinite}
        body: list[str] = []
        for e, (node, _kind, readers, names, real_view) in enumerate(self._extras):
            ns[f"N{e}"], ns[f"SL{e}"], ns[f"NAMES{e}"], ns[f"RD{e}"] = \
                node, node.slave, names, readers
            if self.sync is not None and node.in_names:
                guard = "" if node.always_set else f"if N{e}.in_dirty: "
                body.append(f"{guard}SYNC(N{e}, k)")
            for r, (fn, args, name, _buf, _pos) in enumerate(readers):
                ns[f"RF{e}_{r}"], ns[f"RA{e}_{r}"], ns[f"RN{e}_{r}"] = fn, args, name
                body += [f"st = RF{e}_{r}(*RA{e}_{r})",
                         f"if st > 1: raise SL{e}.failure(RN{e}_{r}, st)"]
            for r, mv in enumerate(real_view or []):
                ns[f"MV{e}_{r}"] = mv
                body += [f"s = sum(MV{e}_{r})",
                         "if s - s != 0.0:",
                         f"    bad = [n for n, v in zip(NAMES{e}, _merge(RD{e}, len(NAMES{e})))"
                         " if not isfinite(v)]",
                         f"    if bad: raise NonFinite(N{e}, bad)"]
        # Row views made once: ``row[...] = values`` copies without making a view per point.
        ns["FR"] = [self._f[i] for i in range(self.cap)]
        copy = ["T[i] = t", "FR[i][...] = STAGE"]
        for g, (view, chunk, _cols) in enumerate(self._groups):
            ns[f"V{g}"], ns[f"GR{g}"] = view, [chunk[i] for i in range(self.cap)]
            copy.append(f"GR{g}[i][...] = V{g}")
        lines = ["def sample(k, t, final=False):"] + ["    " + line for line in body]
        lines.append("    i = REC._i")
        due = "True" if self.every == 1 else "final or k % EVERY == 0"
        lines += [f"    if {due}:",
                  "        if REC.n and t == REC._last_t:",
                  "            return"]
        lines += ["        " + line for line in copy]
        lines += ["        REC._last_t = t",
                  "        REC.pending = -1",
                  "        REC.n += 1",
                  "        i += 1",
                  "        REC._i = i",
                  "        if i == CAP:",
                  "            REC.flush()"]
        if self.every != 1:
            lines += ["    else:"] + ["        " + line for line in copy] + \
                     ["        REC.pending = k"]
        exec(compile("\n".join(lines) + "\n", "<ftcosim sample>", "exec"), ns)
        return ns["sample"]

    def commit_pending(self) -> None:
        """Record the held point (a failed run's last good step) if it is not recorded."""
        if self.pending < 0 or self._closed:
            return
        i = self._i
        t = float(self._t[i])
        self.pending = -1
        if self.n and t == self._last_t:
            return
        self._last_t = t
        self.n += 1
        self._i = i + 1
        if self._i == self.cap:
            self.flush()

    def last_point_time(self) -> float:
        """Time of the last completed point (recorded or held), NaN before the first."""
        if self.pending >= 0 and not self._closed:
            return float(self._t[self._i])
        return self._last_t

    # ---- chunks --------------------------------------------------------------------------
    def flush_due(self) -> None:
        """Hand the rows recorded so far to the sinks now (a timed flush, between steps),
        keeping the held point (``record.every`` > 1) where :meth:`commit_pending` finds it."""
        i = self._i
        if self._closed or not i:
            return
        held = None
        if self.pending >= 0:
            held = (self._t[i], self._f[i].copy(), [chunk[i].copy() for _v, chunk, _c in
                                                    self._groups])
        self.flush()
        if held is not None:
            self._t[0], self._f[0] = held[0], held[1]
            for (_v, chunk, _c), row in zip(self._groups, held[2]):
                chunk[0] = row

    def _block(self, rows: int) -> np.ndarray:
        block = np.empty((rows, len(self.names)))
        block[:, 0] = self._t[:rows]
        if len(self._out_cols):
            block[:, self._out_cols] = self._f[:rows, self._out_idx]
        for _view, chunk, cols in self._groups:
            block[:, cols] = chunk[:rows]
        return block

    def flush(self) -> None:
        """Hand the recorded rows of the chunk to the sinks (and keep them if asked)."""
        rows = self._i
        if not rows:
            return
        block = self._block(rows)
        self._i = 0
        if self.keep:
            self._kept.append(block)
        for sink in self.sinks:
            sink.write(block)

    def close(self) -> None:
        """Flush the last rows and close the files."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        errors: list[BaseException] = []
        for sink in self.sinks:
            try:
                sink.close()
            except BaseException as exc:  # noqa: BLE001 - close every file, then raise
                errors.append(exc)
        if errors:
            raise errors[0]

    def abort(self) -> None:
        """Close the files after a write error: each ends on its last complete row."""
        self._closed = True
        for sink in self.sinks:
            try:
                sink.abort()
            except Exception:  # noqa: BLE001 - best effort after a failure
                pass

    def array(self) -> np.ndarray:
        """Every recorded row as a structured array (the rows kept, plus the open chunk)."""
        blocks = list(self._kept)
        if self._i and not self._closed:
            blocks.append(self._block(self._i))
        plain = np.concatenate(blocks) if blocks else np.empty((0, len(self.names)))
        dtype = np.dtype([(n, "f8") for n in self.names])
        return np.ascontiguousarray(plain).view(dtype).reshape(-1)


def _merge(readers: list[Any], n: int) -> list[Any]:
    out: list[Any] = [None] * n
    for _fn, _args, _name, buf, positions in readers:
        for p, v in zip(positions, buf):
            out[p] = v
    return out
