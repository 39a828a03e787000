"""What a run of a Table 2 case gives the analysis: its signals and its saturation bounds."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftcosim.master import read_csv

__all__ = ["COLUMNS", "U_M", "CaseRun", "case_data", "run_u_m"]

#: Result columns the analysis reads, by instance name in the paper scenarios.
COLUMNS = {
    "q1": "plant.q[1]", "q2": "plant.q[2]",
    "yd1": "reference.yd[1]", "yd2": "reference.yd[2]",
    "e11": "controller.e1[1]", "e12": "controller.e1[2]",
    "b11": "controller.b1[1]", "b12": "controller.b1[2]",
    "tau_sd1": "actuator.tau_sd[1]", "tau_sd2": "actuator.tau_sd[2]",
    "v1": "controller.v[1]", "v2": "controller.v[2]",
    "norm_W": "controller.norm_W", "norm_Wtau": "controller.norm_Wtau",
}
#: Table 1's saturation bounds: the default when a run names none (see :func:`run_u_m`).
U_M = (13.0, 10.0)


@dataclass(frozen=True)
class CaseRun:
    """What one worker process reports back."""

    mode: str
    stem: str
    status: str
    wall_s: float
    csv: str
    error: str | None = None
    data: dict[str, np.ndarray] | None = None  # the analysis signals (no CSV read-back)
    u_m: tuple[float, ...] = U_M  # the run's actuator saturation bounds


def run_u_m(meta: Mapping[str, Any]) -> tuple[float, ...]:
    """u_M_i of a run: its scenario's ``actuator`` parameters, else the FMU's start values."""
    from fmpy import read_model_description

    params = meta.get("scenario", {}).get("components", {}).get("actuator", {}).get(
        "parameters", {})
    starts: dict[str, Any] = {}
    path = meta.get("fmus", {}).get("actuator", {}).get("path")
    if path:
        starts = {v.name: v.start for v in read_model_description(path).modelVariables}
    out = []
    for i in range(1, len(U_M) + 1):
        value = params.get(f"u_M[{i}]")
        if value is None and "u_M" in params:  # vector shorthand: one value per element
            vector = params["u_M"]
            value = vector[i - 1] if isinstance(vector, list) else vector
        if value is None:
            value = starts.get(f"u_M[{i}]", U_M[i - 1])
        out.append(float(value))
    return tuple(out)


def _signals(data: np.ndarray) -> dict[str, np.ndarray]:
    names = set(data.dtype.names)
    out = {"t": data["time"].copy()}
    for key, col in COLUMNS.items():
        if col not in names:
            raise KeyError(f"column '{col}' missing (needed for {key})")
        out[key] = data[col].copy()
    return out


def case_data(csv_path: str | Path) -> dict[str, np.ndarray]:
    """The analysis signals of one run, read back from its CSV."""
    try:
        return _signals(read_csv(csv_path))
    except KeyError as exc:
        raise KeyError(f"{csv_path}: {exc.args[0]}") from None
