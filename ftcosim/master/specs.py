"""The resolved scenario: :class:`Scenario` and the specs of its tables (paths absolute)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ftcosim.master import mespec as _me

__all__ = ["ComponentSpec", "ConnectionSpec", "EventSpec", "ExperimentSpec", "RecordSpec",
           "Scenario", "Setting", "SignalSpec"]

#: A component's settings as ``(table, name)``: table is "parameters" or "start".
Setting = tuple[str, str]


@dataclass(frozen=True)
class ComponentSpec:
    name: str
    fmu: Path
    parameters: dict[str, Any] = field(default_factory=dict)
    start: dict[str, Any] = field(default_factory=dict)
    droppable: frozenset[Setting] = frozenset()
    """Settings made for the FMU this component's FMU replaced (inherited through
    ``extends`` across a change of ``fmu``, or from before ``--fmu``): the wiring check
    drops those the new FMU lacks, with one warning, instead of refusing them."""
    replaces: str | None = None
    """File name of the FMU that ``droppable`` was written for (for the warning)."""
    period: float | None = None
    """Own communication period (a multiple of the step); None: every step."""
    extrapolation: dict[str, int] = field(default_factory=dict)
    """Input name (vector shorthand allowed) -> extrapolation order, over the experiment's."""
    interface: str | None = None
    """``interface = "cs" | "me"``; None: the experiment's, else the FMU's own."""
    process: str = "same"
    """``separate``: the FMU runs in a child process of its own (ftcosim.master.isolate)."""
    call_timeout: float | None = None
    """Seconds one FMI call of this component may take (over the experiment's)."""


@dataclass(frozen=True)
class ConnectionSpec:
    """``source`` (an output) drives ``destination`` (an input); either may be a vector name."""

    source: str
    destination: str


@dataclass(frozen=True)
class SignalSpec:
    target: str
    kind: str
    params: dict[str, Any]


@dataclass(frozen=True)
class EventSpec:
    """From ``start`` (inclusive) to ``stop`` (exclusive) ``action`` is applied to ``target``."""

    target: str
    action: str
    value: float
    start: float
    stop: float


@dataclass(frozen=True)
class RecordSpec:
    variables: list[str] | None = None
    every: int = 1
    format: tuple[str, ...] = ("csv",)
    interval: float | None = None
    """``[record] interval`` in seconds, as given (``every`` is made from it)."""


@dataclass(frozen=True)
class ExperimentSpec:
    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    fmus: str = "native"
    extrapolation: int = 0
    step_control: str = "fixed"
    atol: float = 1e-4
    rtol: float = 1e-3
    min_step: float | None = None
    max_step: float | None = None
    event_times: tuple[float, ...] = ()
    strict: bool = False
    """A broken constraint fails the run (``ftcosim run --strict``, exit 3)."""
    model_exchange: _me.MeSettings = field(default_factory=_me.MeSettings)
    """``[experiment] interface`` and the ``me_*`` solver keys."""
    call_timeout: float | None = None
    """Seconds one FMI call may take; None: no limit (ftcosim.master.watchdog)."""
    run_timeout: float | None = None
    """Seconds of wall time the whole run may take; None: no limit."""


@dataclass
class Scenario:
    path: Path
    experiment: ExperimentSpec
    components: dict[str, ComponentSpec]
    connections: list[ConnectionSpec]
    signals: list[SignalSpec]
    events: list[EventSpec]
    record: RecordSpec
    resolved: dict[str, Any]
    """The merged TOML document (after ``extends`` and overrides), with absolute paths."""
    unusable: frozenset[str] = frozenset()
    """Components declared but left out for schema problems (only in the partial scenario
    of a ScenarioError): the wiring check passes over references to them in silence."""

    @property
    def label(self) -> str:
        return self.path.name
