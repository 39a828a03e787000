"""Per-component communication periods (multi-rate co-simulation on one step grid).

A component with ``period = P`` (an integer multiple ``r = P / step`` of the experiment's
step) steps only at the grid points ``n`` with ``n % r == 0``, over ``[t_n, t_n+r]`` in one
``doStep`` of ``P``, with its inputs as delivered at that moment and held for the whole
period. Its outputs at ``t_n+r`` are read right after that doStep but *published* (copied
to its consumers, recorded, used for extrapolation) only when the base grid reaches
``t_n+r``, in the slot of the base step ending there (in the step order for Gauss-Seidel,
with the other outputs for Jacobi). Until then every consumer sees, and the recorder
records, its outputs at ``t_n``: sample and hold in both directions. Inputs that change
between its points are not set (no feedthrough refresh) until its next point.
"""
from __future__ import annotations

from array import array

from ftcosim.master.system import Node, System

__all__ = ["Rates"]


class Rates:
    """The period (in grid steps) of every node and the outputs each has not published."""

    def __init__(self, system: System, step: float):
        self.ratio: dict[str, int] = {}
        for node in system.nodes:
            period = getattr(system.wiring.scenario.components[node.name], "period", None)
            self.ratio[node.name] = 1 if period is None else int(round(period / step))
        self.pending: dict[str, array] = {}
        self.multi = any(r > 1 for r in self.ratio.values())

    def length(self, node: Node, m: int) -> int:
        """Grid steps of ``node``'s next doStep when the base step is ``m`` long."""
        r = self.ratio[node.name]
        return m if r == 1 else r

    def hold_outputs(self, node: Node, read: object) -> None:
        """Read ``node``'s outputs (``read()``) into its pending values, keep the held ones."""
        out = node.slave.out_mv
        if out is None:
            read()  # type: ignore[operator]
            return
        held = array("d", out)
        read()  # type: ignore[operator]
        self.pending[node.name] = array("d", out)
        out[:] = held

    def publish(self, node: Node) -> None:
        pending = self.pending.pop(node.name, None)
        if pending is not None and node.slave.out_mv is not None:
            node.slave.out_mv[:] = pending
