"""SSP 1.0 archives: export a scenario (``export``) and load one as a scenario (``load``).

Importing this package registers the ``.ssp`` loader with the master's
:func:`ftcosim.master.scenario.load_scenario` (the master itself knows nothing of SSP).
"""
from ftcosim.master.scenariofile import register_loader
from ftcosim.ssp.archive import NS
from ftcosim.ssp.export import export_ssp
from ftcosim.ssp.load import load_ssp

__all__ = ["NS", "export_ssp", "load_ssp"]

register_loader(".ssp", load_ssp)
