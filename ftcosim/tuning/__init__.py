"""Tuning and calibration over co-simulations of a set of cases (``ftcosim tune``).

``run_tuning`` and ``TuneSummary`` are loaded on first use: they bring scipy's
optimisers, which the command line must not import until ``tune`` runs.
"""
from typing import Any

from ftcosim.tuning.spec import TuningError, load_tuning

__all__ = ["TuningError", "TuneSummary", "load_tuning", "run_tuning"]


def __getattr__(name: str) -> Any:
    if name in ("TuneSummary", "run_tuning"):
        from ftcosim.tuning import tune

        return getattr(tune, name)
    raise AttributeError(f"module 'ftcosim.tuning' has no attribute {name!r}")
