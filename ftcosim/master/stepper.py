"""The reference executor of step plans, and what every executor shares.

:class:`Stepper` initialises a system and runs it on the grid ``t_k = t0 + k*h`` (an
integer ``k``): each macro step is the plan of the scenario's algorithm
(:mod:`ftcosim.master.plan`, :mod:`ftcosim.master.algorithms`) interpreted operation by
operation with the value-exchange methods below (``set_inputs``, ``get_outputs``,
``propagate``). A communication point index ``j`` says at which time an FMU is when a
value is exchanged; events are active for ``j`` in their window. The exact sequence of
calls per step is documented in docs/scenarios.md ("Algorithms").

By default :meth:`Stepper.advance` runs the compiled loop instead
(:func:`ftcosim.master.loopgen.compile_loop`): the same plan written out once as Python
source, the same FMI calls with the same values in the same order
(``tests/test_master_speed_semantics.py`` compares the call traces), so results are
bit-identical; ``Stepper(..., compiled=False)``, or a subclass that overrides a step
method, interprets the plan instead.
"""
from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from typing import Any

from ftcosim.master.algorithms import get_algorithm
from ftcosim.master.interrupts import Interrupted, StopFlag
from ftcosim.master.loopgen import compile_loop
from ftcosim.master.plan import (
    Algorithm,
    At,
    DoStep,
    GetOutputs,
    Plan,
    Propagate,
    Publish,
    Record,
    SetInputs,
)
from ftcosim.master.realtime import Pacer
from ftcosim.master.sampling import Recorder
from ftcosim.master.system import Node, NonFinite, System
from ftcosim.master.values import apply_in_events, apply_out_events, check_finite

__all__ = ["NonFinite", "STEP_METHODS", "Stepper"]

#: The methods whose override makes :meth:`Stepper.advance` interpret the plan (the
#: compiled loop would not call them).
STEP_METHODS = ("step", "run_plan", "set_inputs", "get_outputs", "propagate", "tune",
                "sync_inputs")

Handler = Callable[[Node, int], None]
"""An executor's action for one plan operation: ``handler(node, k)`` in the step from k."""


class Stepper:
    """Runs one system: ``initialise()`` then ``advance()`` to the stop time."""

    def __init__(self, system: System, recorder: Recorder | None = None,
                 progress: Callable[[int, int], None] | None = None, *,
                 compiled: bool = True, stop: StopFlag | None = None,
                 unit: float | None = None, algorithm: Algorithm | None = None):
        self.system = system
        exp = system.wiring.scenario.experiment
        self.t0 = exp.start
        self.h = exp.step if unit is None else unit
        """The grid unit: every time is ``t0 + j * h`` (the step, unless step control
        runs on a finer grid)."""
        # The tolerance lets a stop time on the grid be reached despite binary fractions.
        self.n_steps = math.floor((exp.stop - exp.start) / self.h + 1e-9)
        self.algorithm = exp.algorithm if algorithm is None else algorithm.name
        self._plan: Plan | None = None if algorithm is None else algorithm.plan(system)
        self._program: list[tuple[Handler, Any]] | None = None
        self.step_t = self.step_h = 0.0
        """Time and length of the doStep calls of the step being interpreted."""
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
        self.pacer: Pacer | None = None
        """Real-time pacing (:mod:`ftcosim.master.realtime`): each recorded point waits
        for its wall-clock time."""
        self.recorder: Recorder = None  # type: ignore[assignment] - attach() before running
        if recorder is not None:
            self.attach(recorder)

    @property
    def plan(self) -> Plan:
        """The plan of one macro step of the scenario's algorithm (made on first use)."""
        if self._plan is None:
            self._plan = get_algorithm(self.algorithm).plan(self.system)
        return self._plan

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
            apply_in_events(node, j)
        node.slave.set_inputs()

    def get_outputs(self, node: Node, j: int) -> None:
        if not node.out_names:
            return
        slave = node.slave
        slave.get_outputs()
        if node.out_events:
            apply_out_events(node, j)
        s = sum(slave.out_mv)
        if s - s != 0.0:  # NaN or Inf somewhere (an overflowing sum is re-checked below)
            check_finite(node)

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

    # ---- the plan, interpreted -------------------------------------------------------
    def handlers(self) -> dict[Any, Handler]:
        """This executor's action per operation kind (``SetInputs`` per point)."""
        return {(SetInputs, At.START): self.do_set_start, (SetInputs, At.END): self.do_set_end,
                DoStep: self.do_do_step, GetOutputs: self.do_get, Publish: self.do_publish,
                Propagate: self.do_propagate, Record: self.do_record}

    def program(self) -> list[tuple[Handler, Any]]:
        """The plan's operations bound to this executor's handlers (made once)."""
        if self._program is None:
            table = self.handlers()
            prog = []
            for op in self.plan.ops:
                key = (SetInputs, op.at) if isinstance(op, SetInputs) else type(op)
                prog.append((table[key], getattr(op, "node", None)))
            self._program = prog
        return self._program

    def step(self, k: int) -> None:
        """The macro step from ``t_k`` over ``h``, recorded."""
        self.run_plan(k, self.t0 + k * self.h, self.h)

    def run_plan(self, k: int, t: float, h: float) -> None:
        """Interpret the plan for the step from point ``k``, doSteps at ``t`` over ``h``."""
        self.step_t, self.step_h = t, h
        for node in self.system.nodes:
            node.stepped = False
        for handler, node in self.program():
            handler(node, k)

    def do_set_start(self, node: Node, k: int) -> None:
        if node.in_dirty or node.always_set:  # the test set_inputs makes, without a call
            self.set_inputs(node, k)

    def do_set_end(self, node: Node, k: int) -> None:
        self.set_inputs(node, k + 1)

    def do_do_step(self, node: Node, k: int) -> None:
        node.slave.do_step(self.step_t, self.step_h)

    def do_get(self, node: Node, k: int) -> None:
        self.get_outputs(node, k + 1)

    def do_publish(self, node: Node, k: int) -> None:
        node.stepped = True

    def do_propagate(self, node: Node, k: int) -> None:
        self.propagate(node, k + 1)

    def do_record(self, node: None, k: int) -> None:
        """Point k + 1 is reached by every FMU: it is the current one, and sampled."""
        j = k + 1
        self.k = j
        self.recorder.sample(j, self.t0 + j * self.h, final=j == self.n_steps)
        if self.pacer is not None:
            self.pacer.wait(self.t0 + j * self.h)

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
                                     for m in STEP_METHODS)

    def advance(self) -> None:
        """Run from the current point to the stop time."""
        if self.uses_compiled_loop():
            loop, self.loop_source = compile_loop(self)
            if self.pacer is not None:
                self.pacer.start(self.time(self.k))
            loop(self.k, self.n_steps)
            return
        if self.pacer is not None:
            self.pacer.start(self.time(self.k))
        n, progress = self.n_steps, self.progress
        tick = max(1, n // 200)
        bounds = set().union(*(pe.boundaries() for pe in self.system.param_events))
        for k in range(self.k, n):
            if k in bounds or k == 0:
                self.tune(k)
            self.step(k)
            if progress is not None and k % tick == 0:
                progress(k + 1, n)
            if self.stop.signum:
                raise Interrupted(self.stop.signum, self.t0 + (k + 1) * self.h)

    def check_stop(self) -> None:
        """Raise :class:`Interrupted` if a signal arrived (between stages of a run)."""
        if self.stop.signum:
            reached = self.time(self.k) if self.recorder.n else None
            raise Interrupted(self.stop.signum, reached)
