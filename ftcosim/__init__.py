"""ftcosim: a co-simulation master for FMI 2.0 and 3.0 Co-Simulation FMUs, built on fmpy.

``ftcosim.run(scenario_path, ...) -> Result`` runs a scenario file (see docs/scenarios.md);
``ftcosim.read_result(path)`` loads a result file (CSV, ``.npy`` or ``.npz``) back.

The names below are loaded on first use: importing the package itself costs nothing, so
the ``ftcosim`` command can take Ctrl-C from its first instruction (``ftcosim._entry``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ftcosim._version import __version__

__all__ = ["FtcosimError", "Interrupted", "Result", "ResultWriteError", "ScenarioError",
           "SimulationError", "__version__", "check_scenario", "load_scenario", "read_result",
           "run"]

if TYPE_CHECKING:
    from ftcosim.master import (
        FtcosimError,
        Interrupted,
        Result,
        ResultWriteError,
        ScenarioError,
        SimulationError,
        check_scenario,
        load_scenario,
        read_result,
        run,
    )


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module 'ftcosim' has no attribute {name!r}")
    import ftcosim.master as master
    import ftcosim.ssp  # noqa: F401  (registers the .ssp scenario loader)

    value = getattr(master, name)
    globals()[name] = value
    return value
