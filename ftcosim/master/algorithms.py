"""Initialisation and the two fixed-grid stepping algorithms (Gauss-Seidel, Jacobi).

Time is ``t_k = t0 + k*h`` with an integer ``k``. A communication point index ``j`` says at
which time an FMU is when a value is exchanged; events are active for ``j`` in their window.
The exact sequence of calls per step is documented in docs/scenarios.md ("Algorithms").

Two implementations of the same algorithms:

* the methods of :class:`Stepper` (``set_inputs``, ``get_outputs``, ``propagate``,
  ``step_gauss_seidel``, ``step_jacobi``): the readable reference, used for initialisation
  and by subclasses that override a step;
* the compiled loop (:func:`compile_loop`): for one system, the source of a Python
  function that runs many steps with everything the methods decide per step decided once
  (step order, who has stepped when a value arrives, which inputs a refresh depends on,
  which calls a node needs), the FMI functions called as raw ctypes pointers on prebuilt
  arguments (:mod:`ftcosim.master.slaves`), signals read from tables precomputed on the
  grid (:func:`ftcosim.master.signals.on_grid`) and no list, tuple or dict built per step.
  It makes the same FMI calls with the same values in the same order as the methods
  (``tests/test_master_speed_semantics.py`` compares the call traces), so results are
  bit-identical; ``Stepper(..., compiled=False)`` runs the methods instead.
"""
from __future__ import annotations

import bisect
import ctypes
import math
from collections.abc import Callable
from typing import Any

from ftcosim.master.interrupts import Interrupted, StopFlag
from ftcosim.master.recorder import Recorder
from ftcosim.master.signals import on_grid
from ftcosim.master.system import Node, NonFinite, System

__all__ = ["NonFinite", "Stepper", "compile_loop"]

#: Grid points per signal table refill of the compiled loop.
SIGNAL_BLOCK = 1024
#: Depth up to which feedthrough refreshes are written out inline; deeper ones (and any
#: refresh reaching a node already being refreshed) call :meth:`Stepper.propagate`.
INLINE_DEPTH = 4

_STEP_METHODS = ("step_gauss_seidel", "step_jacobi", "set_inputs", "get_outputs",
                 "propagate", "tune", "sync_inputs")


class Stepper:
    """Runs one system: ``initialise()`` then ``advance()`` to the stop time."""

    def __init__(self, system: System, recorder: Recorder | None = None,
                 progress: Callable[[int, int], None] | None = None, *,
                 compiled: bool = True, stop: StopFlag | None = None):
        self.system = system
        exp = system.wiring.scenario.experiment
        self.t0, self.h = exp.start, exp.step
        # The tolerance lets a stop time on the grid be reached despite binary fractions.
        self.n_steps = math.floor((exp.stop - exp.start) / exp.step + 1e-9)
        self.algorithm = exp.algorithm
        self.progress = progress
        self.compiled = compiled
        self.k = 0
        """Index of the last communication point every FMU has reached consistently."""
        self.clock = (ctypes.c_double(), ctypes.c_double())
        """(t_k, h) as passed to every doStep: one pair of C doubles, updated in place."""
        self.loop_source = ""
        """The compiled loop's Python source (after :meth:`advance` compiled it)."""
        self.stop = StopFlag() if stop is None else stop
        """Set on SIGINT/SIGTERM (:mod:`ftcosim.master.interrupts`); read after each step."""
        self.recorder: Recorder = None  # type: ignore[assignment] - attach() before running
        if recorder is not None:
            self.attach(recorder)

    def attach(self, recorder: Recorder) -> None:
        """Record into ``recorder`` (before :meth:`initialise`); it syncs inputs through us."""
        self.recorder = recorder
        recorder.sync = self.sync_inputs

    def sync_inputs(self, node: Node, j: int) -> None:
        """Bring a node's inputs to point j (before its record-only values are read)."""
        self.set_inputs(node, j)

    # ---- value exchange -------------------------------------------------------------
    def time(self, j: int) -> float:
        return self.t0 + j * self.h

    def set_inputs(self, node: Node, j: int) -> None:
        if not node.in_names or not (node.in_dirty or node.always_set):
            return  # the FMU holds exactly these values already: skip an FMI call
        node.in_dirty = False
        raw = node.in_raw
        if node.signals:
            t = self.t0 + j * self.h
            for i, source in node.signals:
                raw[i] = float(source(t))
        if node.in_events:  # else raw is the slave's input buffer (System.bind)
            _apply_in_events(node, j)
        node.slave.set_inputs()

    def get_outputs(self, node: Node, j: int) -> None:
        if not node.out_names:
            return
        slave = node.slave
        slave.get_outputs()
        if node.out_events:
            _apply_out_events(node, j)
        s = sum(slave.out_mv)
        if s - s != 0.0:  # NaN or Inf somewhere (an overflowing sum is re-checked below)
            _check_finite(node)

    def propagate(self, node: Node, j: int) -> None:
        """Copy ``node``'s outputs to its consumers; refresh stepped feedthrough consumers."""
        out = node.slave.out_mv
        for dst, pairs in node.routes:
            raw = dst.in_raw
            changed = False
            ft = dst.ft_inputs
            for si, di in pairs:
                v = out[si]
                if raw[di] != v:
                    raw[di] = v
                    dst.in_dirty = True
                    if di in ft:
                        changed = True
            if changed and dst.stepped:
                # dst is already at this time and its outputs depend on what just changed
                self.set_inputs(dst, j)
                self.get_outputs(dst, j)
                self.propagate(dst, j)

    # ---- phases -----------------------------------------------------------------------
    def settle(self, j: int) -> None:
        """Make every input consistent with the outputs at point j, in dependency order."""
        for node in self.system.nodes:
            node.stepped = False
        for node in self.system.init:
            self.set_inputs(node, j)
            self.get_outputs(node, j)
            node.stepped = True
            self.propagate(node, j)

    def initialise(self) -> None:
        exp = self.system.wiring.scenario.experiment
        for node in self.system.nodes:
            node.slave.instantiate(exp.start, exp.stop)
            self._apply_settings(node)
        self.system.bind()
        for node in self.system.nodes:
            node.slave.use_clock(*self.clock)
        self.recorder.bind()
        for node in self.system.nodes:
            node.slave.enter_initialization()
        self.settle(0)
        # Values passed on after their consumer was handled (no feedthrough, so no refresh)
        # are set now: every FMU leaves initialisation with its connected inputs' values,
        # whatever the order (an FMU may compute initial values from them).
        for node in self.system.init:
            if node.in_dirty:
                self.set_inputs(node, 0)
        for node in self.system.nodes:
            node.slave.exit_initialization()
        # Some FMUs only compute their outputs on leaving initialisation: exchange again.
        self.settle(0)
        self.recorder.sample(0, self.t0)

    def _apply_settings(self, node: Node) -> None:
        by_type: dict[str, tuple[list[int], list[object]]] = {}
        for var, value in self.system.wiring.settings.get(node.name, []):
            kind = "Integer" if var.type == "Enumeration" else var.type
            vrs, vals = by_type.setdefault(kind, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        for kind, (vrs, vals) in by_type.items():
            node.slave.set_typed(kind, vrs, vals)

    def step_gauss_seidel(self, k: int) -> None:
        t, h = self.t0 + k * self.h, self.h
        nodes = self.system.order
        for node in nodes:
            node.stepped = False
        set_inputs, get_outputs, propagate = self.set_inputs, self.get_outputs, self.propagate
        j = k + 1
        for node in nodes:
            if node.in_dirty or node.always_set:  # the test set_inputs makes, without a call
                set_inputs(node, k)
            node.slave.do_step(t, h)
            if node.ft_signals:  # so that its outputs at t_k+1 see the signals at t_k+1
                set_inputs(node, j)
            if node.out_names:
                get_outputs(node, j)
                node.stepped = True
                if node.routes:
                    propagate(node, j)
            else:
                node.stepped = True

    def step_jacobi(self, k: int) -> None:
        t, h = self.t0 + k * self.h, self.h
        nodes = self.system.order
        for node in nodes:
            self.set_inputs(node, k)
        for node in nodes:
            node.slave.do_step(t, h)
        for node in nodes:
            node.stepped = False
        for node in nodes:
            if node.ft_signals:
                self.set_inputs(node, k + 1)
            self.get_outputs(node, k + 1)
        for node in nodes:
            node.stepped = True
        for node in nodes:
            self.propagate(node, k + 1)

    def tune(self, k: int) -> None:
        """Set tunable parameters whose events start or stop at step k."""
        for pe in self.system.param_events:
            value = pe.value(k)
            if value != pe.current:
                pe.node.slave.set_typed("Real", [pe.vr], [value])
                pe.current = value

    def uses_compiled_loop(self) -> bool:
        """The compiled loop runs unless disabled or a step method is overridden."""
        cls = type(self)
        return self.compiled and all(getattr(cls, m) is getattr(Stepper, m)
                                     for m in _STEP_METHODS)

    def advance(self) -> None:
        if self.uses_compiled_loop():
            loop, self.loop_source = compile_loop(self)
            loop(self.k, self.n_steps)
            return
        step = self.step_gauss_seidel if self.algorithm == "gauss-seidel" else self.step_jacobi
        n, rec, progress = self.n_steps, self.recorder, self.progress
        tick = max(1, n // 200)
        bounds = set().union(*(pe.boundaries() for pe in self.system.param_events))
        for k in range(self.k, n):
            if k in bounds or k == 0:
                self.tune(k)
            step(k)
            self.k = k + 1
            rec.sample(k + 1, self.t0 + (k + 1) * self.h, final=k + 1 == n)
            if progress is not None and k % tick == 0:
                progress(k + 1, n)
            if self.stop.signum:
                raise Interrupted(self.stop.signum, self.t0 + (k + 1) * self.h)

    def check_stop(self) -> None:
        """Raise :class:`Interrupted` if a signal arrived (between stages of a run)."""
        if self.stop.signum:
            reached = self.time(self.k) if self.recorder.n else None
            raise Interrupted(self.stop.signum, reached)


# ---- helpers shared by the methods and the compiled loop ----------------------------------
def _apply_in_events(node: Node, j: int) -> None:
    """Delivered values plus the input events active at j into the slave's input buffer."""
    buf = node.slave.in_buf
    buf[:] = node.in_raw
    for ev in node.in_events:
        if ev.j_start <= j < ev.j_stop:
            x = ev.apply(buf[ev.index])
            if x - x != 0.0:  # a scale can overflow: no Inf reaches an FMU unnoticed
                raise NonFinite(node, [f"{ev.variable} (input, after {ev.action} event)"])
            buf[ev.index] = x


def _apply_out_events(node: Node, j: int) -> None:
    buf = node.slave.out_buf
    for ev in node.out_events:
        if ev.j_start <= j < ev.j_stop:
            buf[ev.index] = ev.apply(buf[ev.index])


def _check_finite(node: Node) -> None:
    bad = [n for n, x in zip(node.out_names, node.slave.out_mv) if not math.isfinite(x)]
    if bad:
        raise NonFinite(node, bad)


# ---- the compiled loop -----------------------------------------------------------------------
class _Source:
    """The lines of the compiled loop, and the objects its names stand for."""

    def __init__(self, stepper: Stepper):
        self.system = stepper.system
        self.index = {id(n): i for i, n in enumerate(self.system.nodes)}
        self.ns: dict[str, Any] = {}
        self.lines: list[str] = []
        self.depth = 0
        self.n_vars = 0
        self.tables: list[tuple[list[float], Any]] = []
        self.table_of: dict[tuple[int, int], int] = {}
        self.needs_stepped = False
        self.keep_stepped = False
        self.used: set[str] = set()

    def emit(self, line: str) -> None:
        self.lines.append("    " * self.depth + line)

    def name(self, key: str, obj: Any) -> str:
        self.ns[key] = obj
        self.used.add(key)
        return key

    def bind_node(self, node: Node) -> int:
        i = self.index[id(node)]
        if f"N{i}" in self.ns:
            return i
        s = node.slave
        self.name(f"N{i}", node)
        self.name(f"S{i}", s)
        self.name(f"RAW{i}", node.in_raw)
        if s.set_call is not None:
            self.name(f"SF{i}", s.set_call[0])
            self.name(f"SA{i}", s.set_call[1])
            self.name(f"SN{i}", s.set_call[2])
        self.name(f"GF{i}", s.get_call[0])
        self.name(f"GA{i}", s.get_call[1])
        self.name(f"GN{i}", s.get_call[2])
        self.name(f"DF{i}", s.step_call[0])
        self.name(f"DA{i}", s.step_call[1])
        self.name(f"DN{i}", s.step_call[2])
        self.name(f"OM{i}", s.out_mv)
        if s.step_flags is not None:
            self.name(f"FT{i}", s.step_flags[0])
            self.name(f"FE{i}", s.step_flags[1])
        for pos, source in node.signals:
            tid = len(self.tables)
            table: list[float] = []
            self.tables.append((table, source))
            self.table_of[(i, pos)] = tid
            self.name(f"SIG{tid}", table)
        return i

    def fresh(self) -> str:
        self.n_vars += 1
        return f"ch{self.n_vars}"

    # ---- blocks ------------------------------------------------------------------------
    def set_block(self, node: Node, at: str, table_at: str, guarded: bool) -> None:
        """``Stepper.set_inputs(node, at)``; ``guarded``: test the dirty flag first."""
        if not node.in_names:
            return
        i = self.bind_node(node)
        if guarded and not node.always_set:
            self.emit(f"if N{i}.in_dirty:")
            self.depth += 1
        self.emit(f"N{i}.in_dirty = False")
        for pos, _source in node.signals:
            self.emit(f"RAW{i}[{pos}] = SIG{self.table_of[(i, pos)]}[{table_at}]")
        if node.in_events:
            self.emit(f"INEV(N{i}, {at})")
        self.emit(f"st = SF{i}(*SA{i})")
        self.emit(f"if st > 1: raise S{i}.failure(SN{i}, st)")
        if guarded and not node.always_set:
            self.depth -= 1

    def step_block(self, node: Node) -> None:
        i = self.bind_node(node)
        self.emit(f"st = DF{i}(*DA{i})")
        self.emit(f"if st > 1: raise S{i}.failure(DN{i}, st)")
        if node.slave.step_flags is not None:
            self.emit(f"if FT{i}.value or FE{i}.value: S{i}.check_step_flags()")

    def get_block(self, node: Node, at: str) -> None:
        if not node.out_names:
            return
        i = self.bind_node(node)
        self.emit(f"st = GF{i}(*GA{i})")
        self.emit(f"if st > 1: raise S{i}.failure(GN{i}, st)")
        if node.out_events:
            self.emit(f"OUTEV(N{i}, {at})")
        self.emit(f"s = sum(OM{i})")
        self.emit(f"if s - s != 0.0: FINITE(N{i})")

    def stepped(self, node: Node, value: bool) -> None:
        if self.keep_stepped:
            self.emit(f"N{self.bind_node(node)}.stepped = {value}")

    def propagate(self, node: Node, at: str, table_at: str, stepped: set[int],
                  path: list[int]) -> None:
        """``Stepper.propagate(node, at)`` with the nodes that have stepped known."""
        i = self.bind_node(node)
        for dst, pairs in node.routes:
            d = self.bind_node(dst)
            ft = dst.ft_inputs
            refresh = id(dst) in stepped and any(di in ft for _, di in pairs)
            flag = self.fresh() if refresh else ""
            if refresh:
                self.emit(f"{flag} = False")
            for si, di in pairs:
                self.emit(f"v = OM{i}[{si}]")
                self.emit(f"if RAW{d}[{di}] != v:")
                self.emit(f"    RAW{d}[{di}] = v")
                self.emit(f"    N{d}.in_dirty = True")
                if refresh and di in ft:
                    self.emit(f"    {flag} = True")
            if not refresh:
                continue
            # dst is already at this time and its outputs depend on what just changed
            self.emit(f"if {flag}:")
            self.depth += 1
            self.set_block(dst, at, table_at, guarded=False)
            self.get_block(dst, at)
            if d in path or len(path) > INLINE_DEPTH:
                self.needs_stepped = True
                self.emit(f"PROP(N{d}, {at})")
            else:
                self.propagate(dst, at, table_at, stepped, [*path, d])
            self.depth -= 1

    # ---- one step ----------------------------------------------------------------------------
    def gauss_seidel(self) -> None:
        order = self.system.order
        for node in order:
            self.stepped(node, False)
        stepped: set[int] = set()
        for node in order:
            self.set_block(node, "k", "kb", guarded=True)
            self.step_block(node)
            if node.ft_signals:  # so that its outputs at t_k+1 see the signals at t_k+1
                self.set_block(node, "j", "kb + 1", guarded=True)
            self.get_block(node, "j")
            stepped.add(id(node))
            self.stepped(node, True)
            if node.out_names and node.routes:
                self.propagate(node, "j", "kb + 1", stepped, [self.index[id(node)]])

    def jacobi(self) -> None:
        order = self.system.order
        for node in order:
            self.set_block(node, "k", "kb", guarded=True)
        for node in order:
            self.step_block(node)
        for node in order:
            self.stepped(node, False)
        for node in order:
            if node.ft_signals:
                self.set_block(node, "j", "kb + 1", guarded=True)
            self.get_block(node, "j")
        for node in order:
            self.stepped(node, True)
        every = {id(n) for n in order}
        for node in order:
            if node.out_names and node.routes:
                self.propagate(node, "j", "kb + 1", every, [self.index[id(node)]])


def compile_loop(stepper: Stepper) -> tuple[Callable[[int, int], None], str]:
    """The compiled loop of ``stepper``'s system: ``loop(k0, k1)`` runs steps k0 .. k1-1.

    Per step it does what :meth:`Stepper.advance` does per step (tune at parameter-event
    boundaries, one step of the scenario's algorithm, ``stepper.k``, the recorder's sample,
    progress), with the same FMI calls in the same order; ``stepper.k`` is right when a
    call fails. Returns the function and its source.
    """
    body = None
    for keep in (False, True):
        src = _Source(stepper)
        src.keep_stepped = keep
        src.depth = 3
        if stepper.algorithm == "gauss-seidel":
            src.gauss_seidel()
        else:
            src.jacobi()
        if not src.needs_stepped or keep:
            body = src
            break
    assert body is not None
    src = body
    system, rec = stepper.system, stepper.recorder
    h, t0, n = stepper.h, stepper.t0, stepper.n_steps
    tables = src.tables
    width = SIGNAL_BLOCK

    def refill(k: int) -> int:
        for table, source in tables:
            table[:] = on_grid(source, t0, h, k, width + 1)
        return k

    bounds = sorted(set().union(*(pe.boundaries() for pe in system.param_events)) | {0}) \
        if system.param_events else []

    def next_bound(k: int) -> int:
        i = bisect.bisect_right(bounds, k)
        return bounds[i] if i < len(bounds) else -1

    ns = src.ns
    ns.update(SELF=stepper, TK=stepper.clock[0], HK=stepper.clock[1], T0=t0, H=h, NST=n,
              SAMPLE=rec.compiled_sample(guard_sync=rec.sync == stepper.sync_inputs),
              FINITE=_check_finite, INEV=_apply_in_events,
              OUTEV=_apply_out_events, PROP=stepper.propagate, TUNE=stepper.tune,
              REFILL=refill, NEXTB=next_bound, PROGRESS=stepper.progress,
              TICK=max(1, n // 200), W=width, STOP=stepper.stop, INTR=Interrupted)
    src.used.update({"SELF", "TK", "HK", "T0", "H", "NST", "SAMPLE"})
    lines = ["def loop(k0, k1):"]
    names = sorted(src.used | {"FINITE", "INEV", "OUTEV", "PROP", "TUNE", "REFILL", "NEXTB",
                               "PROGRESS", "TICK", "W", "STOP", "INTR"})
    lines += [f"    {name} = _G_{name}" for name in names]
    lines += ["    HK.value = H",
              "    done = k0",
              "    base = 0",
              "    send = -1",
              "    kb = 0"]
    if bounds:
        lines.append("    nb = NEXTB(k0 - 1)")
    lines += ["    try:",
              "        for k in range(k0, k1):"]
    step = []
    if bounds:
        step += ["if k == nb:", "    TUNE(k)", "    nb = NEXTB(k)"]
    if tables:
        step += ["if k >= send:", "    base = REFILL(k)", "    send = base + W",
                 "kb = k - base"]
    step += ["TK.value = T0 + k * H", "j = k + 1"]
    lines += ["            " + line for line in step]
    lines += src.lines
    tail = ["done = j", "SAMPLE(j, T0 + j * H, j == NST)"]
    if stepper.progress is not None:
        tail += ["if k % TICK == 0:", "    PROGRESS(j, NST)"]
    tail += ["if STOP.signum:", "    raise INTR(STOP.signum, T0 + j * H)"]
    lines += ["            " + line for line in tail]
    lines += ["    finally:",
              "        SELF.k = done"]
    text = "\n".join(lines) + "\n"
    # Every name the loop uses is bound to a local first (faster than a global lookup).
    glob = {f"_G_{k}": v for k, v in ns.items()}
    exec(compile(text, f"<ftcosim loop {system.wiring.scenario.path.name}>", "exec"), glob)
    return glob["loop"], text
