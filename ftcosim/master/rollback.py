"""Saving and restoring every FMU (and the master's own buffers) around a macro step.

FMI 2 ``fmi2GetFMUstate`` / ``fmi2SetFMUstate`` and FMI 3 ``fmi3GetFMUState`` /
``fmi3SetFMUState``; one state object per FMU is allocated on the first save and
overwritten by later saves (the FMI standard lets a get reuse a non-NULL state), so a
step costs no allocation. The master's side of a communication point (delivered input
values, dirty flags, the outputs as last read, tunable parameters as last set) is copied
too, so that a restored system repeats exactly what it did from the saved point.
"""
from __future__ import annotations

import ctypes
from array import array
from typing import Any

from ftcosim.master.system import Node, System

__all__ = ["Snapshot", "can_roll_back"]


def can_roll_back(node: Node) -> bool:
    """The FMU declares ``canGetAndSetFMUstate`` (FMI 2) / ``canGetAndSetFMUState`` (FMI 3)."""
    return node.slave.can_roll_back


class Snapshot:
    """One saved communication point of a whole system; :meth:`save` overwrites it."""

    def __init__(self, system: System):
        self.system = system
        self._states: dict[str, Any] = {}
        self._raw: dict[str, array] = {}
        self._out: dict[str, array] = {}
        self._dirty: dict[str, bool] = {}
        self._params: list[float | None] = []

    def save(self) -> None:
        for node in self.system.nodes:
            slave = node.slave
            state = self._states.get(node.name)
            if state is None:
                state = self._states[node.name] = ctypes.c_void_p()
            slave.save_state(state)
            self._raw[node.name] = array("d", node.in_raw)
            if slave.out_mv is not None:
                self._out[node.name] = array("d", slave.out_mv)
            self._dirty[node.name] = node.in_dirty
        self._params = [pe.current for pe in self.system.param_events]

    def restore(self) -> None:
        for node in self.system.nodes:
            slave = node.slave
            slave.restore_state(self._states[node.name])
            node.in_raw[:] = self._raw[node.name]
            if slave.out_mv is not None:
                slave.out_mv[:] = self._out[node.name]
            # Set the inputs again before the retry: an FMU state need not hold inputs.
            node.in_dirty = True
        for pe, value in zip(self.system.param_events, self._params):
            if pe.current != value and value is not None:
                pe.node.slave.set_typed("Real", [pe.vr], [value])
            pe.current = value

    def free(self) -> None:
        """Free the FMU states (before the FMUs are freed); never raises."""
        nodes = {n.name: n for n in self.system.nodes}
        for name, state in self._states.items():
            try:
                nodes[name].slave.free_state(state)
            except Exception:  # noqa: BLE001, S110 - freeing must not hide the run's outcome
                pass
        self._states.clear()
