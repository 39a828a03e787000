"""The Python API: load, validate, run, record. ``ftcosim.run`` is :func:`run`."""
from __future__ import annotations

import logging
import platform
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from ftcosim.master.algorithms import Stepper
from ftcosim.master.errors import SimulationError
from ftcosim.master.recorder import Recorder, Result, write_csv, write_json
from ftcosim.master.scenario import Scenario, load_scenario
from ftcosim.master.slaves import FmiCallFailed
from ftcosim.master.system import NonFinite, build_system
from ftcosim.master.validate import Wiring, check

__all__ = ["run", "check_scenario", "run_wiring"]

log = logging.getLogger("ftcosim")


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


def check_scenario(path: str | Path, **overrides: Any) -> Wiring:
    """Load and validate a scenario without running it; raises ScenarioError."""
    scenario = load_scenario(path, **overrides)
    wiring = check(scenario)
    for w in wiring.warnings:
        log.warning("%s", w)
    return wiring


def _meta(scenario: Scenario, wiring: Wiring, stepper: Stepper | None) -> dict[str, Any]:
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


def run_wiring(wiring: Wiring, *, out: str | Path | None = None,
               progress: Callable[[int, int], None] | None = None) -> Result:
    """Run a validated scenario. On failure raises SimulationError with ``.result`` set."""
    scenario = wiring.scenario
    system = build_system(wiring)
    exp = scenario.experiment
    stepper = Stepper(system, Recorder(system, 0, 1), progress)
    stepper.recorder = Recorder(system, stepper.n_steps, scenario.record.every)
    stepper.recorder.sync = stepper.sync_inputs
    meta = _meta(scenario, wiring, stepper)
    wall = time.perf_counter()
    error: SimulationError | None = None
    try:
        stepper.initialise()
        stepper.advance()
        for node in system.nodes:
            stepper.current = node
            node.slave.terminate()
    except (FmiCallFailed, NonFinite) as exc:
        error = _simulation_error(exc, stepper)
    finally:
        system.free()
    wall = time.perf_counter() - wall
    status = "completed" if error is None else "failed"
    meta.update(wall_time_s=wall, status=status, steps=stepper.k, n_steps=stepper.n_steps,
                stop_time_reached=stepper.time(stepper.k) if stepper.recorder.n else exp.start)
    if error is not None:
        meta["error"] = str(error)
    result = Result(stepper.recorder.array(), status, meta)
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        result.csv_path = folder / f"{scenario.path.stem}.csv"
        result.json_path = folder / f"{scenario.path.stem}.json"
        write_csv(result.csv_path, result.data)
        write_json(result.json_path, meta)
    if error is not None:
        error.result = result
        raise error
    return result


def _one_line(lines: list[str]) -> str:
    # Python tracebacks arrive as multi-line log messages; the error must stay one line.
    return " | ".join(" ".join(line.split()) for line in lines)


def _simulation_error(exc: Exception, stepper: Stepper) -> SimulationError:
    initialised = stepper.recorder.n > 0
    t = stepper.time(stepper.k)
    when = f"t = {t:.9g} s" if initialised else "initialisation"
    if isinstance(exc, FmiCallFailed):
        tail = _one_line(exc.log[-3:]) if exc.log else "no log messages"
        msg = (f"component '{exc.component}' failed at {when}: {exc.function} returned "
               f"{exc.status}; last log: {tail}")
        return SimulationError(msg, component=exc.component, time=t, status=exc.status,
                               log=exc.log)
    assert isinstance(exc, NonFinite)
    tail = list(exc.node.slave.log_tail)
    msg = (f"component '{exc.node.name}' failed at {when}: non-finite value in "
           f"{', '.join(exc.names)}" + (f"; last log: {_one_line(tail[-3:])}" if tail else ""))
    return SimulationError(msg, component=exc.node.name, time=t, status="NaN/Inf", log=tail)


def run(scenario: str | Path, *, out: str | Path | None = None, stop: float | None = None,
        step: float | None = None, algorithm: str | None = None,
        sets: dict[str, Any] | None = None, fmus: str | None = None,
        progress: Callable[[int, int], None] | None = None) -> Result:
    """Run ``scenario`` (a TOML path) and return its :class:`Result`.

    ``stop``, ``step``, ``algorithm`` override the experiment; ``sets`` maps
    ``"comp.var"`` to a parameter value; ``fmus = "python"`` runs the pythonfmu twin of
    every FMU instead of the native FMU the scenario names. With ``out``, writes ``<stem>.csv`` and
    ``<stem>.json`` there (also when the run fails). Raises ScenarioError on bad input and
    SimulationError (with ``.result``, the results up to the last good step) on failure.
    """
    wiring = check_scenario(scenario, stop=stop, step=step, algorithm=algorithm, sets=sets,
                            fmus=fmus)
    return run_wiring(wiring, out=out, progress=progress)
