"""The checked scenario in scalar terms (:class:`Wiring`, :class:`Port`) and the check's context."""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any

from fmpy.model_description import ModelDescription, ScalarVariable

from ftcosim.master.events import Event
from ftcosim.master.specs import Scenario
from ftcosim.master.variables import _suggest, resolve_names

__all__ = ["Port", "Wiring"]


@dataclass(frozen=True)
class Port:
    component: str
    var: ScalarVariable

    @property
    def name(self) -> str:
        return f"{self.component}.{self.var.name}"


@dataclass
class Wiring:
    scenario: Scenario
    models: dict[str, ModelDescription]
    connections: list[tuple[Port, Port]] = field(default_factory=list)
    signals: list[tuple[Port, Any]] = field(default_factory=list)
    events: list[tuple[Port, Event]] = field(default_factory=list)
    record: list[Port] = field(default_factory=list)
    settings: dict[str, list[tuple[ScalarVariable, Any]]] = field(default_factory=dict)
    feedthrough: dict[str, dict[str, set[str]]] = field(default_factory=dict)
    """component -> output name -> names of the inputs it depends on directly."""
    warnings: list[str] = field(default_factory=list)
    dropped: dict[str, list[str]] = field(default_factory=dict)
    """component -> settings of a replaced FMU that its new FMU lacks (left out, warned)."""
    interfaces: dict[str, str] = field(default_factory=dict)
    """component -> "cs" or "me": the FMU interface the master runs (:mod:`mespec`)."""


class _Ctx:
    def __init__(self, scenario: Scenario):
        self.s = scenario
        self.label = scenario.label
        self.problems: list[str] = []
        self.models: dict[str, ModelDescription] = {}

    def add(self, message: str) -> None:
        self.problems.append(f"{self.label}: {message}")

    def lookup(self, ref: str, where: str) -> tuple[str, list[ScalarVariable]] | None:
        comp, dot, var = ref.partition(".")
        if not dot or not var:
            self.add(f"{where}: '{ref}' must be 'component.variable'")
            return None
        if comp in self.s.unusable:
            return None  # its own problem is reported; nothing to check against
        if comp not in self.s.components:
            close = difflib.get_close_matches(comp, list(self.s.components), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            self.add(f"{where}: unknown component '{comp}'{hint}")
            return None
        md = self.models.get(comp)
        if md is None:
            return None  # the FMU itself is broken; reported already
        found = resolve_names(md, var)
        if not found:
            self.add(f"{where}: variable '{var}' not found in component '{comp}' "
                     f"({self.s.components[comp].fmu.name}){_suggest(md, var)}")
            return None
        return comp, found
