"""Wiring checks of a scenario against the FMUs' model descriptions.

:func:`check` reads every model description, resolves every name (with vector shorthand
``q`` for ``q[1]``, ``q[2]``), and collects every problem before raising one
:class:`ScenarioError`; nothing is instantiated. The result, :class:`Wiring`, is the scenario
in scalar terms, ready for :mod:`ftcosim.master.system`.

The parts are modules of their own: ``fmufile`` (reading an FMU), ``variables`` (names,
units, feedthrough), ``coercion`` (a value for a variable's type and range), ``wiring``
(:class:`Wiring`, :class:`Port`, the context collecting problems) and the rules by kind:
``rules_settings`` (each component's set-up), ``rules_wiring`` (what drives each input, the
record, algebraic loops), ``rules_events`` (the grid, the events).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ftcosim.master.errors import ScenarioError
from ftcosim.master.fmufile import read_fmu
from ftcosim.master.rules_events import _check_events, _grid_problem, _steps
from ftcosim.master.rules_settings import (
    _check_interfaces,
    _check_settings,
    _warn_idle_in_mode,
    _warn_switched_off,
)
from ftcosim.master.rules_wiring import (
    _check_connections,
    _check_record,
    _check_signals,
    find_algebraic_loop,
)
from ftcosim.master.scenario import load_scenario
from ftcosim.master.specs import Scenario
from ftcosim.master.variables import feedthrough_map
from ftcosim.master.wiring import Wiring, _Ctx

__all__ = ["check", "check_file"]


def check(scenario: Scenario) -> Wiring:
    """Validate ``scenario`` against its FMUs; raise ScenarioError listing every problem."""
    c = _Ctx(scenario)
    for name, spec in scenario.components.items():
        try:
            c.models[name] = read_fmu(spec.fmu)
        except ValueError as exc:
            c.add(f"component '{name}': {exc}")
            continue
        if c.models[name].fmiVersion.startswith("3."):
            from ftcosim.master.fmi3 import (
                normalise_types,  # FMI 3 type names -> the FMI 2 names used here
            )

            for problem in normalise_types(c.models[name]):
                c.add(f"component '{name}': {problem}")
    wiring = Wiring(scenario, c.models)
    for name, md in c.models.items():
        wiring.feedthrough[name] = feedthrough_map(md)
    _check_interfaces(c, wiring)
    _check_settings(c, wiring)
    _warn_switched_off(c, wiring)
    _warn_idle_in_mode(c, wiring)
    drivers: dict[str, str] = {}
    _check_connections(c, wiring, drivers)
    _check_signals(c, wiring, drivers)
    _check_events(c, wiring)
    _check_record(c, wiring)
    order = scenario.experiment.order
    declared = [*scenario.components, *sorted(scenario.unusable)]
    if order is not None and sorted(order) != sorted(declared):
        c.add(f"[experiment] order {order} must list every component exactly once: "
              f"{', '.join(declared)}")
    grid = _grid_problem(scenario.experiment)
    if grid is not None:
        c.add(grid)
    if not c.problems:
        loop = find_algebraic_loop(wiring)
        if loop:
            c.add(f"algebraic loop of direct-feedthrough outputs: {' -> '.join(loop)}")
    if c.problems:
        raise ScenarioError(c.problems)
    exp = scenario.experiment
    n = _steps(exp)
    if n is not None and abs(exp.start + n * exp.step - exp.stop) > 1e-9 * exp.step:
        wiring.warnings.append(f"{c.label}: stop - start is not a multiple of step: the grid "
                               f"ends at t = {exp.start + n * exp.step:.9g} s, before stop = "
                               f"{exp.stop:g} s")
    for name, md in c.models.items():
        set_here = {var.name: value for var, value in wiring.settings.get(name, [])}
        for v in md.modelVariables:
            full = f"{name}.{v.name}"
            if v.causality == "input" and full not in drivers:
                start = set_here.get(v.name, v.start)  # the scenario's start, else the FMU's
                wiring.warnings.append(f"{c.label}: input '{full}' is not connected; it keeps "
                                       f"its start value {start}")
    return wiring


def check_file(path: str | Path, **overrides: Any) -> Wiring:
    """Load the scenario ``path`` (``overrides`` as :func:`load_scenario` takes them) and
    check it against its FMUs, reporting the problems of every stage in one pass.

    Schema problems do not hide the wiring: when the file could be read, the parts of it
    that are sound are checked too (settings, connections, signals, events, record), and
    one :class:`ScenarioError` lists everything. Only what the other stages need (a file
    that is missing, not TOML, or an ``extends`` cycle) stops at once.
    """
    try:
        scenario = load_scenario(path, **overrides)
    except ScenarioError as exc:
        if exc.partial is None:
            raise
        try:
            check(exc.partial)
        except ScenarioError as more:
            problems = list(dict.fromkeys([*exc.problems, *more.problems]))
            raise ScenarioError(problems) from None
        raise
    return check(scenario)
