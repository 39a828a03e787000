"""The co-simulation master: scenario, wiring check, system, algorithms, recording.

It knows nothing of the paper, campaigns, SSP or the command line (tests/test_architecture.py
keeps it so). What other layers may use of it is exported here; its modules are internals.
"""
from ftcosim.master.errors import FtcosimError, ScenarioError, SimulationError
from ftcosim.master.fmu_scenario import load_fmu
from ftcosim.master.interrupts import Interrupted
from ftcosim.master.overrides import parse_sets, parse_value
from ftcosim.master.process_exit import end_worker, exit_code
from ftcosim.master.rawfile import ResultWriteError
from ftcosim.master.results import Result, read_csv, read_result
from ftcosim.master.runner import check_scenario, run
from ftcosim.master.scenario import load_scenario
from ftcosim.master.scenariofile import register_loader
from ftcosim.master.schema import SchemaChecker

__all__ = ["FtcosimError", "Interrupted", "Result", "ResultWriteError", "ScenarioError",
           "SchemaChecker", "SimulationError", "check_scenario", "end_worker", "exit_code",
           "load_scenario", "parse_sets", "parse_value", "read_csv", "read_result",
           "register_loader", "run"]

register_loader(".fmu", load_fmu)  # ftcosim run X.fmu: the FMU alone, as fmpy simulate
