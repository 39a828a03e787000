"""Schema of the Model Exchange keys: ``[experiment] interface`` and the ``me_*`` solver
keys, and a component's ``interface`` (docs/scenarios.md, "Model Exchange").

Called by :mod:`ftcosim.master.scenario` with its schema checker, so that these problems
are reported with all the others; this module imports nothing of the scenario layer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["COMPONENT_KEYS", "EXPERIMENT_KEYS", "INTERFACES", "MeSettings", "SOLVERS",
           "component_keys", "experiment_keys"]

#: ``interface = "cs"`` runs an FMU's Co-Simulation interface, ``"me"`` its Model Exchange
#: interface, integrated by the master (unset: CS if the FMU has it, else ME).
INTERFACES = ("cs", "me")
#: SUNDIALS CVode (through fmpy's bindings) and scipy's ``solve_ivp`` methods.
SOLVERS = ("cvode-bdf", "cvode-adams", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
EXPERIMENT_KEYS = {"interface", "me_solver", "me_rtol", "me_atol", "me_max_step"}
COMPONENT_KEYS = {"interface"}


@dataclass(frozen=True)
class MeSettings:
    """How the master integrates the Model Exchange components of a scenario."""

    interface: str | None = None
    """``[experiment] interface``: every component's interface (None: each its own)."""
    solver: str = "cvode-bdf"
    rtol: float = 1e-6
    atol: float = 1e-8
    """Absolute tolerance of a state of nominal 1 (scaled by each state's nominal)."""
    max_step: float = math.inf


class _Checker(Protocol):
    def add(self, message: str) -> None: ...


def _interface(c: _Checker, value: Any, where: str) -> str | None:
    if value not in INTERFACES:
        c.add(f"{where} interface = {value!r} unknown; allowed: {', '.join(INTERFACES)}")
        return None
    return str(value)


def _positive(c: _Checker, table: dict[str, Any], key: str, default: float) -> float:
    value = table.get(key, default)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or math.isnan(value) or value <= 0 or (key != "me_max_step"
                                                          and math.isinf(value)):
        c.add(f"[experiment] {key} = {value!r} must be a number > 0")
        return default
    return float(value)


def experiment_keys(c: _Checker, table: dict[str, Any]) -> MeSettings:
    """The Model Exchange settings of ``[experiment]``."""
    interface = _interface(c, table["interface"], "[experiment]") \
        if "interface" in table else None
    solver = table.get("me_solver", MeSettings.solver)
    if solver not in SOLVERS:
        c.add(f"[experiment] me_solver = {solver!r} unknown; allowed: {', '.join(SOLVERS)}")
        solver = MeSettings.solver
    return MeSettings(interface, str(solver), _positive(c, table, "me_rtol", MeSettings.rtol),
                      _positive(c, table, "me_atol", MeSettings.atol),
                      _positive(c, table, "me_max_step", MeSettings.max_step))


def component_keys(c: _Checker, spec: dict[str, Any], where: str) -> dict[str, Any]:
    """The Model Exchange field of ComponentSpec from ``[components.NAME]``."""
    if "interface" not in spec:
        return {}
    return {"interface": _interface(c, spec["interface"], where)}
