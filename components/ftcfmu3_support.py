"""FMI 3.0 twin of ``ftcfmu_support``: the same ``InterfaceSlave`` API over pythonfmu3.

A component wrapper written for ``ftcfmu_support`` (values dict, ``step``,
``update_outputs``, ``check``, ``extra_state``) runs unchanged on top of this class; the
FMI 3 build (``ftcosim.fmubuild.build3``) only rewrites its import line. The behaviour lives in
``ftcfmu_core`` (shared with the FMI 2 layer); this module only registers the variables
with pythonfmu3. It has its own name because FMI 2 and FMI 3 FMUs may share one process
and so one ``sys.modules``.
"""
from __future__ import annotations

from typing import Any

from ftcfmu_core import SlaveCore, StepFailure, rk4_steps, substeps
from pythonfmu3 import (
    Boolean,
    DefaultExperiment,
    Enumeration,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Status,
    Fmi3Variability,
    Int32,
    String,
)

__all__ = ["InterfaceSlave", "StepFailure", "rk4_steps", "substeps", "Fmi2Status",
           "Fmi3Slave", "Fmi3Status"]

# Wrappers log with ``Fmi2Status.warning`` etc.; the member names are the same in FMI 3.
Fmi2Status = Fmi3Status


class _Enumeration(Enumeration):
    """pythonfmu3 0.3.4's ``Enumeration`` is not ``Arrayable``: its ``get_int64`` and
    ``set_int64`` read ``dimensions`` and call ``size()``, which it lacks (AttributeError on
    every access). A scalar enumeration has no dimensions and size 1."""

    dimensions: list = []

    def size(self, _vars: Any) -> int:
        return 1


# FMI 2 Integer is 32 bit; an FMI 2 Enumeration is an FMI 3 Enumeration (Int64 access).
_FMI_TYPES: dict[str, type] = {"Real": Float64, "Integer": Int32, "Enumeration": _Enumeration,
                               "Boolean": Boolean, "String": String}




class InterfaceSlave(SlaveCore, Fmi3Slave):
    """An ``Fmi3Slave`` whose variables come from ``interface.VARIABLES`` (see SlaveCore).

    Value reference 0 is the independent variable ``time``; the table's rows follow in
    order.
    """

    STATUS = Fmi3Status

    def __init__(self, **kwargs: Any) -> None:
        Fmi3Slave.__init__(self, **kwargs)
        exp = self._init_core(self.interface)
        self.default_experiment = DefaultExperiment(
            start_time=exp["start"], stop_time=exp["stop"], step_size=exp["step"])
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=lambda: self.time), nested=False)
        for row in self.interface.VARIABLES:
            getter, setter = self._accessors(row)
            kwargs = {"declared_type": row["declared_type"]} \
                if row["type"] == "Enumeration" else {}
            self.register_variable(_FMI_TYPES[row["type"]](
                row["name"], causality=Fmi3Causality[row["causality"]],
                variability=Fmi3Variability[row["variability"]],
                description=row.get("description"), getter=getter, setter=setter, **kwargs),
                nested=False)

    # pythonfmu3 passes only the start time (FMI 3 has no fmi3SetupExperiment).
    def setup_experiment(self, start_time: float, *_: Any) -> None:
        self.time = float(start_time)
