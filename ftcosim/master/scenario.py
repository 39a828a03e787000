"""Loading a scenario: :func:`load_scenario` reads the file, applies overrides, checks the schema.

Its parts are modules of their own: :mod:`~ftcosim.master.scenariofile` (TOML, ``extends``,
loaders by suffix), :mod:`~ftcosim.master.overrides` (``--set``, ``--fmu``, ``fmus``),
:mod:`~ftcosim.master.schema` (the keys of each table, checked) and
:mod:`~ftcosim.master.specs` (the resolved dataclasses). This layer knows nothing about
FMUs: it checks the file against the schema (unknown keys, value types, experiment bounds)
and returns a :class:`Scenario` whose paths are absolute. Wiring against the model
descriptions is :mod:`ftcosim.master.validate`'s job.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from ftcosim.master import stepspec as _steps
from ftcosim.master.errors import ScenarioError
from ftcosim.master.overrides import _apply_flavour, _apply_overrides, _apply_swaps
from ftcosim.master.scenariofile import _load_tracked, _loader_for
from ftcosim.master.schema import (
    _TOP_KEYS,
    SchemaChecker,
    _components,
    _connections,
    _events,
    _experiment,
    _record,
    _signals,
)
from ftcosim.master.specs import Scenario

__all__ = ["load_scenario"]


def load_scenario(path: str | Path, *, stop: float | None = None, step: float | None = None,
                  algorithm: str | None = None, sets: dict[str, Any] | None = None,
                  fmus: str | None = None, swap: dict[str, str | Path] | None = None
                  ) -> Scenario:
    """Load ``path``, resolve ``extends`` and overrides, check the schema.

    ``sets`` maps ``"comp.var"`` to a parameter value, or ``"events[i].value"`` (also
    ``.start``, ``.stop``; i 1-based) to a field of event i (as ``--set`` does).
    ``fmus = "python"`` runs the pythonfmu twin of every FMU (``[experiment] fmus``).
    ``swap`` maps a component name to another FMU file for it (``--fmu comp=path``); the
    scenario's settings of that component which the new FMU lacks are dropped with one
    warning by the wiring check (:func:`ftcosim.master.validate.check`).
    Raises :class:`ScenarioError` with every schema problem found.
    """
    path = Path(path)
    loader = _loader_for(path.suffix)
    if loader is not None:
        if fmus not in (None, "native"):
            raise ScenarioError(f"{path.name}: fmus = {fmus!r} applies to TOML scenarios "
                                "only (an archive carries its own FMUs)")
        scenario = loader(path, stop=stop, step=step, algorithm=algorithm, sets=sets)
        c = SchemaChecker(path.name)
        _apply_swaps(c, scenario, swap, sets)
        if c.problems:
            raise ScenarioError(c.problems, partial=scenario)
        return scenario
    label = path.name
    loaded = _load_tracked(path, label, [])
    doc = loaded.doc
    problems = _apply_overrides(doc, label, stop, step, algorithm, sets, fmus)
    c = SchemaChecker(label)
    c.problems.extend(loaded.problems + problems)
    c.keys(doc, _TOP_KEYS - {"extends"}, "the top level")
    scenario = Scenario(
        path=path.resolve(),
        experiment=_experiment(c, doc),
        components=_components(c, doc),
        connections=_connections(c, doc),
        signals=_signals(c, doc),
        events=_events(c, doc),
        record=_record(c, doc),
        resolved=doc,
    )
    _steps.cross_check(c, scenario.experiment, scenario.components, scenario.connections)
    set_by_hand = {(k.partition(".")[0], ("parameters", k.partition(".")[2]))
                   for k in sets or {}}
    for name, spec in scenario.components.items():
        drop = {s for s in loaded.droppable.get(name, set()) if (name, s) not in set_by_hand}
        if drop:
            scenario.components[name] = replace(spec, droppable=frozenset(drop),
                                                replaces=loaded.replaces.get(name))
    _apply_flavour(c, scenario.components, scenario.experiment.fmus, keep=swap or ())
    _apply_swaps(c, scenario, swap, sets)
    if c.problems:
        # The wiring check (ftcosim.master.validate.check_file) reports the problems of
        # the parts that are sound in the same pass.
        for name in c.unusable:
            scenario.components.pop(name, None)
        scenario.unusable = frozenset(c.unusable)
        raise ScenarioError(c.problems, partial=scenario)
    return scenario
