"""The one line a failed or stopped run ends with, and what results it names as kept.

An FMI call that failed, a NaN/Inf, a component whose process was lost, a run_timeout:
each becomes one :class:`SimulationError` whose message names the component, the time
and, for a lost component or a timeout, the results kept and where.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ftcosim.master.errors import SimulationError
from ftcosim.master.interrupts import Interrupted, StopFlag
from ftcosim.master.sampling import Recorder
from ftcosim.master.slaves import FmiCallFailed
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import NonFinite

__all__ = ["LOST_KINDS", "kept_files", "name_kept", "simulation_error", "stopped_between_calls"]


#: SimulationError.status of a component whose process ended (isolate.ComponentLost.kind)
#: or of a run ended by its run_timeout.
LOST_KINDS = ("crashed", "call_timeout", "run_timeout")


def kept_files(recorder: Recorder, paths: dict[str, Path]) -> str:
    """``; results up to t = ... s in <files>`` (or that none were kept)."""
    t = recorder.last_point_time()
    files = ", ".join(str(p) for p in paths.values())
    if t != t:  # NaN: no point was completed
        return "; no results" + (f" in {files}" if files else "")
    return f"; results up to t = {t:.9g} s" + (f" in {files}" if files else "")


def name_kept(error: SimulationError | None, recorder: Recorder,
              paths: dict[str, Path]) -> None:
    """The one line of a lost component or timed-out run names what is kept, and where."""
    if error is None or error.status not in LOST_KINDS:
        return
    error.args = (str(error) + kept_files(recorder, paths),)
    error.files_named = True  # type: ignore[attr-defined]


def stopped_between_calls(exc: Interrupted, guard: Any, stepper: Stepper,
                          flag: StopFlag) -> tuple[Interrupted | None, SimulationError | None]:
    """A stop at a step boundary: an interruption, or the run_timeout passed between calls."""
    if guard.timed_out:
        t = stepper.time(stepper.k)
        flag.signum = 0
        return None, SimulationError(f"the run did not end within {guard.timed_out}; "
                                     f"stopped at t = {t:.9g} s", time=t, status="run_timeout")
    if exc.time is None and exc.during is not None and stepper.recorder.n:
        exc.time = stepper.recorder.last_point_time()
    return exc, None


def _one_line(lines: list[str]) -> str:
    # Python tracebacks arrive as multi-line log messages; the error must stay one line.
    return " | ".join(" ".join(line.split()) for line in lines)


def simulation_error(exc: Exception, stepper: Stepper) -> SimulationError:
    """The one-line error of an FMI call that failed, a NaN/Inf or a lost component."""
    initialised = stepper.recorder.n > 0
    t = stepper.time(stepper.k)
    when = f"t = {t:.9g} s" if initialised else "initialisation"
    from ftcosim.master.isolate import ComponentLost

    if isinstance(exc, ComponentLost):
        return SimulationError(exc.describe(None if exc.time is not None else when),
                               component=exc.component, time=exc.time if exc.time is not None
                               else t, status=exc.kind, log=exc.log)
    if isinstance(exc, FmiCallFailed):
        tail = _one_line(exc.log[-3:]) if exc.log else "no log messages"
        msg = (f"component '{exc.component}' failed at {when}: {exc.function} returned "
               f"{exc.status}; last log: {tail}")
        return SimulationError(msg, component=exc.component, time=t, status=exc.status,
                               log=exc.log, refused_setup=not initialised
                               and exc.status in ("Error", "Fatal"))
    assert isinstance(exc, NonFinite)
    tail = list(exc.node.slave.log_tail)
    msg = (f"component '{exc.node.name}' failed at {when}: non-finite value in "
           f"{', '.join(exc.names)}" + (f"; last log: {_one_line(tail[-3:])}" if tail else ""))
    # NaN/Inf before the first step: the FMU could not start from this set-up (the native
    # controller, for one, outputs NaN with a warning naming parameters it refuses).
    return SimulationError(msg, component=exc.node.name, time=t, status="NaN/Inf", log=tail,
                           refused_setup=not initialised)
