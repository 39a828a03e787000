"""Step plans: what one macro step does, written once and run by every executor.

A master algorithm decides *what happens in one macro step* from ``t_k`` to ``t_k+1``:
whose inputs are set, which FMU steps, whose outputs are read and passed on, in which
order. It says so once, as a :class:`Plan`: a short tuple of the typed operations below
over the system's nodes. Three executors run the same plan:

* :class:`ftcosim.master.stepper.Stepper` interprets it (the reference);
* :func:`ftcosim.master.loopgen.compile_loop` writes it out as the source of a Python
  loop with everything decided once (the fast path of fixed-step runs);
* :class:`ftcosim.master.stepcontrol.ControlledStepper` interprets it with hooks for
  component periods, input extrapolation and rollback (adaptive steps).

Because they read one plan, they make the same FMI calls in the same order and the
results are bit-identical (``tests/test_step_plans.py``).

The operations (``START`` is ``t_k``, ``END`` is ``t_k+1``):

``SetInputs(node, at)``
    Set the node's inputs from what was delivered to it (connections, signals at ``at``,
    input events active at ``at``); no FMI call when nothing changed.
``DoStep(node)``
    ``doStep`` from ``t_k`` over ``h``.
``GetOutputs(node)``
    Read its outputs at ``END`` (output events applied, NaN/Inf checked).
``Publish(node)``
    The node is at ``END`` and its outputs are current: a later ``Propagate`` into one of
    its feedthrough inputs refreshes it. Under step control: its outputs enter the
    extrapolation history (a slower component's held outputs are released here).
``Propagate(node, stepped)``
    Copy the node's outputs to its consumers. Each consumer in ``stepped`` (the nodes
    published before this operation; filled in by :meth:`Algorithm.plan`) whose
    feedthrough inputs changed is refreshed at ``END``: inputs set, outputs read and
    propagated in turn.
``Record()``
    The step is done: the observer samples (always last; step control records only an
    accepted step).
"""
from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol


class Node(Protocol):
    """What a plan reads of a node (:class:`ftcosim.master.system.Node` has it; not imported
    here, since the scenario schema reads the algorithm registry and the system reads the
    scenario)."""

    name: str
    out_names: list[str]
    routes: list[Any]
    ft_signals: bool


class System(Protocol):
    """What a plan reads of a system (:class:`ftcosim.master.system.System`)."""

    nodes: list[Any]
    order: list[Any]

__all__ = ["At", "Algorithm", "DoStep", "GetOutputs", "Node", "Op", "Plan", "PlanError",
           "Propagate", "Publish", "Record", "SetInputs", "System"]


class At(enum.Enum):
    """The communication point an input value belongs to."""

    START = "k"
    END = "j"


@dataclass(frozen=True, slots=True)
class SetInputs:
    node: Node
    at: At = At.START


@dataclass(frozen=True, slots=True)
class DoStep:
    node: Node


@dataclass(frozen=True, slots=True)
class GetOutputs:
    node: Node


@dataclass(frozen=True, slots=True)
class Publish:
    node: Node


@dataclass(frozen=True, slots=True)
class Propagate:
    node: Node
    stepped: frozenset[str] = frozenset()
    """Names of the nodes published before this operation (at ``END`` already)."""


@dataclass(frozen=True, slots=True)
class Record:
    pass


Op = SetInputs | DoStep | GetOutputs | Publish | Propagate | Record


class PlanError(ValueError):
    """An algorithm's plan breaks one of the rules of :class:`Algorithm`."""


@dataclass(frozen=True)
class Plan:
    """The operations of one macro step, checked, ``Propagate.stepped`` filled in."""

    algorithm: str
    ops: tuple[Op, ...]

    def __iter__(self) -> Iterator[Op]:
        return iter(self.ops)

    def __len__(self) -> int:
        return len(self.ops)

    def describe(self) -> str:
        """One line per operation (for ``--debug`` output and tests)."""
        lines = []
        for op in self.ops:
            if isinstance(op, Record):
                lines.append("Record")
            elif isinstance(op, SetInputs):
                lines.append(f"SetInputs {op.node.name} at {op.at.name}")
            elif isinstance(op, Propagate):
                lines.append(f"Propagate {op.node.name} (stepped: "
                             f"{', '.join(sorted(op.stepped)) or 'none'})")
            else:
                lines.append(f"{type(op).__name__} {op.node.name}")
        return "\n".join(lines)


class Algorithm:
    """A master algorithm: the operations of one macro step, as a plan.

    A subclass sets :attr:`name` (how a scenario's ``[experiment] algorithm`` names it)
    and implements :meth:`ops`; :meth:`plan` checks the rules below and fills in who has
    stepped when. Register it with :func:`ftcosim.master.algorithms.register` and every
    executor runs it (the compiled loop, step control, the reference interpreter).

    The rules a plan must follow (after ``ops`` and before ``Record``, which
    :meth:`plan` appends):

    1. every node steps exactly once (one ``DoStep``);
    2. every node's inputs are set at ``START`` (one ``SetInputs(node, START)``) before
       its ``DoStep``;
    3. ``SetInputs(node, END)`` comes after the node's ``DoStep`` and before its
       ``GetOutputs`` (inputs that reach outputs directly, at the new time);
    4. a node with outputs reads them once (``GetOutputs``) after its ``DoStep``; a node
       without outputs has no ``GetOutputs``;
    5. every node is published once (``Publish``), after its ``DoStep`` and its
       ``GetOutputs``;
    6. a node with consumers propagates (``Propagate``, once or more) after its
       ``GetOutputs``; a node without consumers does not.

    Whether a ``Propagate`` refreshes a consumer follows from where the consumer's
    ``Publish`` stands: publish after propagating to get no feedthrough refresh at all.
    """

    name: ClassVar[str] = ""
    aliases: ClassVar[tuple[str, ...]] = ()
    description: ClassVar[str] = ""

    def ops(self, system: System) -> Iterable[Op]:
        """The operations of one macro step, in order (without ``Record``)."""
        raise NotImplementedError

    def plan(self, system: System) -> Plan:
        """The checked plan of one macro step of ``system``."""
        ops: list[Op] = []
        published: set[str] = set()
        for op in self.ops(system):
            if isinstance(op, Propagate):
                op = Propagate(op.node, frozenset(published))
            elif isinstance(op, Publish):
                published.add(op.node.name)
            ops.append(op)
        _check(self.name, system, ops)
        ops.append(Record())
        return Plan(self.name, tuple(ops))


def _check(algorithm: str, system: System, ops: list[Op]) -> None:
    """Raise :class:`PlanError` naming the first rule ``ops`` breaks."""
    seen: dict[tuple[str, str], int] = {}
    for pos, op in enumerate(ops):
        if isinstance(op, Record):
            raise PlanError(f"algorithm '{algorithm}': Record is appended by plan(), "
                            f"not part of ops()")
        kind = _kind(op)
        _check_op(algorithm, op, kind, lambda k, n=op.node.name: (k, n) in seen)
        if (kind, op.node.name) in seen and kind not in ("SetInputs@END", "Propagate"):
            _fail(algorithm, _RULE_OF[kind], f"{kind} {op.node.name} appears twice")
        seen.setdefault((kind, op.node.name), pos)
    for node in system.nodes:
        done = {k for k, n in seen if n == node.name}
        if "DoStep" not in done:
            _fail(algorithm, 1, f"{node.name} never steps")
        if node.out_names and "GetOutputs" not in done:
            _fail(algorithm, 4, f"{node.name}'s outputs are never read")
        if "Publish" not in done:
            _fail(algorithm, 5, f"{node.name} is never published")
        if node.routes and "Propagate" not in done:
            _fail(algorithm, 6, f"{node.name}'s outputs never reach its consumers")


def _kind(op: Op) -> str:
    return type(op).__name__ + (f"@{op.at.name}" if isinstance(op, SetInputs) else "")


def _check_op(algorithm: str, op: Op, kind: str, has: Callable[[str], bool]) -> None:
    """The rules one operation must meet, given what the node has done before it."""
    node = op.node  # type: ignore[union-attr] - Record is handled by the caller
    stepped = has("DoStep")
    if kind == "SetInputs@START" and stepped:
        _fail(algorithm, 2, f"{node.name}'s inputs at START are set after it stepped")
    elif kind == "SetInputs@END" and (not stepped or has("GetOutputs")):
        _fail(algorithm, 3, f"SetInputs({node.name}, END) must come between its DoStep and "
                            f"its GetOutputs")
    elif kind == "DoStep" and not has("SetInputs@START"):
        _fail(algorithm, 2, f"{node.name} steps before its inputs are set at START")
    elif kind in ("GetOutputs", "Publish") and not stepped:
        _fail(algorithm, _RULE_OF[kind], f"{kind} {node.name} before its DoStep")
    elif kind == "GetOutputs" and not node.out_names:
        _fail(algorithm, 4, f"{node.name} has no outputs to get")
    elif kind == "Publish" and node.out_names and not has("GetOutputs"):
        _fail(algorithm, 5, f"{node.name} is published before its GetOutputs")
    elif kind == "Propagate" and not node.routes:
        _fail(algorithm, 6, f"{node.name} has no consumers to propagate to")
    elif kind == "Propagate" and not has("GetOutputs"):
        _fail(algorithm, 6, f"{node.name} propagates before its GetOutputs")


_RULE_OF = {"DoStep": 1, "SetInputs@START": 2, "GetOutputs": 4, "Publish": 5}


def _fail(algorithm: str, rule: int, what: str) -> None:
    raise PlanError(f"algorithm '{algorithm}' breaks rule {rule} of a step plan: {what}")
