"""What a run's JSON says: its set-up, how it went, and how it ended (the final status).

:func:`finish_run` is every run's last act, also of one that failed, was interrupted or
is ended by the watchdog: the last good step to the files, the last rows, the JSON.
"""
from __future__ import annotations

import platform
import time
from typing import Any

from ftcosim.master.rawfile import ResultWriteError
from ftcosim.master.results import StatusFile
from ftcosim.master.sampling import Recorder
from ftcosim.master.specs import Scenario
from ftcosim.master.stepcontrol import ControlledStepper
from ftcosim.master.stepper import Stepper
from ftcosim.master.wiring import Wiring

__all__ = ["finish_run", "run_meta", "run_statistics"]


def _version(dist: str) -> str:
    from importlib import metadata  # imported when a run starts, not with the package

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


def run_meta(scenario: Scenario, wiring: Wiring, stepper: Stepper | None) -> dict[str, Any]:
    """The JSON's set-up part: scenario, tool versions, FMUs, algorithm, step order."""
    from ftcosim._version import __version__

    fmus = {}
    for name, md in wiring.models.items():
        fmus[name] = {
            "path": str(scenario.components[name].fmu),
            "modelName": md.modelName,
            "guid": md.guid,
            "fmiVersion": md.fmiVersion,
            "generationTool": md.generationTool,
            "generationDateAndTime": md.generationDateAndTime,
            "version": getattr(md, "version", None),
        }
    return {
        "scenario_file": str(scenario.path),
        "scenario": scenario.resolved,
        "tool": {"ftcosim": __version__, "fmpy": _version("fmpy"),
                 "python": platform.python_version(), "platform": platform.platform()},
        "fmus": fmus,
        "algorithm": scenario.experiment.algorithm,
        "step_order": [n.name for n in stepper.system.order] if stepper else [],
        "warnings": wiring.warnings,
    }


def finish_run(stepper: Stepper, recorder: Recorder, status_file: StatusFile | None,
               meta: dict[str, Any], wall: float, status: str, error: Exception | None,
               write_error: ResultWriteError | None) -> ResultWriteError | None:
    """A failed run's last good step to the files, the last rows, then the final JSON.

    Returns the write error that made (or left) the results incomplete, if any; the
    JSON then says ``failed`` and names the file.
    """
    if status != "completed" and write_error is None:
        recorder.commit_pending()
    if write_error is None:
        try:
            recorder.close()
        except ResultWriteError as exc:
            write_error = exc
    if write_error is not None:
        recorder.abort()
    meta.update(run_statistics(stepper, recorder, wall))
    for attempt in range(2):
        if write_error is not None and status != "interrupted":
            status = "failed"
        meta["status"] = status
        if status == "interrupted":
            meta["error"] = f"interrupted at t = {stepper.time(stepper.k):.9g} s"
        elif error is not None:
            meta["error"] = str(error)
        elif write_error is not None:
            meta["error"] = f"writing results failed: {write_error}"
        if status_file is None:
            break
        try:
            status_file.finalise(meta)
            break
        except ResultWriteError as exc:
            if write_error is not None or attempt:
                break  # already failed for the files: the JSON is written as far as it goes
            write_error = exc  # the JSON failed on its own: say so in it, once more
    return write_error


def run_statistics(stepper: Stepper, recorder: Recorder, wall: float) -> dict[str, Any]:
    """What the JSON says of how the run went: time, steps, and each mechanism's figures."""
    exp = stepper.system.wiring.scenario.experiment
    out: dict[str, Any] = dict(
        wall_time_s=time.perf_counter() - wall, steps=stepper.k, n_steps=stepper.n_steps,
        stop_time_reached=stepper.time(stepper.k) if recorder.n else exp.start)
    if isinstance(stepper, ControlledStepper):
        out["step_control"] = stepper.step_statistics()
    if stepper.pacer is not None:
        out["real_time"] = stepper.pacer.statistics()
    groups = {n.name: n.slave.statistics() for n in stepper.system.nodes
              if hasattr(n.slave, "me_group_statistics")}
    if groups:  # Model Exchange groups: solver, states, events, RHS evaluations
        out["model_exchange"] = groups
    return out
