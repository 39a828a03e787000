"""The constraint summary that ends ``ftcosim run``: what broke, when, and how far.

Read from the run's recorded signals by the names of this project's components (any FMU
that declares them is judged alike): an output constraint ``|e1[i]| < b1[i]`` (a
component recording both), an input bound ``|tau_sd[i]| <= u_M[i]`` (a component with
that output and parameter), and every warning an FMU logged during the run, counted.
"""
from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["WarningTally", "broken_constraints", "EXIT_STRICT"]

#: ``ftcosim run --strict`` (or ``[experiment] strict = true``) exits with this code when
#: a constraint broke (the run itself completed).
EXIT_STRICT = 3

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_TIME = re.compile(r"\bt = ([-+]?\d+\.?\d*(?:[eE][-+]?\d+)?)")


@dataclass
class _Seen:
    logger: str
    first: str
    count: int = 0
    times: list[float] = field(default_factory=list)


class WarningTally(logging.Handler):
    """Counts log records of warning level or above per logger and message pattern (the
    message with its numbers left out), and names them all in :meth:`lines`.

    Added to the ``ftcosim.fmu`` logger (:meth:`attach`), it sees every FMU's warnings
    before the handlers of the root logger do; :meth:`first_only`, a filter on those,
    lets the first record of each pattern pass and holds back the repeats.
    """

    def __init__(self, logger: str = "ftcosim.fmu") -> None:
        super().__init__(logging.WARNING)
        self.prefix = logger + "."
        self.seen: dict[tuple[str, str], _Seen] = {}

    @staticmethod
    def _key(record: logging.LogRecord) -> tuple[str, str]:
        return record.name, _NUMBER.sub("#", record.getMessage())

    def emit(self, record: logging.LogRecord) -> None:
        if not record.name.startswith(self.prefix):
            return
        text = record.getMessage()
        entry = self.seen.setdefault(self._key(record), _Seen(record.name, text))
        entry.count += 1
        t = _TIME.search(text)
        if t:
            entry.times.append(float(t[1]))

    def first_only(self, record: logging.LogRecord) -> bool:
        """A filter: False for the repeats of a pattern this tally has counted."""
        if record.levelno < logging.WARNING or not record.name.startswith(self.prefix):
            return True
        entry = self.seen.get(self._key(record))
        return entry is None or entry.count <= 1

    def attach(self) -> list[logging.Handler]:
        """Count from now on, and hold back repeats in the root logger's handlers;
        returns those handlers for :meth:`detach`."""
        logging.getLogger(self.prefix[:-1]).addHandler(self)
        handlers = list(logging.getLogger().handlers)
        for h in handlers:
            h.addFilter(self.first_only)
        return handlers

    def detach(self, handlers: list[logging.Handler]) -> None:
        logging.getLogger(self.prefix[:-1]).removeHandler(self)
        for h in handlers:
            h.removeFilter(self.first_only)

    def lines(self) -> list[str]:
        out = []
        for entry in self.seen.values():
            comp = entry.logger[len(self.prefix):]
            when = ""
            if entry.times:
                lo, hi = min(entry.times), max(entry.times)
                when = f" at t = {lo:.6g} s" if lo == hi else f" at t = {lo:.6g} .. {hi:.6g} s"
            times = "once" if entry.count == 1 else f"{entry.count} times"
            first = re.sub(r"^\[\w+\]\s*", "", entry.first)
            out.append(f"{comp}: FMU warning, {times}{when}: {first}")
        return out


def _joints(names: set[str], comp: str, var: str) -> list[int]:
    found = []
    i = 1
    while f"{comp}.{var}[{i}]" in names:
        found.append(i)
        i += 1
    return found


def _span(t: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(first time, total time) where ``mask`` holds, time summed over the recorded grid."""
    first = float(t[np.argmax(mask)])
    dt = np.diff(t, append=t[-1])
    return first, float(np.sum(dt[mask]))


def _output_constraints(data: Any, names: set[str], comps: set[str],
                        units: Mapping[str, str]) -> list[str]:
    t = np.asarray(data["time"], float)
    out = []
    for comp in sorted(comps):
        for i in _joints(names, comp, "e1"):
            if f"{comp}.b1[{i}]" not in names:
                continue
            e = np.abs(np.asarray(data[f"{comp}.e1[{i}]"], float))
            b = np.asarray(data[f"{comp}.b1[{i}]"], float)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = e / b
            broken = ~(ratio < 1.0)  # NaN counts as broken
            if not broken.any():
                continue
            first, total = _span(t, broken)
            k = int(np.nanargmax(e)) if np.isfinite(e).any() else int(np.argmax(broken))
            unit = units.get(f"{comp}.e1[{i}]")
            unit = f" {unit}" if unit and unit not in ("-", "1") else ""
            out.append(f"{comp}: output constraint |e1[{i}]| < b1[{i}] broken from "
                       f"t = {first:.6g} s ({total:.3g} s of {t[-1] - t[0]:.6g} s); max "
                       f"|e1[{i}]| = {e[k]:.4g}{unit} at t = {t[k]:.6g} s, {ratio[k]:.3g} "
                       f"times b1 = {b[k]:.3g}{unit}")
    return out


def _input_bounds(data: Any, names: set[str], limits: Mapping[str, float]) -> list[str]:
    t = np.asarray(data["time"], float)
    out = []
    for column, u_m in sorted(limits.items()):
        if column not in names:
            continue
        tau = np.abs(np.asarray(data[column], float))
        broken = tau > u_m
        if not broken.any():
            continue
        first, total = _span(t, broken)
        k = int(np.argmax(tau))
        comp, _, var = column.partition(".")
        out.append(f"{comp}: input bound |{var}| <= u_M = {u_m:.4g} broken from "
                   f"t = {first:.6g} s ({total:.3g} s); max {tau[k]:.4g} at t = {t[k]:.6g} s")
    return out


def torque_limits(settings: Mapping[str, Mapping[str, Any]],
                  starts: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """``{"comp.tau_sd[i]": u_M[i]}`` for every component with a ``u_M[i]`` parameter:
    the scenario's value (``settings``), else the FMU's start (``starts``)."""
    out: dict[str, float] = {}
    for comp, values in starts.items():
        own = settings.get(comp, {})
        for name, start in values.items():
            m = re.fullmatch(r"u_M\[(\d+)\]", name)
            if m:
                value = own.get(name, start)
                try:
                    out[f"{comp}.tau_sd[{m[1]}]"] = float(value)
                except (TypeError, ValueError):
                    continue
    return out


def broken_constraints(data: Any, limits: Mapping[str, float] | None = None,
                       tally: WarningTally | None = None,
                       units: Mapping[str, str] | None = None) -> list[str]:
    """One line per broken constraint of a run's ``data`` (a structured array or a
    mapping of columns with ``time``), then one per FMU warning pattern of ``tally``;
    ``units`` ({column: unit}) label the values."""
    lines: list[str] = []
    if data is not None and len(data["time"]):
        names = set(data.dtype.names if hasattr(data, "dtype") else data)
        comps = {n.partition(".")[0] for n in names if "." in n}
        lines += _output_constraints(data, names, comps, units or {})
        lines += _input_bounds(data, names, limits or {})
    if tally is not None:
        lines += tally.lines()
    return lines
