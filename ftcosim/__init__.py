"""ftcosim: a co-simulation master for FMI 2.0 Co-Simulation FMUs, built on fmpy.

``ftcosim.run(scenario_path, ...) -> Result`` runs a scenario file (see docs/scenarios.md).
"""
from __future__ import annotations

from ftcosim.master.errors import FtcosimError, ScenarioError, SimulationError
from ftcosim.master.recorder import Result
from ftcosim.master.runner import check_scenario, run
from ftcosim.master.scenario import load_scenario

__version__ = "0.1.0"

__all__ = ["FtcosimError", "Result", "ScenarioError", "SimulationError", "__version__",
           "check_scenario", "load_scenario", "run"]
