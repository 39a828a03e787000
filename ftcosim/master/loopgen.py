"""The compiled loop: a step plan written out once as the source of a Python function.

For one system, :func:`compile_loop` turns the plan of its algorithm
(:mod:`ftcosim.master.plan`) into a function that runs many steps with everything the
reference interpreter decides per step decided once (who has stepped when a value
arrives, which inputs a refresh depends on, which calls a node needs), the FMI functions
called as raw ctypes pointers on prebuilt arguments (:mod:`ftcosim.master.slaves`),
signals read from tables precomputed on the grid (:func:`ftcosim.master.signals.on_grid`)
and no list, tuple or dict built per step. It makes the same FMI calls with the same
values in the same order as :class:`~ftcosim.master.stepper.Stepper`'s interpreter, so
results are bit-identical. The names in the source are readable (``plant_do_step``,
``controller_outputs``), since they are what a user sees in a traceback.
"""
from __future__ import annotations

import bisect
import re
from collections.abc import Callable
from typing import Any

from ftcosim.master.interrupts import Interrupted
from ftcosim.master.plan import (
    At,
    DoStep,
    GetOutputs,
    Propagate,
    Publish,
    Record,
    SetInputs,
)
from ftcosim.master.signals import on_grid
from ftcosim.master.system import Node
from ftcosim.master.values import apply_in_events, apply_out_events, check_finite

__all__ = ["INLINE_DEPTH", "SIGNAL_BLOCK", "compile_loop"]

#: Grid points per signal table refill of the compiled loop.
SIGNAL_BLOCK = 1024
#: Depth up to which feedthrough refreshes are written out inline; deeper ones (and any
#: refresh reaching a node already being refreshed) call :meth:`Stepper.propagate`.
INLINE_DEPTH = 4

#: Where a point's index and its signal-table row are, in the loop's variables.
_AT = {At.START: ("k", "k_in_block"), At.END: ("j", "k_in_block + 1")}


class LoopWriter:
    """The lines of the compiled loop, and the objects its names stand for.

    ``stepper`` (here and in :func:`compile_loop`) is the
    :class:`~ftcosim.master.stepper.Stepper` whose plan is written out; this module does
    not import it (the stepper imports this one).
    """

    def __init__(self, stepper: Any, keep_stepped: bool):
        self.system = stepper.system
        self.prefix = _prefixes(self.system.nodes)
        self.ns: dict[str, Any] = {}
        self.lines: list[str] = []
        self.depth = 3
        self.n_vars = 0
        self.tables: list[tuple[list[float], Any]] = []
        self.table_of: dict[tuple[str, int], str] = {}
        self.needs_stepped = False
        """A refresh calls the interpreter's ``propagate``, which reads ``node.stepped``."""
        self.keep_stepped = keep_stepped
        """Write the ``node.stepped`` flags as the interpreter does."""
        self.used: set[str] = set()

    def emit(self, line: str) -> None:
        self.lines.append("    " * self.depth + line)

    def name(self, key: str, obj: Any) -> str:
        assert self.ns.get(key, obj) is obj, key  # _prefixes keeps the names apart
        self.ns[key] = obj
        self.used.add(key)
        return key

    def bind_node(self, node: Node) -> str:
        """The node's prefix in the source, its objects bound to names on first use."""
        p = self.prefix[node.name]
        if f"{p}_node" in self.ns:
            return p
        s = node.slave
        self.name(f"{p}_node", node)
        self.name(f"{p}_slave", s)
        self.name(f"{p}_inputs", node.in_raw)
        for call, raw in (("set", s.set_call), ("get", s.get_call), ("do_step", s.step_call)):
            if raw is not None:
                self.name(f"{p}_{call}", raw[0])
                self.name(f"{p}_{call}_args", raw[1])
                self.name(f"{p}_{call}_name", raw[2])
        self.name(f"{p}_outputs", s.out_mv)
        if s.step_flags is not None:
            self.name(f"{p}_terminate", s.step_flags[0])
            self.name(f"{p}_early_return", s.step_flags[1])
        for pos, source in node.signals:
            table_name = f"signal{len(self.tables)}"
            table: list[float] = []
            self.tables.append((table, source))
            self.table_of[(node.name, pos)] = table_name
            self.name(table_name, table)
        return p

    def fresh(self) -> str:
        self.n_vars += 1
        return f"changed{self.n_vars}"

    # ---- one operation each --------------------------------------------------------------
    def set_block(self, node: Node, at: At, guarded: bool) -> None:
        """``Stepper.set_inputs(node, at)``; ``guarded``: test the dirty flag first."""
        if not node.in_names:
            return
        p = self.bind_node(node)
        index, row = _AT[at]
        if guarded and not node.always_set:
            self.emit(f"if {p}_node.in_dirty:")
            self.depth += 1
        self.emit(f"{p}_node.in_dirty = False")
        for pos, _source in node.signals:
            self.emit(f"{p}_inputs[{pos}] = {self.table_of[(node.name, pos)]}[{row}]")
        if node.in_events:
            self.emit(f"apply_input_events({p}_node, {index})")
        self.emit(f"status = {p}_set(*{p}_set_args)")
        self.emit(f"if status > 1: raise {p}_slave.failure({p}_set_name, status)")
        if guarded and not node.always_set:
            self.depth -= 1

    def step_block(self, node: Node) -> None:
        p = self.bind_node(node)
        self.emit(f"status = {p}_do_step(*{p}_do_step_args)")
        self.emit(f"if status > 1: raise {p}_slave.failure({p}_do_step_name, status)")
        if node.slave.step_flags is not None:
            self.emit(f"if {p}_terminate.value or {p}_early_return.value: "
                      f"{p}_slave.check_step_flags()")

    def get_block(self, node: Node) -> None:
        if not node.out_names:
            return
        p = self.bind_node(node)
        self.emit(f"status = {p}_get(*{p}_get_args)")
        self.emit(f"if status > 1: raise {p}_slave.failure({p}_get_name, status)")
        if node.out_events:
            self.emit(f"apply_output_events({p}_node, j)")
        self.emit(f"total = sum({p}_outputs)")
        self.emit(f"if total - total != 0.0: check_finite({p}_node)")

    def stepped(self, node: Node, value: bool) -> None:
        if self.keep_stepped:
            self.emit(f"{self.bind_node(node)}_node.stepped = {value}")

    def propagate(self, node: Node, stepped: frozenset[str], path: list[str]) -> None:
        """``Stepper.propagate(node, j)`` with the nodes that have stepped known."""
        p = self.bind_node(node)
        for dst, pairs in node.routes:
            d = self.bind_node(dst)
            ft = dst.ft_inputs
            refresh = dst.name in stepped and any(di in ft for _, di in pairs)
            flag = self.fresh() if refresh else ""
            if refresh:
                self.emit(f"{flag} = False")
            for si, di in pairs:
                self.emit(f"value = {p}_outputs[{si}]")
                self.emit(f"if {d}_inputs[{di}] != value:")
                self.emit(f"    {d}_inputs[{di}] = value")
                self.emit(f"    {d}_node.in_dirty = True")
                if refresh and di in ft:
                    self.emit(f"    {flag} = True")
            if not refresh:
                continue
            # dst is already at this time and its outputs depend on what just changed
            self.emit(f"if {flag}:")
            self.depth += 1
            self.set_block(dst, At.END, guarded=False)
            self.get_block(dst)
            if dst.name in path or len(path) > INLINE_DEPTH:
                self.needs_stepped = True
                self.emit(f"propagate({d}_node, j)")
            else:
                self.propagate(dst, stepped, [*path, dst.name])
            self.depth -= 1

    def write(self, stepper: Any) -> None:
        """The step of ``stepper``'s plan, operation by operation."""
        for node in self.system.nodes:
            self.stepped(node, False)
        for op in stepper.plan:
            if isinstance(op, SetInputs):
                self.set_block(op.node, op.at, guarded=True)
            elif isinstance(op, DoStep):
                self.step_block(op.node)
            elif isinstance(op, GetOutputs):
                self.get_block(op.node)
            elif isinstance(op, Publish):
                self.stepped(op.node, True)
            elif isinstance(op, Propagate):
                self.propagate(op.node, op.stepped, [op.node.name])
            elif isinstance(op, Record):
                self.emit("done = j")
                self.emit("sample(j, t0 + j * h, j == n_steps)")
            else:  # pragma: no cover - Plan admits only the operations above
                raise TypeError(f"unknown plan operation {op!r}")


#: What follows a node's prefix in the names of the loop (LoopWriter.bind_node).
_SUFFIXES = ("_node", "_slave", "_inputs", "_outputs", "_terminate", "_early_return",
             *(f"_{call}{part}" for call in ("set", "get", "do_step")
               for part in ("", "_args", "_name")))


def _prefixes(nodes: list[Node]) -> dict[str, str]:
    """A distinct identifier prefix per node, from its name where that is unambiguous
    (``plant_do_step``), else numbered (``c0_plant_do_step``)."""
    bases = []
    for node in nodes:
        base = re.sub(r"\W", "_", node.name)
        if not base or not (base[0].isalpha() or base[0] == "_"):
            base = "c_" + base
        bases.append(base)
    names = [b + s for b in bases for s in _SUFFIXES]
    if len(set(names)) == len(names):
        return {node.name: b for node, b in zip(nodes, bases)}
    return {node.name: f"c{i}_{b}" for i, (node, b) in enumerate(zip(nodes, bases))}


def compile_loop(stepper: Any) -> tuple[Callable[[int, int], None], str]:
    """The compiled loop of ``stepper``'s system: ``loop(k0, k1)`` runs steps k0 .. k1-1.

    Per step it does what :meth:`Stepper.advance` does per step (tune at parameter-event
    boundaries, the plan of the scenario's algorithm, ``stepper.k``, the recorder's
    sample, progress), with the same FMI calls in the same order; ``stepper.k`` is right
    when a call fails. Returns the function and its source.
    """
    writer = LoopWriter(stepper, keep_stepped=False)
    writer.write(stepper)
    if writer.needs_stepped:  # a refresh runs through the interpreter: keep its flags
        writer = LoopWriter(stepper, keep_stepped=True)
        writer.write(stepper)
    system, rec = stepper.system, stepper.recorder
    h, t0, n = stepper.h, stepper.t0, stepper.n_steps
    tables = writer.tables
    width = SIGNAL_BLOCK

    def refill(k: int) -> int:
        for table, source in tables:
            table[:] = on_grid(source, t0, h, k, width + 1)
        return k

    bounds = sorted(set().union(*(pe.boundaries() for pe in system.param_events)) | {0}) \
        if system.param_events else []

    def next_boundary(k: int) -> int:
        i = bisect.bisect_right(bounds, k)
        return bounds[i] if i < len(bounds) else -1

    ns = writer.ns
    fixed = dict(stepper=stepper, t_k=stepper.clock[0], h_k=stepper.clock[1], t0=t0, h=h,
                 n_steps=n,
                 sample=rec.compiled_sample(),
                 check_finite=check_finite, apply_input_events=apply_in_events,
                 apply_output_events=apply_out_events, propagate=stepper.propagate,
                 tune=stepper.tune, refill_signals=refill, next_boundary=next_boundary,
                 progress=stepper.progress, tick=max(1, n // 200), block=width,
                 stop_flag=stepper.stop, Interrupted=Interrupted,
                 pace=stepper.pacer.wait if stepper.pacer is not None else None)
    clash = set(fixed) & set(ns)
    assert not clash, clash  # node names always carry a suffix: cannot meet these
    ns.update(fixed)
    lines = ["def loop(k0, k1):"]
    lines += [f"    {name} = _G_{name}" for name in sorted(writer.used | set(fixed))]
    lines += ["    h_k.value = h",
              "    done = k0",
              "    base = 0",
              "    block_end = -1",
              "    k_in_block = 0"]
    if bounds:
        lines.append("    next_tune = next_boundary(k0 - 1)")
    lines += ["    try:",
              "        for k in range(k0, k1):"]
    step = []
    if bounds:
        step += ["if k == next_tune:", "    tune(k)", "    next_tune = next_boundary(k)"]
    if tables:
        step += ["if k >= block_end:", "    base = refill_signals(k)",
                 "    block_end = base + block", "k_in_block = k - base"]
    step += ["t_k.value = t0 + k * h", "j = k + 1"]
    lines += ["            " + line for line in step]
    lines += writer.lines
    tail = []
    if stepper.pacer is not None:
        tail += ["pace(t0 + j * h)"]
    if stepper.progress is not None:
        tail += ["if k % tick == 0:", "    progress(j, n_steps)"]
    tail += ["if stop_flag.signum:", "    raise Interrupted(stop_flag.signum, t0 + j * h)"]
    lines += ["            " + line for line in tail]
    lines += ["    finally:",
              "        stepper.k = done"]
    text = "\n".join(lines) + "\n"
    # Every name the loop uses is bound to a local first (faster than a global lookup).
    glob = {f"_G_{k}": v for k, v in ns.items()}
    exec(compile(text, f"<ftcosim loop {system.wiring.scenario.path.name}>", "exec"), glob)
    return glob["loop"], text
