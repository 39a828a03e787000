"""Schema of the step-control keys: ``[experiment]`` extrapolation and adaptive steps, and
a component's ``period`` and ``extrapolation`` (docs/scenarios.md, "Step control,
extrapolation and rates").

Called by :mod:`ftcosim.master.scenario` with its schema checker, so that these problems
are reported with all the others; this module imports nothing of the scenario layer.
"""
from __future__ import annotations

import math
from typing import Any, Protocol

__all__ = ["COMPONENT_KEYS", "EXPERIMENT_KEYS", "STEP_CONTROLS", "component_keys",
           "cross_check", "experiment_keys", "multiple"]

STEP_CONTROLS = ("fixed", "adaptive")
EXPERIMENT_KEYS = {"extrapolation", "step_control", "atol", "rtol", "min_step", "max_step",
                   "event_times"}
COMPONENT_KEYS = {"period", "extrapolation"}
#: Adaptive defaults relative to ``step``: min_step = step / 64, max_step = 16 step.
MIN_RATIO, MAX_RATIO = 64, 16
ORDERS = (0, 1, 2)


class _Checker(Protocol):
    def add(self, message: str) -> None: ...


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def multiple(ratio: float) -> int | None:
    """``ratio`` as an integer >= 1 if it is one (to 1e-9 relative), else None."""
    if not ratio >= 1.0 or not math.isfinite(ratio):
        return None
    n = round(ratio)
    return n if abs(ratio - n) <= 1e-9 * ratio else None


def _order(c: _Checker, value: Any, where: str) -> int:
    if isinstance(value, bool) or value not in ORDERS:
        c.add(f"{where} = {value!r} must be 0, 1 or 2 (polynomial order)")
        return 0
    return int(value)


def experiment_keys(c: _Checker, table: dict[str, Any], step: float) -> dict[str, Any]:
    """The step-control fields of ExperimentSpec from ``[experiment]``."""
    order = _order(c, table.get("extrapolation", 0), "[experiment] extrapolation")
    control = table.get("step_control", "fixed")
    if control not in STEP_CONTROLS:
        c.add(f"[experiment] step_control = {control!r} unknown; allowed: "
              f"{', '.join(STEP_CONTROLS)}")
        control = "fixed"
    out: dict[str, Any] = {"extrapolation": order, "step_control": control}
    adaptive_only = [k for k in ("atol", "rtol", "min_step", "max_step") if k in table]
    if control == "fixed" and adaptive_only:
        c.add(f"[experiment] {', '.join(adaptive_only)} only apply with step_control = "
              "\"adaptive\"")
    for key, default in (("atol", 1e-4), ("rtol", 1e-3)):
        value = table.get(key, default)
        if not _number(value):
            c.add(f"[experiment] {key} = {value!r} must be a finite number")
            value = default
        elif key == "atol" and value <= 0:
            c.add(f"[experiment] atol = {value!r} must be > 0")
            value = default
        elif key == "rtol" and value < 0:
            c.add(f"[experiment] rtol = {value!r} must be >= 0")
            value = default
        out[key] = float(value)
    good_step = step > 0 and math.isfinite(step)
    lo = table.get("min_step", step / MIN_RATIO if good_step else None)
    hi = table.get("max_step", step * MAX_RATIO if good_step else None)
    if control == "adaptive" and good_step:
        ok = True
        for key, value in (("min_step", lo), ("max_step", hi)):
            if not _number(value) or value <= 0:
                c.add(f"[experiment] {key} = {value!r} must be a number > 0")
                ok = False
        if ok:
            if multiple(step / lo) is None:
                c.add(f"[experiment] min_step = {lo!r}: step / min_step = {step / lo:.9g} "
                      f"must be an integer (e.g. min_step = {step / MIN_RATIO!r})")
                ok = False
            elif multiple(hi / lo) is None or hi < step:
                c.add(f"[experiment] max_step = {hi!r}: max_step / min_step = "
                      f"{hi / lo:.9g} must be an integer and max_step >= step = {step!r}")
        out["min_step"], out["max_step"] = (float(lo), float(hi)) if ok else (None, None)
    times = table.get("event_times", [])
    if not (isinstance(times, list) and all(_number(t) for t in times)):
        c.add(f"[experiment] event_times = {times!r} must be a list of finite times [s]")
        times = []
    out["event_times"] = tuple(sorted(float(t) for t in times))
    return out


def component_keys(c: _Checker, spec: dict[str, Any], where: str) -> dict[str, Any]:
    """The step-control fields of ComponentSpec from ``[components.NAME]``."""
    out: dict[str, Any] = {}
    if "period" in spec:
        period = spec["period"]
        if not _number(period) or period <= 0:
            c.add(f"{where} period = {period!r} must be a number > 0 [s]")
        else:
            out["period"] = float(period)
    if "extrapolation" in spec:
        table = spec["extrapolation"]
        if not isinstance(table, dict):
            c.add(f"{where} extrapolation must be a table input = order "
                  "(e.g. { v = 1 })")
        else:
            out["extrapolation"] = {str(k): _order(c, v, f"{where} extrapolation.{k}")
                                    for k, v in table.items()}
    return out


def _drives(destination: str, comp: str, key: str) -> bool:
    """A connection ``destination`` (vector shorthand allowed) drives ``comp.key``."""
    d_comp, _, var = destination.partition(".")
    return d_comp == comp and (var == key or var.startswith(key + "[")
                               or key.startswith(var + "["))


def cross_check(c: _Checker, experiment: Any, components: dict[str, Any],
                connections: Any = ()) -> None:
    """Rules joining the experiment, the components and the connections: periods on the
    step grid, extrapolated inputs driven by a connection (by name; the wiring check
    resolves them against the FMUs)."""
    destinations = [conn.destination for conn in connections]
    for name, spec in components.items():
        for key in getattr(spec, "extrapolation", {}):
            if not any(_drives(d, name, key) for d in destinations):
                c.add(f"[components.{name}] extrapolation.{key}: no connection drives "
                      f"'{name}.{key}'")
        period = getattr(spec, "period", None)
        if period is None:
            continue
        where = f"[components.{name}] period = {period!r}"
        if experiment.step_control == "adaptive":
            c.add(f"{where}: component periods need step_control = \"fixed\"")
            continue
        ratio = period / experiment.step
        if not (experiment.step > 0 and abs(ratio - round(ratio)) <= 1e-9 * ratio
                and round(ratio) >= 1):
            c.add(f"{where} must be an integer multiple of [experiment] step = "
                  f"{experiment.step!r} (ratio {ratio:.9g})")
