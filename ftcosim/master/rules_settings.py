"""Wiring rules of each component's set-up: its interface, parameters and start values."""
from __future__ import annotations

from typing import Any

from fmpy.model_description import ScalarVariable

from ftcosim.master.coercion import coerce, range_problem
from ftcosim.master.fmufile import _check_binary
from ftcosim.master.modeparams import idle_in_mode
from ftcosim.master.variables import _suggest, resolve_names
from ftcosim.master.wiring import Wiring, _Ctx


def _check_interfaces(c: _Ctx, wiring: Wiring) -> None:
    """Which interface each component runs: its ``interface``, else the experiment's, else
    CS when the FMU has it and ME when it has only that (docs/scenarios.md)."""
    default = c.s.experiment.model_exchange.interface
    for name, md in c.models.items():
        spec = c.s.components[name]
        chosen = spec.interface or default or ("cs" if md.coSimulation is not None else "me")
        where = f"component '{name}': interface = \"{chosen}\""
        if chosen == "cs" and md.coSimulation is None:
            c.add(f"{where}: {spec.fmu.name} is Model Exchange only (no CoSimulation "
                  "element); leave interface unset or set \"me\"")
            continue
        if chosen == "me":
            if md.modelExchange is None:
                c.add(f"{where}: {spec.fmu.name} has no ModelExchange element")
                continue
            if spec.period is not None:
                c.add(f"{where}: period = {spec.period!r}: Model Exchange components are "
                      "integrated over every step (no period)")
            try:
                _check_binary(spec.fmu, md, md.modelExchange)
            except ValueError as exc:
                c.add(f"component '{name}': {exc}")
                continue
        wiring.interfaces[name] = chosen


def _check_settings(c: _Ctx, wiring: Wiring) -> None:
    for name, spec in c.s.components.items():
        md = c.models.get(name)
        if md is None:
            continue
        out: list[tuple[ScalarVariable, Any]] = []
        dropped: list[tuple[str, str]] = []
        for table, values in (("parameters", spec.parameters), ("start", spec.start)):
            for var_name, value in values.items():
                where = f"component '{name}': {table} '{var_name}'"
                found = resolve_names(md, var_name)
                if not found and (table, var_name) in spec.droppable:
                    dropped.append((table, var_name))
                    continue
                if not found:
                    what = "parameter" if table == "parameters" else "variable"
                    c.add(f"component '{name}': {what} '{var_name}' not found in "
                          f"{spec.fmu.name}{_suggest(md, var_name)}")
                    continue
                vals = value if isinstance(value, list) else [value] * len(found)
                if len(vals) != len(found):
                    c.add(f"{where}: {len(vals)} values for {len(found)} elements")
                    continue
                for var, val in zip(found, vals):
                    if table == "parameters" and var.causality != "parameter":
                        c.add(f"component '{name}': '{var.name}' is not a parameter "
                              f"(causality {var.causality}); set it under start")
                        continue
                    if table == "start" and var.causality not in ("input", "parameter") \
                            and var.start is None:
                        c.add(f"component '{name}': start '{var.name}': variable has no "
                              f"start value to set (causality {var.causality})")
                        continue
                    what = "parameter" if table == "parameters" else "start value"
                    try:
                        coerced = coerce(var, val)
                    except ValueError as exc:
                        c.add(f"component '{name}': {what} '{var.name}' = {val!r}: {exc} "
                              f"({spec.fmu.name})")
                        continue
                    rule = range_problem(var, coerced)
                    if rule is not None:
                        c.add(f"component '{name}': {what} '{var.name}' = {val!r} {rule} "
                              f"({spec.fmu.name})")
                        continue
                    out.append((var, coerced))
        wiring.settings[name] = out
        if dropped:
            _warn_dropped(c, wiring, name, dropped)


def _warn_dropped(c: _Ctx, wiring: Wiring, name: str, dropped: list[tuple[str, str]]) -> None:
    """One warning per swapped component naming every setting its new FMU lacks."""
    spec = c.s.components[name]
    names = [f"'{var}'" + (" (start value)" if table == "start" else "")
             for table, var in dropped]
    made = f" (replacing {spec.replaces})" if spec.replaces else ""
    wiring.dropped[name] = [var for _t, var in dropped]
    wiring.warnings.append(f"{c.label}: component '{name}': {spec.fmu.name}{made} has no "
                           f"{', '.join(names)}: left out of the run")


def _warn_switched_off(c: _Ctx, wiring: Wiring) -> None:
    """A warning per group of settings ``G.x`` whose FMU switches the group with a Boolean
    parameter ``G.enabled`` that is false in this run (set so, or the FMU's start value):
    such settings cannot act (an actuator's ``fault[3].start`` without
    ``fault[3].enabled = true``)."""
    for name, values in wiring.settings.items():
        md = c.models[name]
        switches = {v.name[: -len(".enabled")]: v for v in md.modelVariables
                    if v.name.endswith(".enabled") and v.type == "Boolean"
                    and v.causality == "parameter"}
        if not switches:
            continue
        set_here = {var.name: value for var, value in values}
        idle: dict[str, list[str]] = {}
        for var, _value in values:
            group = next((g for g in switches if var.name.startswith(g + ".")), None)
            if group is None or var is switches[group]:
                continue
            if group + ".enabled" in set_here:
                on = bool(set_here[group + ".enabled"])
            else:
                on = str(switches[group].start).lower() in ("true", "1")
            if not on:
                idle.setdefault(group, []).append(var.name)
        for group, names in idle.items():
            how = "is set false" if group + ".enabled" in set_here else \
                "is false (the FMU's start value)"
            wiring.warnings.append(
                f"{c.label}: component '{name}': {', '.join(names)} cannot act: "
                f"{group}.enabled {how}; set {name}.{group}.enabled = true to use "
                f"{'it' if len(names) == 1 else 'them'}")


def _warn_idle_in_mode(c: _Ctx, wiring: Wiring) -> None:
    """Settings of parameters that the FMU says act only in modes other than the run's
    (:mod:`ftcosim.master.modeparams`; nothing for an FMU that does not say)."""
    for name, values in wiring.settings.items():
        wiring.warnings += idle_in_mode(c.label, name, c.s.components[name].fmu,
                                        c.models[name], values)
