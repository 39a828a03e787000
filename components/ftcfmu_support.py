"""FMI 2.0 glue shared by every component FMU: variables registered from an interface table.

Each component declares its interface once, as data, in ``<name>_interface.py``; the
wrapper subclasses :class:`InterfaceSlave` and only implements the model hooks of
``ftcfmu_core.SlaveCore``. The build bundles this file and ``ftcfmu_core.py`` into every
FMU under the same names, so they must stay byte-identical across FMUs that share a
process (they share ``sys.modules``).
"""
from __future__ import annotations

from typing import Any

from ftcfmu_core import SlaveCore, StepFailure, rk4_steps, substeps
from pythonfmu import Boolean, DefaultExperiment, Fmi2Slave, Integer, Real, String
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

__all__ = ["InterfaceSlave", "StepFailure", "rk4_steps", "substeps", "Fmi2Status"]

# pythonfmu has no Enumeration variable: it is registered as Integer (FMI 2 accesses
# enumerations with fmi2Get/SetInteger) and declared Enumeration by the build.
_FMI_TYPES: dict[str, type] = {"Real": Real, "Integer": Integer, "Enumeration": Integer,
                               "Boolean": Boolean, "String": String}


class InterfaceSlave(SlaveCore, Fmi2Slave):
    """An ``Fmi2Slave`` whose variables come from ``interface.VARIABLES`` (see SlaveCore)."""

    STATUS = Fmi2Status

    def __init__(self, **kwargs: Any) -> None:
        Fmi2Slave.__init__(self, **kwargs)
        exp = self._init_core(self.interface)
        self.default_experiment = DefaultExperiment(
            start_time=exp["start"], stop_time=exp["stop"], step_size=exp["step"])
        for row in self.interface.VARIABLES:
            getter, setter = self._accessors(row)
            self.register_variable(_FMI_TYPES[row["type"]](
                row["name"], causality=Fmi2Causality[row["causality"]],
                variability=Fmi2Variability[row["variability"]],
                description=row.get("description"), getter=getter, setter=setter),
                nested=False)

    def setup_experiment(self, start_time: float, stop_time: float | None,
                         tolerance: float | None) -> None:
        self.time = float(start_time)
