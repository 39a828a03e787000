"""The evaluations of a Model Exchange group written as Python source for that group.

:class:`GroupEvaluations` is the part of :class:`ftcosim.master.megroup.MeGroup` that
orders the members (feedthrough first) and writes, with no loop, list or dict per call,
the functions its solver and hot path call: ``rhs`` (derivatives), ``roots`` (event
indicators), ``place`` (states set, outputs read), ``route`` (inputs only) and ``expose``
(the group's outputs).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ftcosim.master.variables import feedthrough_map

__all__ = ["GroupEvaluations"]


class GroupEvaluations:
    """Mixin of :class:`~ftcosim.master.megroup.MeGroup`: reads its members, spec, buffers
    and raw ME calls (``_me``), sets ``source`` and the five evaluations."""

    def _order(self) -> tuple[list[int], set[int]]:
        """Members in dependency order (a member after the members whose feedthrough
        outputs it reads), and the members read before their inputs are set (their state
        outputs feed a member earlier in the order)."""
        names = [m.name for m in self.members]
        ft = [feedthrough_map(m.md) for m in self.members]
        preds: dict[int, set[int]] = {i: set() for i in range(len(names))}
        for s, o, d, _i in self.spec.internal:
            if ft[s].get(o) and s != d:
                preds[d].add(s)
        order: list[int] = []
        left = list(range(len(names)))
        while left:
            ready = [i for i in left if not preds[i] - set(order)]
            pick = ready[0] if ready else left[0]
            order.append(pick)
            left.remove(pick)
        early = {s for s, _o, d, _i in self.spec.internal if order.index(d) <= order.index(s)}
        return order, early

    def _compile(self, sources: list[list[tuple[int, Any]]],
                 exposed: list[tuple[int, int, int]]) -> None:
        """The group's evaluations as Python functions written for this group (as the
        master's compiled loop is): no loop, list or dict per evaluation."""
        order, early = self._order()
        ns = self._namespace()

        def call(i: int, key: str, fail: str = "return FAIL") -> list[str]:
            if f"F{i}_{key}" not in ns:
                return []
            return [f"st = F{i}_{key}(*A{i}_{key})",
                    f"if st > 1: {fail}({i}, N{i}_{key}, st)"]

        def route(with_states: bool, tail: str) -> list[str]:
            lines = []
            if with_states:
                lines.append("T.value = t")
                for i in range(len(self.members)):
                    lines += call(i, "time") + call(i, "states")
            elif self.spec.signals:
                lines.append("t = T.value")
            for i in sorted(early):
                lines += call(i, "get")
            for i in order:
                lines += [f"IN{i}[{pos}] = {_value_of(src)}" for pos, src in sources[i]]
                lines += call(i, "set") + call(i, "get")
                if tail:
                    lines += call(i, tail)
            return lines

        bodies = {
            "rhs": route(True, "derivatives") + [
                "s = float(ADD(DX))", "if s - s != 0.0: return NONFINITE(t)", "return 0"],
            "roots": route(True, "indicators") + ["return 0"],
            "place": route(True, "") + ["return 0"],
            "route": route(False, "") + ["return 0"],
            "expose": [f"OUT[{p}] = O{i}[{k}]" for p, i, k in exposed] + ["return 0"],
        }
        text = ""
        for fname, body in bodies.items():
            arg = "" if fname in ("route", "expose") else "t"
            text += f"def {fname}({arg}):\n" + "".join(f"    {line}\n" for line in body) + "\n"
        exec(compile(text, f"<ftcosim ME group {self.name}>", "exec"), ns)
        self.source = text
        self._rhs, self._roots, self._place = ns["rhs"], ns["roots"], ns["place"]
        self._route, self._expose = ns["route"], ns["expose"]

    def _namespace(self) -> dict[str, Any]:
        """The objects the evaluations' names stand for (buffers, raw calls, signals)."""
        ns: dict[str, Any] = {"T": self._time, "EXT": self.in_mv, "OUT": self.out_mv,
                              "FAIL": self._fail, "NONFINITE": self._nonfinite_derivative,
                              "DX": np.ctypeslib.as_array(self.dx), "ADD": np.add.reduce}
        for j, (_i, _name, src) in enumerate(self.spec.signals):
            ns[f"SIG{j}"] = src
        for i, m in enumerate(self.members):
            ns[f"IN{i}"], ns[f"O{i}"] = m.in_mv, m.out_mv
            calls = dict(self._me[i])
            if m.in_mv is not None and len(m.in_mv):
                calls["set"] = m.set_call
            if m.out_mv is not None and len(m.out_mv):
                calls["get"] = m.get_call
            for key, (fn, args, name) in calls.items():
                ns[f"F{i}_{key}"], ns[f"A{i}_{key}"], ns[f"N{i}_{key}"] = fn, args, name
        return ns


def _value_of(source: tuple[Any, ...]) -> str:
    """The expression of a member input's value: a group input, a signal, another
    member's output."""
    if source[0] == "ext":
        return f"EXT[{source[1]}]"
    if source[0] == "sig":
        return f"SIG{source[1]}(t)"
    return f"O{source[1]}[{source[2]}]"
