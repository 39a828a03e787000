"""ftcosim: a co-simulation master for FMI 2.0 and 3.0 Co-Simulation FMUs, built on fmpy.

``ftcosim.run(scenario_path, ...) -> Result`` runs a scenario file (see docs/scenarios.md);
``ftcosim.read_result(path)`` loads a result file (CSV, ``.npy`` or ``.npz``) back.
"""
from __future__ import annotations

import ftcosim.ssp  # noqa: F401  (registers the .ssp scenario loader)
from ftcosim._version import __version__
from ftcosim.master import (
    FtcosimError,
    Result,
    ResultWriteError,
    ScenarioError,
    SimulationError,
    check_scenario,
    load_scenario,
    read_result,
    run,
)

__all__ = ["FtcosimError", "Result", "ResultWriteError", "ScenarioError", "SimulationError",
           "__version__", "check_scenario", "load_scenario", "read_result", "run"]
