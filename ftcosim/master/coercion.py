"""A scenario's value for an FMU variable: converted for its type, checked against min/max."""
from __future__ import annotations

import math
from typing import Any

from fmpy.model_description import ScalarVariable

__all__ = ["INT32", "coerce", "range_problem"]

#: FMI 2 Integer (and FMI 3 Int32, which the master calls Integer) is a C int: a value
#: past it would be truncated silently by ctypes.
INT32 = (-(2**31), 2**31 - 1)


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
