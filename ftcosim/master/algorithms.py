"""Initialisation and the two fixed-grid stepping algorithms (Gauss-Seidel, Jacobi).

Time is ``t_k = t0 + k*h`` with an integer ``k``. A communication point index ``j`` says at
which time an FMU is when a value is exchanged; events are active for ``j`` in their window.
The exact sequence of calls per step is documented in docs/scenarios.md ("Algorithms").
"""
from __future__ import annotations

import math
from collections.abc import Callable

from ftcosim.master.recorder import Recorder
from ftcosim.master.system import Node, NonFinite, System

__all__ = ["NonFinite", "Stepper"]


class Stepper:
    """Runs one system: ``initialise()`` then ``advance()`` to the stop time."""

    def __init__(self, system: System, recorder: Recorder,
                 progress: Callable[[int, int], None] | None = None):
        self.system = system
        self.recorder = recorder
        exp = system.wiring.scenario.experiment
        self.t0, self.h = exp.start, exp.step
        # The tolerance lets a stop time on the grid be reached despite binary fractions.
        self.n_steps = max(1, math.floor((exp.stop - exp.start) / exp.step + 1e-9))
        self.algorithm = exp.algorithm
        self.progress = progress
        self.k = 0
        """Index of the last communication point every FMU has reached consistently."""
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
                raw[i] = source(t)
        buf = node.slave.in_buf
        buf[:] = raw
        for ev in node.in_events:
            if ev.j_start <= j < ev.j_stop:
                x = ev.apply(buf[ev.index])
                if x - x != 0.0:  # a scale can overflow: no Inf reaches an FMU unnoticed
                    raise NonFinite(node, [f"{ev.variable} (input, after {ev.action} event)"])
                buf[ev.index] = x
        node.slave.set_inputs()

    def get_outputs(self, node: Node, j: int) -> None:
        if not node.out_names:
            return
        slave = node.slave
        slave.get_outputs()
        buf = slave.out_buf
        for ev in node.out_events:
            if ev.j_start <= j < ev.j_stop:
                buf[ev.index] = ev.apply(buf[ev.index])
        s = sum(buf)
        if s - s != 0.0:  # NaN or Inf somewhere (an overflowing sum is re-checked below)
            bad = [n for n, x in zip(node.out_names, buf) if not math.isfinite(x)]
            if bad:
                raise NonFinite(node, bad)

    def propagate(self, node: Node, j: int) -> None:
        """Copy ``node``'s outputs to its consumers; refresh stepped feedthrough consumers."""
        out = node.slave.out_buf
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
        self.current = None
        for node in self.system.nodes:
            self.current = node
            node.slave.instantiate(exp.start, exp.stop)
            self._apply_settings(node)
            node.slave.bind_io([_vr(node, n) for n in node.in_names],
                               [_vr(node, n) for n in node.out_names])
        self.recorder.bind()
        for node in self.system.nodes:
            self.current = node
            node.slave.enter_initialization()
        self.settle(0)
        for node in self.system.nodes:
            self.current = node
            node.slave.exit_initialization()
        # Some FMUs only compute their outputs on leaving initialisation: exchange again.
        self.settle(0)
        self.current = None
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
            self.current = node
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
            self.current = node
            self.set_inputs(node, k)
        for node in nodes:
            self.current = node
            node.slave.do_step(t, h)
        for node in nodes:
            node.stepped = False
        for node in nodes:
            self.current = node
            if node.ft_signals:
                self.set_inputs(node, k + 1)
            self.get_outputs(node, k + 1)
        for node in nodes:
            node.stepped = True
        for node in nodes:
            self.current = node
            self.propagate(node, k + 1)

    def tune(self, k: int) -> None:
        """Set tunable parameters whose events start or stop at step k."""
        for pe in self.system.param_events:
            value = pe.value(k)
            if value != pe.current:
                self.current = pe.node
                pe.node.slave.set_typed("Real", [pe.vr], [value])
                pe.current = value

    def advance(self) -> None:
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
        self.current = None


def _vr(node: Node, name: str) -> int:
    for v in node.slave.md.modelVariables:
        if v.name == name:
            return v.valueReference
    raise KeyError(name)
