"""Schema of the keys that guard a run against FMUs that crash or hang (docs/scenarios.md,
"Crashing and hanging FMUs"): ``[experiment] call_timeout`` and ``run_timeout``, and a
component's ``process`` and ``call_timeout``.

Called by :mod:`ftcosim.master.scenario` with its schema checker (as ``stepspec`` is), so
these problems are reported with all the others.
"""
from __future__ import annotations

import math
from typing import Any, Protocol

__all__ = ["COMPONENT_KEYS", "EXPERIMENT_KEYS", "PROCESSES", "component_keys",
           "experiment_keys"]

EXPERIMENT_KEYS = {"call_timeout", "run_timeout"}
COMPONENT_KEYS = {"process", "call_timeout"}
#: ``same``: the FMU is loaded into the master's process (default); ``separate``: into a
#: child process of its own (ftcosim.master.isolate).
PROCESSES = ("same", "separate")


class _Checker(Protocol):
    def add(self, message: str) -> None: ...


def _seconds(c: _Checker, table: dict[str, Any], key: str, where: str) -> float | None:
    value = table.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        c.add(f"{where} {key} = {value!r} must be a number of seconds > 0")
        return None
    return float(value)


def experiment_keys(c: _Checker, table: dict[str, Any]) -> dict[str, Any]:
    """``call_timeout`` and ``run_timeout`` of ExperimentSpec from ``[experiment]``."""
    return {"call_timeout": _seconds(c, table, "call_timeout", "[experiment]"),
            "run_timeout": _seconds(c, table, "run_timeout", "[experiment]")}


def component_keys(c: _Checker, spec: dict[str, Any], where: str) -> dict[str, Any]:
    """``process`` and ``call_timeout`` of ComponentSpec from ``[components.X]``."""
    process = spec.get("process", "same")
    if process not in PROCESSES:
        c.add(f"{where} process = {process!r} unknown; allowed: {', '.join(PROCESSES)}")
        process = "same"
    return {"process": process, "call_timeout": _seconds(c, spec, "call_timeout", where)}
