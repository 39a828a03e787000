"""Tuning and calibration over co-simulations of a set of cases (``ftcosim tune``)."""
from ftcosim.tuning.spec import TuningError, load_tuning
from ftcosim.tuning.tune import TuneSummary, run_tuning

__all__ = ["TuningError", "TuneSummary", "load_tuning", "run_tuning"]
