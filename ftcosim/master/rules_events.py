"""Wiring rules of time: the grid ``t = start + k * step`` and the events' targets and windows."""
from __future__ import annotations

import math
from typing import Any

from fmpy.model_description import ScalarVariable

from ftcosim.master.events import NEVER, Event, to_index
from ftcosim.master.wiring import Port, Wiring, _Ctx


def _step_count(exp: Any) -> float | None:
    """``(stop - start) / step``, or None when the schema refused step, start or stop (said
    there; the partial scenario of a ScenarioError still gets its wiring checked)."""
    if not (exp.step > 0.0 and exp.stop > exp.start):
        return None
    return (exp.stop - exp.start) / exp.step


def _grid_problem(exp: Any) -> str | None:
    """Why an ``[experiment]`` the schema accepted has no grid ``t = start + k * step`` that
    integers can count (events use NEVER as "beyond every grid point"), or None."""
    n = _step_count(exp)
    if n is None or n < NEVER:
        return None
    where = f"[experiment] start = {exp.start!r}, stop = {exp.stop!r}, step = {exp.step!r}"
    if math.isinf(n):
        return f"{where}: (stop - start) / step overflows: no grid of steps can span it"
    return (f"{where}: {n:.3g} steps, more than the {NEVER - 1:.3g} a grid can count "
            f"(a larger step or a shorter run)")


def _steps(exp: Any) -> int | None:
    """The number of steps of the grid; None without one (the schema refused it, or
    :func:`_grid_problem` does)."""
    n = _step_count(exp)
    return None if n is None or math.isinf(n) else math.floor(n + 1e-9)


def _check_events(c: _Ctx, wiring: Wiring) -> None:
    exp = c.s.experiment
    n = _steps(exp)
    grid = n is not None
    for i, ev in enumerate(c.s.events):
        where = f"event #{i + 1} on '{ev.target}'"
        found = c.lookup(ev.target, where)
        if found is None:
            continue
        comp, vars_ = found
        made: list[Event] = []
        for var in vars_:
            tunable = var.causality == "parameter" and var.variability == "tunable"
            if var.type != "Real" or not (var.causality in ("input", "output") or tunable):
                c.add(f"{where}: '{comp}.{var.name}' must be a Real input, output or tunable "
                      f"parameter (is {var.type} {var.causality}, {var.variability})")
                continue
            j0, j1 = ((to_index(ev.start, exp.start, exp.step),
                       to_index(ev.stop, exp.start, exp.step)) if grid else (0, 0))
            e = Event(comp, var.name, -1, var.causality == "input", ev.action, ev.value,
                      j0, j1, is_parameter=tunable)
            wiring.events.append((Port(comp, var), e))
            made.append(e)
        if grid and made:
            _warn_idle_event(c, wiring, where, ev.start, ev.stop, made[0], vars_[0], n or 0)


def _warn_idle_event(c: _Ctx, wiring: Wiring, where: str, start: float, stop: float,
                     e: Event, var: ScalarVariable, n: int) -> None:
    """A warning when the event's window holds no point at which it could act."""
    exp = c.s.experiment
    # Inputs and parameters act before the steps k = 0..n-1, outputs on the values read
    # at the points j = 0..n (the last one included).
    output = var.causality == "output"
    last = n if output else n - 1
    if e.j_stop <= 0:
        why = (f"its window ends at t = {stop:.9g} s, at or before start = "
               f"{exp.start:.9g} s")
    elif e.j_start > last:
        end = exp.start + n * exp.step
        why = (f"its window starts at t = {start:.9g} s, {'' if output else 'at or '}after "
               f"the end of the run at t = {end:.9g} s")
    else:
        return
    wiring.warnings.append(f"{c.label}: {where} can never act: {why}")
