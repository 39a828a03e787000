"""What every executor applies to the values it exchanges: events and the NaN/Inf check."""
from __future__ import annotations

import math

from ftcosim.master.system import Node, NonFinite

__all__ = ["apply_in_events", "apply_out_events", "check_finite"]


def apply_in_events(node: Node, j: int) -> None:
    """Delivered values plus the input events active at j into the slave's input buffer."""
    buf = node.slave.in_buf
    buf[:] = node.in_raw
    for ev in node.in_events:
        if ev.j_start <= j < ev.j_stop:
            x = ev.apply(buf[ev.index])
            if x - x != 0.0:  # a scale can overflow: no Inf reaches an FMU unnoticed
                raise NonFinite(node, [f"{ev.variable} (input, after {ev.action} event)"])
            buf[ev.index] = x


def apply_out_events(node: Node, j: int) -> None:
    buf = node.slave.out_buf
    for ev in node.out_events:
        if ev.j_start <= j < ev.j_stop:
            buf[ev.index] = ev.apply(buf[ev.index])


def check_finite(node: Node) -> None:
    bad = [n for n, x in zip(node.out_names, node.slave.out_mv) if not math.isfinite(x)]
    if bad:
        raise NonFinite(node, bad)
