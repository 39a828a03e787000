"""The master algorithms, one class each, and the registry that names them.

An algorithm is a :class:`~ftcosim.master.plan.Algorithm`: it yields the operations of one
macro step and nothing else (no time, no FMI call, no recording: those belong to the
executors of :mod:`ftcosim.master.plan`). A new one is a subclass with a ``name`` and an
``ops`` method, registered with :func:`register`; a scenario then names it in
``[experiment] algorithm`` and every executor runs it. docs/architecture.md shows one.
"""
from __future__ import annotations

from collections.abc import Iterable

from ftcosim.master.plan import (
    Algorithm,
    At,
    DoStep,
    GetOutputs,
    Node,
    Op,
    Propagate,
    Publish,
    SetInputs,
    System,
)

__all__ = ["ALGORITHMS", "GaussSeidel", "Jacobi", "UnknownAlgorithm", "algorithm_names",
           "get_algorithm", "register", "node_sequence"]


class UnknownAlgorithm(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


ALGORITHMS: dict[str, type[Algorithm]] = {}
"""Every registered algorithm by its name and its aliases."""


def register(cls: type[Algorithm]) -> type[Algorithm]:
    """Make ``cls`` known under its ``name`` and ``aliases`` (usable as a decorator)."""
    if not cls.name:
        raise ValueError(f"{cls.__name__}: an algorithm needs a name")
    for key in (cls.name, *cls.aliases):
        other = ALGORITHMS.get(key)
        if other is not None and other is not cls:
            raise ValueError(f"algorithm name '{key}' is taken by {other.__name__}")
        ALGORITHMS[key] = cls
    return cls


def algorithm_names() -> list[str]:
    """Every accepted name (aliases included), in registration order."""
    return list(ALGORITHMS)


def get_algorithm(name: str) -> Algorithm:
    """The algorithm registered as ``name`` (or an alias of it)."""
    cls = ALGORITHMS.get(name)
    if cls is None:
        raise UnknownAlgorithm(f"algorithm {name!r} unknown; allowed: "
                               f"{', '.join(algorithm_names())}")
    return cls()


def node_sequence(node: Node) -> list[Op]:
    """One node's whole step, as Gauss-Seidel takes it: set, step, read, publish, pass on.

    Inputs a signal drives straight through to an output are set again at ``END``, so
    that the outputs read at ``t_k+1`` see the signals at ``t_k+1``.
    """
    ops: list[Op] = [SetInputs(node, At.START), DoStep(node)]
    if node.ft_signals:
        ops.append(SetInputs(node, At.END))
    if node.out_names:
        ops.append(GetOutputs(node))
    ops.append(Publish(node))
    if node.routes:
        ops.append(Propagate(node))
    return ops


@register
class GaussSeidel(Algorithm):
    """Sequential: each FMU steps with the newest outputs of those stepped before it."""

    name = "gauss-seidel"
    aliases = ("gs",)
    description = "in step order, each FMU after the outputs it consumes are fresh"

    def ops(self, system: System) -> Iterable[Op]:
        for node in system.order:
            yield from node_sequence(node)


@register
class Jacobi(Algorithm):
    """Parallel: every FMU steps from the values at ``t_k``, then all exchange."""

    name = "jacobi"
    description = "every FMU from the values at t_k, then one exchange at t_k+1"

    def ops(self, system: System) -> Iterable[Op]:
        order = system.order
        yield from (SetInputs(node, At.START) for node in order)
        yield from (DoStep(node) for node in order)
        for node in order:
            if node.ft_signals:
                yield SetInputs(node, At.END)
            if node.out_names:
                yield GetOutputs(node)
        yield from (Publish(node) for node in order)
        yield from (Propagate(node) for node in order if node.routes)
