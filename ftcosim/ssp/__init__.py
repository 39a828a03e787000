"""SSP 1.0 archives: export a scenario (``export``) and load one as a scenario (``load``)."""
from ftcosim.ssp.export import export_ssp, load_ssp

__all__ = ["export_ssp", "load_ssp"]
