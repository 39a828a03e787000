"""The runtime system: one node per component (slave, I/O buffers, routes) and the step order.

A node's ``in_raw`` holds the latest value delivered to each driven input (from a
connection or a signal); events are applied on top of it when the inputs are set, so a
bias never accumulates. Without input events, ``in_raw`` is (a memoryview of) the slave's
input buffer itself once :meth:`System.bind` has run. ``out_buf`` holds the outputs as
last read (events applied); all nodes' output buffers lie side by side in
:attr:`System.stage`, which the recorder copies with one row copy per point.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from fmpy.model_description import ModelDescription

from ftcosim.master.events import Event
from ftcosim.master.fmi2 import Fmi2Slave
from ftcosim.master.fmi3 import Fmi3Slave
from ftcosim.master.slaves import Slave
from ftcosim.master.wiring import Wiring

__all__ = ["NonFinite", "Node", "Route", "System", "build_system", "step_order", "init_order"]


def open_slave(name: str, path: Path, md: ModelDescription, process: str = "same") -> Slave:
    """The slave class for the FMU's FMI version (validation has rejected others);
    ``process = "separate"``: the FMU in a child process (:mod:`isolate`)."""
    if hasattr(md, "me_group"):  # Model Exchange components as one slave (me.py)
        from ftcosim.master.megroup import MeGroup

        return MeGroup(name, path, md)
    if process == "separate":
        from ftcosim.master.isolate import IsolatedSlave

        return IsolatedSlave(name, path, md)
    if md.fmiVersion.startswith("2."):
        return Fmi2Slave(name, path, md)
    if md.fmiVersion.startswith("3."):
        return Fmi3Slave(name, path, md)
    raise ValueError(f"{path.name}: FMI {md.fmiVersion} is not supported yet")


class NonFinite(Exception):
    """A NaN or Inf was read from an FMU."""

    def __init__(self, node: Node, names: list[str]):
        self.node = node
        self.names = names
        super().__init__(f"{node.name}: non-finite output {', '.join(names)}")

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickled (a worker process, copy.copy): the node's name travels, not its FMU.
        return _non_finite, (self.node.name, self.names)


def _non_finite(name: str, names: list[str]) -> NonFinite:
    return NonFinite(_NodeName(name), names)  # type: ignore[arg-type]


class _NodeName(NamedTuple):
    """What an unpickled :class:`NonFinite` keeps of its node."""

    name: str


class Route(NamedTuple):
    """Where some of a node's outputs go: ``(output index, input index of dst)`` pairs."""

    dst: Node
    pairs: list[tuple[int, int]]


@dataclass
class Node:
    name: str
    slave: Slave
    in_names: list[str]
    out_names: list[str]
    in_raw: list[float]
    routes: list[Route] = field(default_factory=list)
    signals: list[tuple[int, Any]] = field(default_factory=list)
    in_events: list[Event] = field(default_factory=list)
    out_events: list[Event] = field(default_factory=list)
    ft_inputs: set[int] = field(default_factory=set)
    """Indices (in ``in_names``) of inputs that an exchanged output depends on directly."""
    stepped: bool = False
    ft_signals: bool = False
    """A signal drives an input that some output depends on directly."""
    always_set: bool = False
    """Signals or events drive some input: set the inputs at every exchange."""
    in_dirty: bool = True
    """An input value changed since the last set call."""
    out_offset: int = 0
    """Where this node's outputs start in :attr:`System.stage`."""


@dataclass
class ParamEvents:
    """The events on one tunable parameter, applied to its scenario value."""

    node: Node
    vr: int
    base: float
    events: list[Event]
    current: float | None = None

    def value(self, k: int) -> float:
        v = self.base
        for ev in self.events:
            if ev.active(k):
                v = ev.apply(v)
        return v

    def boundaries(self) -> set[int]:
        return {j for ev in self.events for j in (ev.j_start, ev.j_stop)}


@dataclass
class System:
    wiring: Wiring
    nodes: list[Node]
    order: list[Node]
    """Gauss-Seidel step order (also the order Jacobi steps in, which does not matter)."""
    init: list[Node]
    """Initialisation order: every node after the nodes its feedthrough outputs depend on."""
    param_events: list[ParamEvents] = field(default_factory=list)

    stage: Any = None
    """One ctypes double array holding every node's ``out_buf`` side by side (set when the
    slaves are bound): the recorder copies a step's outputs with one row copy."""

    def bind(self) -> None:
        """Bind every slave's hot-path I/O, the outputs of all nodes in :attr:`stage`."""
        import ctypes

        total = sum(len(node.out_names) for node in self.nodes)
        self.stage = (ctypes.c_double * max(1, total))()
        offset = 0
        for node in self.nodes:
            n = len(node.out_names)
            node.out_offset = offset
            out_buf = (ctypes.c_double * n).from_buffer(self.stage, 8 * offset) if n else None
            vrs: dict[str, int] = {}
            for v in node.slave.md.modelVariables:
                vrs.setdefault(v.name, v.valueReference)  # the first of a duplicated name
            node.slave.bind_io([vrs[n_] for n_ in node.in_names],
                               [vrs[n_] for n_ in node.out_names], out_buf)
            offset += n
            if not node.in_events and node.in_names:
                # No event sits between the delivered values and the FMU: the slave's input
                # buffer is the delivered values themselves (no copy per set call), seen
                # through a memoryview (cheaper to index than the ctypes array).
                node.slave.in_buf[:] = node.in_raw
                node.in_raw = node.slave.in_mv

    def free(self) -> None:
        """Free every instance; keeps going if one fails so that none is leaked."""
        errors = []
        for node in self.nodes:
            try:
                node.slave.free()
            except Exception as exc:  # noqa: BLE001 - freeing must reach every FMU
                errors.append(f"{node.name}: {exc}")
        if errors:
            import logging
            logging.getLogger("ftcosim").warning("freeing FMUs: %s", "; ".join(errors))


def _edges(wiring: Wiring) -> dict[tuple[str, str], list[tuple[str, str]]]:
    """(source component, destination component) -> [(output, input)]."""
    out: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for src, dst in wiring.connections:
        out.setdefault((src.component, dst.component), []).append((src.var.name, dst.var.name))
    return out


def _kahn(names: list[str], preds: dict[str, set[str]],
          breakable: dict[str, set[str]]) -> list[str]:
    """Topological order with declaration-order ties; cycles are broken where allowed.

    When every remaining node waits for another, the first one (in declaration order) whose
    waiting is only on ``breakable`` predecessors goes next; if none, the first remaining.
    """
    done: list[str] = []
    left = list(names)
    while left:
        ready = [n for n in left if not (preds[n] - set(done) - {n})]
        if not ready:
            ready = [n for n in left if not (preds[n] - set(done) - {n} - breakable[n])]
        pick = ready[0] if ready else left[0]
        done.append(pick)
        left.remove(pick)
    return done


def step_order(wiring: Wiring) -> list[str]:
    """Gauss-Seidel order: producers before consumers.

    A feedback loop is cut at a connection whose source output has no direct feedthrough
    (a state output such as the plant's ``q``): its consumer steps first and sees the
    previous communication point's value, everyone else sees the new one.
    """
    names = list(wiring.scenario.components)
    if wiring.scenario.experiment.order:
        return list(wiring.scenario.experiment.order)
    preds: dict[str, set[str]] = {n: set() for n in names}
    breakable: dict[str, set[str]] = {n: set() for n in names}
    state_only: dict[tuple[str, str], bool] = {}
    for (sc, dc), pairs in _edges(wiring).items():
        if sc == dc:
            continue
        preds[dc].add(sc)
        state_only[(sc, dc)] = all(not wiring.feedthrough[sc].get(o) for o, _ in pairs)
    for (sc, dc), ok in state_only.items():
        if ok:
            breakable[dc].add(sc)
    return _kahn(names, preds, breakable)


def init_order(wiring: Wiring) -> list[str]:
    """Nodes ordered so that feedthrough consumers come after their producers."""
    names = list(wiring.scenario.components)
    preds: dict[str, set[str]] = {n: set() for n in names}
    for (sc, dc), pairs in _edges(wiring).items():
        deps = set().union(*wiring.feedthrough[dc].values()) if wiring.feedthrough[dc] else set()
        if sc != dc and any(i in deps for _, i in pairs):
            preds[dc].add(sc)
    return _kahn(names, preds, {n: set() for n in names})


def _io_lists(wiring: Wiring) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Per component: the inputs the master drives and the outputs it reads every step."""
    comps = wiring.scenario.components
    driven: dict[str, list[str]] = {n: [] for n in comps}
    needed: dict[str, list[str]] = {n: [] for n in comps}

    def need(table: dict[str, list[str]], comp: str, var: str) -> None:
        if var not in table[comp]:
            table[comp].append(var)

    for src, dst in wiring.connections:
        need(needed, src.component, src.var.name)
        need(driven, dst.component, dst.var.name)
    for port, _ in wiring.signals:
        need(driven, port.component, port.var.name)
    for port, ev in wiring.events:
        if not ev.is_parameter:
            need(driven if ev.is_input else needed, port.component, port.var.name)
    if wiring.scenario.record.every == 1:
        # recorded at every point anyway: one get call for exchange and record. Otherwise
        # record-only outputs are read by the recorder after its sync (so that an input
        # event starting at a recorded point shows in a feedthrough output recorded there).
        for port in wiring.record:
            if port.var.causality == "output" and port.var.type == "Real":
                need(needed, port.component, port.var.name)
    return driven, needed


def build_system(wiring: Wiring) -> System:
    """Create the slaves (not yet instantiated), buffers and routes of ``wiring``.

    Connected Model Exchange components become one component first (:mod:`me`)."""
    from ftcosim.master.me import group_model_exchange

    wiring = group_model_exchange(wiring)
    comps = wiring.scenario.components
    driven, needed = _io_lists(wiring)

    nodes: dict[str, Node] = {}
    for name, spec in comps.items():
        md = wiring.models[name]
        start = {v.name: v.start for v in md.modelVariables}
        for var, value in wiring.settings.get(name, []):
            start[var.name] = value
        raw = [float(start.get(v) or 0.0) for v in driven[name]]
        slave = open_slave(name, spec.fmu, md, getattr(spec, "process", "same"))
        nodes[name] = Node(name, slave, driven[name], needed[name], raw)
        ft = wiring.feedthrough[name]
        deps = set().union(*(ft[o] for o in needed[name])) if needed[name] else set()
        nodes[name].ft_inputs = {i for i, v in enumerate(driven[name]) if v in deps}

    routes: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for src, dst in wiring.connections:
        routes.setdefault((src.component, dst.component), []).append(
            (needed[src.component].index(src.var.name), driven[dst.component].index(dst.var.name)))
    for (sc, dc), pairs in routes.items():
        nodes[sc].routes.append(Route(nodes[dc], pairs))
    for port, source in wiring.signals:
        nodes[port.component].signals.append((driven[port.component].index(port.var.name),
                                              source))
    for node in nodes.values():
        node.ft_signals = any(i in node.ft_inputs for i, _ in node.signals)
        node.always_set = bool(node.signals or node.in_events)
    params: dict[tuple[str, str], ParamEvents] = {}
    for port, ev in wiring.events:
        if ev.is_parameter:
            key = (port.component, port.var.name)
            if key not in params:
                base = next((v for var, v in wiring.settings.get(port.component, [])
                             if var.name == port.var.name), port.var.start)
                params[key] = ParamEvents(nodes[port.component], port.var.valueReference,
                                          float(base), [])
            params[key].events.append(ev)
            continue
        table = driven if ev.is_input else needed
        placed = Event(ev.component, ev.variable, table[port.component].index(port.var.name),
                       ev.is_input, ev.action, ev.value, ev.j_start, ev.j_stop)
        node = nodes[port.component]
        (node.in_events if ev.is_input else node.out_events).append(placed)
        node.always_set = node.always_set or ev.is_input

    return System(wiring, list(nodes.values()), [nodes[n] for n in step_order(wiring)],
                  [nodes[n] for n in init_order(wiring)], list(params.values()))
