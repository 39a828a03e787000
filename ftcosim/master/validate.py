"""Wiring checks of a scenario against the FMUs' model descriptions.

:func:`check` reads every model description, resolves every name (with vector shorthand
``q`` for ``q[1]``, ``q[2]``), and collects every problem before raising one
:class:`ScenarioError`; nothing is instantiated. The result, :class:`Wiring`, is the scenario
in scalar terms, ready for :mod:`ftcosim.master.system`.
"""
from __future__ import annotations

import difflib
import math
import re
import zipfile
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import fmpy
from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ScalarVariable

from ftcosim.master.errors import ScenarioError
from ftcosim.master.events import NEVER, Event, to_index
from ftcosim.master.modeparams import idle_in_mode
from ftcosim.master.scenario import Scenario, load_scenario
from ftcosim.master.signals import make_sources

__all__ = ["Port", "Wiring", "check", "check_file", "resolve_names", "read_fmu",
           "feedthrough_map", "unit_of", "coerce", "range_problem"]

_RECORDABLE = ("Real", "Integer", "Boolean", "Enumeration")
_INDEXED = re.compile(r"^(.*)\[(\d+)\]$")
#: FMI 2 Integer (and FMI 3 Int32, which the master calls Integer) is a C int: a value
#: past it would be truncated silently by ctypes.
INT32 = (-(2**31), 2**31 - 1)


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


#: Archives whose every member was read back with a good CRC, by (path, size, mtime,
#: ctime): the check reads the whole FMU (a few ms), and a campaign checks the same FMUs
#: for every run. The ctime changes with every write, even one that keeps size and mtime
#: (os.utime itself sets it), so a rewritten archive is read again.
_SOUND_ARCHIVES: set[tuple[str, int, int, int]] = set()
#: What zipfile and zlib raise for a damaged archive or member (no common base class).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError,
               OSError, ValueError, KeyError)


def _check_archive(path: Path) -> None:
    """Every member of the zip ``path`` reads back intact (CRC); ValueError otherwise.

    Done before anything is instantiated: fmpy extracts the whole archive when the FMU
    is loaded, so a damaged member anywhere would fail the run only then.
    """
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if key in _SOUND_ARCHIVES:
        return
    member = None
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                member = info.filename
                with z.open(info) as fh:
                    while fh.read(1 << 20):
                        pass
    except _ZIP_ERRORS as exc:
        text = str(exc) or type(exc).__name__
        where = f" (member {member!r})" if member is not None and member not in text else ""
        raise ValueError(f"{path.name} is a damaged zip archive{where}: {text}") from None
    _SOUND_ARCHIVES.add(key)


def _declared_version(path: Path) -> str:
    """``fmiVersion`` of the model description's root element, read before fmpy parses it
    (fmpy reads an FMI 2 layout that claims 1.0 as FMI 1 and fails with an unrelated
    message)."""
    from xml.etree import ElementTree as ET

    try:
        with zipfile.ZipFile(path) as z, z.open("modelDescription.xml") as fh:
            # A document without an element raises ParseError ("no element found") here.
            root = next(el for _event, el in ET.iterparse(fh, events=("start",)))
    except KeyError:
        raise ValueError(f"{path.name} has no modelDescription.xml at the archive root") \
            from None
    except (ET.ParseError, LookupError) as exc:  # LookupError: an unknown encoding
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: not well-formed "
                         f"XML: {exc}") from None
    if root.tag != "fmiModelDescription":
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: root element "
                         f"<{root.tag}>, expected <fmiModelDescription>")
    version = root.get("fmiVersion")
    if version is None:
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: no fmiVersion")
    return version


def read_fmu(path: Path) -> ModelDescription:
    """The model description of ``path``; ValueError with a one-line reason otherwise."""
    try:
        found = path.is_file()
    except OSError as exc:  # a name too long for the file system
        raise ValueError(f"FMU file not found: {path} ({exc.strerror})") from None
    if not found:
        raise ValueError(f"FMU file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"not an FMU (not a zip file): {path}")
    _check_archive(path)
    version = _declared_version(path)
    if not version.startswith(("2.", "3.")):
        raise ValueError(f"{path.name} is FMI {version}; FMI 2.0 and 3.0 are supported")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for broken descriptions
        # fmpy's KeyError: a reference (e.g. a value reference in ModelStructure) to
        # something the description does not define
        text = str(exc) if not isinstance(exc, KeyError) else \
            f"refers to {exc.args[0] if exc.args else 'something'!r}, which it does not define"
        raise ValueError(f"unreadable modelDescription.xml in {path.name}: {text}") from None
    if md.coSimulation is None and md.modelExchange is None:
        raise ValueError(f"{path.name} has neither a CoSimulation nor a ModelExchange "
                         "interface")
    twice = [name for name, n in Counter(v.name for v in md.modelVariables).items() if n > 1]
    if twice:
        raise ValueError(f"{path.name} declares the variable name "
                         f"{', '.join(repr(n) for n in twice)} more than once")
    _check_binary(path, md, md.coSimulation or md.modelExchange)
    return md


def _check_binary(path: Path, md: ModelDescription, interface: Any) -> None:
    """The shared library of ``interface`` (md.coSimulation or md.modelExchange) is there."""
    plat = fmpy.platform if md.fmiVersion.startswith("2.") else fmpy.platform_tuple
    lib = f"binaries/{plat}/{interface.modelIdentifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    if lib not in names:
        hint = "; it has sources only: compile them first" if any(
            n.startswith("sources/") for n in names) else ""
        raise ValueError(f"{path.name} has no binary for this platform ({lib}){hint}")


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


def resolve_names(md: ModelDescription, name: str) -> list[ScalarVariable]:
    """``name`` itself, or the elements ``name[1..n]`` in index order; [] if neither exists."""
    for v in md.modelVariables:
        if v.name == name:
            return [v]
    elems = []
    for v in md.modelVariables:
        m = _INDEXED.match(v.name)
        if m and m.group(1) == name:
            elems.append((int(m.group(2)), v))
    return [v for _, v in sorted(elems, key=lambda e: e[0])]


def _suggest(md: ModelDescription, name: str) -> str:
    names = {v.name for v in md.modelVariables}
    names |= {m.group(1) for n in list(names) if (m := _INDEXED.match(n))}
    close = difflib.get_close_matches(name, sorted(names), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _unit(v: ScalarVariable) -> str | None:
    unit = getattr(v, "unit", None)
    if unit is None and v.declaredType is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit


def unit_of(md: ModelDescription, name: str) -> str | None:
    """The declared unit of variable ``name`` of ``md`` (own or of its type), else None."""
    for v in md.modelVariables:
        if v.name == name:
            return _unit(v)
    return None


def feedthrough_map(md: ModelDescription) -> dict[str, set[str]]:
    """Output -> inputs it depends on; a missing ``dependencies`` means all inputs (FMI 2.0)."""
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    listed = {u.variable.name: u for u in md.outputs}
    out = {}
    for v in md.modelVariables:
        if v.causality != "output":
            continue
        u = listed.get(v.name)
        if u is None or u.dependencies is None:
            out[v.name] = set(inputs)
        else:
            out[v.name] = {d.name for d in u.dependencies if d.name in inputs}
    return out


def _real(var: ScalarVariable, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("Real value expected")
    try:
        number = float(value)
    except OverflowError:  # an integer of hundreds of digits
        number = math.inf
    if not math.isfinite(number):
        raise ValueError("finite value expected")
    return number


def _integer(var: ScalarVariable, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError("Integer value expected")
    if not INT32[0] <= value <= INT32[1]:
        raise ValueError(f"past the 32-bit Integer range {INT32[0]} .. {INT32[1]}")
    return value


def _boolean(var: ScalarVariable, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError("Boolean value (true/false) expected")
    return value


def _enumeration(var: ScalarVariable, value: Any) -> int:
    items = list(var.declaredType.items) if var.declaredType is not None else []
    names = {it.name: int(it.value) for it in items}
    if isinstance(value, str):
        if value not in names:
            raise ValueError(f"not an item of {var.declaredType.name}; items: "
                             f"{', '.join(names)}")
        return names[value]
    if isinstance(value, int) and not isinstance(value, bool):
        if names and value not in names.values():
            raise ValueError(f"no item of {var.declaredType.name} has value {value}")
        if not INT32[0] <= value <= INT32[1]:
            raise ValueError(f"past the 32-bit range {INT32[0]} .. {INT32[1]}")
        return value
    raise ValueError("Enumeration item name or integer expected")


def _string(var: ScalarVariable, value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError("String value expected")
    return value


_COERCE = {"Real": _real, "Integer": _integer, "Boolean": _boolean,
           "Enumeration": _enumeration, "String": _string}


def coerce(var: ScalarVariable, value: Any) -> Any:
    """``value`` converted for ``var``'s type; ValueError naming the rule otherwise."""
    convert = _COERCE.get(var.type)
    if convert is None:
        raise ValueError(f"variables of type {var.type} cannot be set")
    return convert(var, value)


def _bound(var: ScalarVariable, key: str) -> str | None:
    """The variable's declared ``min`` or ``max``, else its declared type's, as written."""
    own = getattr(var, key, None)
    declared = getattr(var, "declaredType", None)
    if own is None and declared is not None:
        own = getattr(declared, key, None)
    return None if own is None else str(own)


def range_problem(var: ScalarVariable, value: Any) -> str | None:
    """How the coerced ``value`` breaks ``var``'s declared ``min``/``max``
    ("is below its min 0.0"), or None when it keeps them (or none is declared)."""
    if var.type not in ("Real", "Integer", "Enumeration"):
        return None
    for key, word in (("min", "below"), ("max", "above")):
        text = _bound(var, key)
        if text is None:
            continue
        try:
            bound = float(text)
        except ValueError:
            return f"cannot be checked: the FMU declares {key} = {text!r}, not a number"
        if value < bound if key == "min" else value > bound:
            return f"is {word} its {key} {text}"
    return None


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
                f"{group}.enabled {how}; set {name}.{group}.enabled = true to use them")


def _warn_idle_in_mode(c: _Ctx, wiring: Wiring) -> None:
    """Settings of parameters that the FMU says act only in modes other than the run's
    (:mod:`ftcosim.master.modeparams`; nothing for an FMU that does not say)."""
    for name, values in wiring.settings.items():
        wiring.warnings += idle_in_mode(c.label, name, c.s.components[name].fmu,
                                        c.models[name], values)


def _check_connections(c: _Ctx, wiring: Wiring, drivers: dict[str, str]) -> None:
    for conn in c.s.connections:
        where = f"connection '{conn.source}' -> '{conn.destination}'"
        src, dst = c.lookup(conn.source, where), c.lookup(conn.destination, where)
        if src is None or dst is None:
            continue
        (sc, svars), (dc, dvars) = src, dst
        if len(svars) != len(dvars):
            c.add(f"{where}: {len(svars)} source elements for {len(dvars)} destination elements")
            continue
        for sv, dv in zip(svars, dvars):
            sname, dname = f"{sc}.{sv.name}", f"{dc}.{dv.name}"
            w = f"connection '{sname}' -> '{dname}'"
            before = len(c.problems)
            if sv.causality != "output":
                kind = "an input" if sv.causality == "input" else f"a {sv.causality}"
                c.add(f"{w}: source '{sname}' is {kind}, must be an output")
            if dv.causality != "input":
                kind = "an output" if dv.causality == "output" else f"a {dv.causality}"
                c.add(f"{w}: destination '{dname}' is {kind}, must be an input")
            if sv.type != dv.type:
                c.add(f"{w}: type mismatch: {sv.type} -> {dv.type}")
            elif sv.type != "Real":
                c.add(f"{w}: only Real connections are supported (this is {sv.type})")
            su, du = _unit(sv), _unit(dv)
            if su and du and su != du:
                c.add(f"{w}: unit mismatch: '{sname}' [{su}] -> '{dname}' [{du}]")
            if dv.causality == "input":
                if dname in drivers:
                    c.add(f"input '{dname}' is driven twice: by {drivers[dname]} "
                          f"and by connection from '{sname}'")
                else:
                    drivers[dname] = f"connection from '{sname}'"
            if len(c.problems) == before:  # a connection with a problem is never kept
                wiring.connections.append((Port(sc, sv), Port(dc, dv)))


def _check_signals(c: _Ctx, wiring: Wiring, drivers: dict[str, str]) -> None:
    for sig in c.s.signals:
        where = f"signal '{sig.target}'"
        found = c.lookup(sig.target, where)
        if found is None:
            continue
        comp, vars_ = found
        try:
            sources = make_sources(sig.kind, sig.params, len(vars_))
        except (ValueError, OSError) as exc:
            c.add(f"{where}: {exc}")
            continue
        for var, source in zip(vars_, sources):
            name = f"{comp}.{var.name}"
            if var.causality != "input" or var.type != "Real":
                c.add(f"{where}: '{name}' must be a Real input (is {var.type} "
                      f"{var.causality})")
                continue
            if name in drivers:
                c.add(f"input '{name}' is driven twice: by {drivers[name]} and by a "
                      f"{sig.kind} signal")
                continue
            drivers[name] = f"a {sig.kind} signal"
            wiring.signals.append((Port(comp, var), source))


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


def _check_record(c: _Ctx, wiring: Wiring) -> None:
    names = c.s.record.variables
    if names is None:
        for comp, md in c.models.items():
            wiring.record.extend(Port(comp, v) for v in md.modelVariables
                                 if v.causality == "output" and v.type in _RECORDABLE)
        return
    seen = set()
    for ref in names:
        found = c.lookup(ref, "[record] variables")
        if found is None:
            continue
        comp, vars_ = found
        for var in vars_:
            if var.type not in _RECORDABLE:
                c.add(f"[record] variables: '{comp}.{var.name}' is {var.type}; only "
                      f"numeric variables are recorded")
            elif (comp, var.name) not in seen:
                seen.add((comp, var.name))
                wiring.record.append(Port(comp, var))


def find_algebraic_loop(wiring: Wiring) -> list[str] | None:
    """A cycle of direct-feedthrough outputs through connections, as names, or None."""
    succ: dict[str, list[str]] = {}
    for src, dst in wiring.connections:
        deps = wiring.feedthrough.get(dst.component, {})
        for out, ins in deps.items():
            if dst.var.name in ins:
                succ.setdefault(src.name, []).append(f"{dst.component}.{out}")
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in succ.get(node, []):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state:
                loop = visit(nxt)
                if loop:
                    return loop
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(succ):
        if node not in state:
            loop = visit(node)
            if loop:
                return loop
    return None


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
