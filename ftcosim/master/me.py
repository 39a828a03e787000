"""Model Exchange FMUs in a co-simulation: connected ME components as one component.

The components that run their Model Exchange interface (``wiring.interfaces``) and are
connected to each other form one *ME group*. :func:`group_model_exchange` rewrites the
wiring so that each group is one component (named ``a+b+...``; a group of one keeps its
component's name) whose variables are its members' variables named ``member.variable``:
the system, the algorithms, step control and the recorder then see one more slave
(:class:`ftcosim.master.megroup.MeGroup`), stepped from one communication point to the
next like any co-simulation FMU, and the result columns keep their names.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import attrs
from fmpy.model_description import ModelDescription, ScalarVariable

from ftcosim.master.wiring import Port, Wiring

__all__ = ["GROUP_SEPARATOR", "GroupPort", "GroupSpec", "group_model_exchange"]

GROUP_SEPARATOR = "+"


@dataclass(frozen=True)
class GroupPort(Port):
    """A member's variable as a variable of its group: named as the member's own."""

    @property
    def name(self) -> str:
        return self.var.name


@dataclass
class GroupSpec:
    """What a group is made of (known from the wiring, before anything is loaded)."""

    members: list[tuple[str, Path, ModelDescription]]
    variables: list[tuple[int, ScalarVariable]]
    """Group value reference -> (member index, the member's variable)."""
    internal: list[tuple[int, str, int, str]]
    """Connections inside the group: (source member, output, destination member, input)."""
    settings: Any
    """The experiment's :class:`~ftcosim.master.mespec.MeSettings`."""
    signals: list[tuple[int, str, Any]] = field(default_factory=list)
    """Signals evaluated at every right-hand-side evaluation: (member, input, source)."""


class _GroupDescription(ModelDescription):
    """The group as a model description (its variables), carrying its :class:`GroupSpec`."""

    me_group: GroupSpec


def _groups(wiring: Wiring) -> list[list[str]]:
    """ME components connected to each other (through connections among them), in
    declaration order."""
    me = [n for n in wiring.scenario.components if wiring.interfaces.get(n) == "me"]
    parent = {n: n for n in me}

    def root(n: str) -> str:
        while parent[n] != n:
            n = parent[n]
        return n

    for src, dst in wiring.connections:
        if src.component in parent and dst.component in parent:
            a, b = root(src.component), root(dst.component)
            if a != b:
                parent[max(a, b, key=me.index)] = min(a, b, key=me.index)
    out: dict[str, list[str]] = {}
    for n in me:
        out.setdefault(root(n), []).append(n)
    return list(out.values())


def group_model_exchange(wiring: Wiring) -> Wiring:
    """``wiring`` with every ME group as one component; ``wiring`` itself without ME."""
    groups = _groups(wiring)
    if not groups:
        return wiring
    scenario = wiring.scenario
    home: dict[str, str] = {}
    ports: dict[tuple[str, str], Port] = {}
    models = dict(wiring.models)
    feedthrough = dict(wiring.feedthrough)
    settings = dict(wiring.settings)
    components: dict[str, Any] = {}
    made: dict[str, Any] = {}
    inside: set[tuple[str, str]] = set()
    for members in groups:
        name = GROUP_SEPARATOR.join(members)
        variables: list[tuple[int, ScalarVariable]] = []
        own: list[ScalarVariable] = []
        for i, member in enumerate(members):
            home[member] = name
            for v in wiring.models[member].modelVariables:
                synth = attrs.evolve(v, name=f"{member}.{v.name}", valueReference=len(own))
                variables.append((i, v))
                own.append(synth)
                ports[(member, v.name)] = GroupPort(name, synth)
        internal = [(members.index(s.component), s.var.name, members.index(d.component),
                     d.var.name) for s, d in wiring.connections
                    if s.component in members and d.component in members]
        spec = GroupSpec([(m, scenario.components[m].fmu, wiring.models[m]) for m in members],
                         variables, internal, scenario.experiment.model_exchange)
        if _closed(wiring, members):
            # Nothing of the co-simulation drives the group: its signals are functions of
            # time inside the ODE (held over a step they would make the right-hand side
            # jump at every point). A group driven by CS outputs holds its signals too, as
            # a CS FMU does, so that it sees what its co-simulation partners see.
            spec.signals = [(members.index(p.component), p.var.name, src)
                            for p, src in wiring.signals if p.component in members]
            inside.update((p.component, p.var.name) for p, _ in wiring.signals
                          if p.component in members)
        md = _GroupDescription(fmiVersion="ME group", modelName=name,
                               generationTool="ftcosim.master.me", modelVariables=own)
        md.me_group = spec
        models = {k: v for k, v in models.items() if k not in members}
        models[name] = md
        for m in members:  # (a group of one is named as its member)
            feedthrough.pop(m, None)
            settings.pop(m, None)
        feedthrough[name] = _group_feedthrough(wiring, members, internal)
        settings[name] = [(ports[(m, var.name)].var, value) for m in members
                          for var, value in wiring.settings.get(m, [])]
        first = scenario.components[members[0]]
        made[name] = replace(first, name=name, parameters={}, start={}, period=None,
                             interface="me", extrapolation={
                                 f"{m}.{k}": v for m in members
                                 for k, v in scenario.components[m].extrapolation.items()})
    for name, spec in scenario.components.items():
        group = home.get(name)
        if group is None:
            components[name] = spec
        elif group not in components:
            components[group] = made[group]

    def port(p: Port) -> Port:
        return ports.get((p.component, p.var.name), p)

    order = scenario.experiment.order
    if order is not None:
        order = list(dict.fromkeys(home.get(n, n) for n in order))
    grouped = replace(scenario, components=components,
                      experiment=replace(scenario.experiment, order=order))
    connections = [(port(s), port(d)) for s, d in wiring.connections
                   if not (s.component in home and home[s.component] == home.get(d.component))]
    out = Wiring(grouped, models, connections,
                 [(port(p), src) for p, src in wiring.signals
                  if (p.component, p.var.name) not in inside],
                 [(port(p), ev) for p, ev in wiring.events],
                 [port(p) for p in wiring.record], settings, feedthrough,
                 wiring.warnings, wiring.dropped)
    out.interfaces = {n: ("group" if n in made else wiring.interfaces.get(n, "cs"))
                      for n in components}
    return out


def _closed(wiring: Wiring, members: list[str]) -> bool:
    """No connection from outside and no input event drives a member."""
    return not any(d.component in members and s.component not in members
                   for s, d in wiring.connections) and not any(
        p.component in members and ev.is_input for p, ev in wiring.events)


def _group_feedthrough(wiring: Wiring, members: list[str],
                       internal: list[tuple[int, str, int, str]]) -> dict[str, set[str]]:
    """Group output -> the group inputs it depends on directly, through the members'
    feedthrough and the connections inside the group."""
    driven = {(members[d], i): (members[s], o) for s, o, d, i in internal}
    memo: dict[tuple[str, str], set[str]] = {}

    def deps(member: str, output: str) -> set[str]:
        key = (member, output)
        if key not in memo:
            memo[key] = set()  # no algebraic loops (refused by the wiring check)
            found: set[str] = set()
            for i in wiring.feedthrough[member].get(output, set()):
                source = driven.get((member, i))
                found |= deps(*source) if source else {f"{member}.{i}"}
            memo[key] = found
        return memo[key]

    return {f"{m}.{o}": deps(m, o) for m in members for o in wiring.feedthrough[m]}
