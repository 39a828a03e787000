"""Wiring rules of what drives each input (connections, signals), of the record, of loops."""
from __future__ import annotations

from ftcosim.master.signals import make_sources
from ftcosim.master.variables import _unit
from ftcosim.master.wiring import Port, Wiring, _Ctx

__all__ = ["find_algebraic_loop"]

_RECORDABLE = ("Real", "Integer", "Boolean", "Enumeration")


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
