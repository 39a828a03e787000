"""Exception hierarchy of the master: small, over builtins, so callers can catch broadly."""
from __future__ import annotations

from typing import Any

__all__ = ["FtcosimError", "ScenarioError", "SimulationError"]


class FtcosimError(Exception):
    """Base class of every error the master raises on purpose."""


class ScenarioError(FtcosimError, ValueError):
    """A scenario (or an FMU it names) is invalid; ``problems`` lists every problem found.

    Validation collects all problems before raising, so one run of ``ftcosim check`` shows
    everything that needs fixing.
    """

    def __init__(self, problems: list[str] | str, *, partial: Any = None):
        self.problems: list[str] = [problems] if isinstance(problems, str) else list(problems)
        self.partial = partial
        """The scenario as far as it could be read despite the problems (its broken parts
        left out), so that the wiring check can report its own problems in the same pass;
        None when nothing usable was read."""
        super().__init__("\n".join(self.problems))


class SimulationError(FtcosimError, RuntimeError):
    """A component failed during initialisation or stepping.

    ``result`` holds the results up to the last good communication point (may be ``None``
    if the failure happened before the first point was recorded). ``refused_setup``: an
    FMU returned Error or Fatal, or non-finite outputs, before the first step
    (instantiation, parameters, initialisation): it refused the scenario's set-up, e.g. a
    parameter value its rules forbid that no modelDescription attribute can express;
    ``ftcosim`` exits 2 for it.
    """

    def __init__(self, message: str, *, component: str | None = None,
                 time: float | None = None, status: str | None = None,
                 log: list[str] | None = None, refused_setup: bool = False):
        self.component = component
        self.time = time
        self.status = status
        self.refused_setup = refused_setup
        self.log: list[str] = list(log or [])
        self.result = None
        super().__init__(message)
