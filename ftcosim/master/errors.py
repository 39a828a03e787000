"""Exception hierarchy of the master: small, over builtins, so callers can catch broadly."""
from __future__ import annotations

__all__ = ["FtcosimError", "ScenarioError", "SimulationError"]


class FtcosimError(Exception):
    """Base class of every error the master raises on purpose."""


class ScenarioError(FtcosimError, ValueError):
    """A scenario (or an FMU it names) is invalid; ``problems`` lists every problem found.

    Validation collects all problems before raising, so one run of ``ftcosim check`` shows
    everything that needs fixing.
    """

    def __init__(self, problems: list[str] | str):
        self.problems: list[str] = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class SimulationError(FtcosimError, RuntimeError):
    """A component failed during initialisation or stepping.

    ``result`` holds the results up to the last good communication point (may be ``None``
    if the failure happened before the first point was recorded).
    """

    def __init__(self, message: str, *, component: str | None = None,
                 time: float | None = None, status: str | None = None,
                 log: list[str] | None = None):
        self.component = component
        self.time = time
        self.status = status
        self.log: list[str] = list(log or [])
        self.result = None
        super().__init__(message)
