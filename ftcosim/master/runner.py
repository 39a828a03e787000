"""The Python API: check a scenario and run it (``ftcosim.run`` is :func:`run`).

:func:`run_wiring` puts one run together: the result files, the recorder, the stepper
the scenario needs, the watchdog and the deferred signals, and ends it through
:mod:`~ftcosim.master.runmeta` (the final JSON) and :mod:`~ftcosim.master.runerrors`
(the one-line error).
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ftcosim.master.errors import SimulationError
from ftcosim.master.interrupts import Interrupted, StopFlag, deferred_signals
from ftcosim.master.rawfile import ResultWriteError
from ftcosim.master.realtime import Pacer, check_factor
from ftcosim.master.results import Result, StatusFile, read_result
from ftcosim.master.runerrors import (
    kept_files,
    name_kept,
    simulation_error,
    stopped_between_calls,
)
from ftcosim.master.runmeta import finish_run, run_meta
from ftcosim.master.sampling import Recorder
from ftcosim.master.schema import normalise_formats
from ftcosim.master.sinks import choose_writer, open_sinks
from ftcosim.master.slaves import FmiCallFailed
from ftcosim.master.stepcontrol import ControlledStepper, check_step_control, needs_control
from ftcosim.master.stepper import Stepper
from ftcosim.master.system import NonFinite, build_system
from ftcosim.master.validate import check_file
from ftcosim.master.wiring import Wiring

__all__ = ["run", "check_scenario", "run_wiring"]

log = logging.getLogger("ftcosim")


def checked(path: str | Path, **overrides: Any) -> Wiring:
    """Every check of a scenario before a run (``ftcosim check``), warnings not logged."""
    wiring = check_file(path, **overrides)
    if needs_control(wiring.scenario):
        check_step_control(wiring)
    return wiring


def check_scenario(path: str | Path, **overrides: Any) -> Wiring:
    """Load and validate a scenario without running it; raises ScenarioError."""
    wiring = checked(path, **overrides)
    for w in wiring.warnings:
        log.warning("%s", w)
    return wiring


def _prepare_folder(folder: Path) -> None:
    """Create the output folder; fail naming it before any FMU is loaded."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        err = ResultWriteError(exc.errno, f"{folder}: cannot create the output folder: "
                                          f"{exc.strerror or exc}")
        err.filename = str(folder)
        raise err from None
    if not folder.is_dir():
        raise ResultWriteError(20, f"{folder}: the output folder is not a folder")


#: ``keep_data=None`` keeps the rows in memory up to this many bytes of them (files written
#: too); a longer run is kept on disk only, so memory does not grow with the stop time.
KEEP_LIMIT_BYTES = 256 * 2**20


@dataclass(frozen=True)
class RunOptions:
    """How :func:`run_wiring` runs a checked scenario (everything but the scenario)."""

    out: str | Path | None = None
    progress: Callable[[int, int], None] | None = None
    result_format: str | Sequence[str] | None = None
    keep_data: bool | None = None
    writer: str | bool = "auto"
    compiled: bool = True
    chunk_rows: int | None = None
    real_time: float | None = None


def run_wiring(wiring: Wiring, *, out: str | Path | None = None,
               progress: Callable[[int, int], None] | None = None,
               result_format: str | Sequence[str] | None = None,
               keep_data: bool | None = None, writer: str | bool = "auto",
               compiled: bool = True, chunk_rows: int | None = None,
               real_time: float | None = None) -> Result:
    """Run a validated scenario (from :func:`check_scenario`).

    Parameters
    ----------
    wiring
        The checked scenario.
    out
        Folder for the result files and ``<stem>.json``; ``None``: no files.
    progress
        Called as ``progress(points_done, points_total)`` about 200 times per run.
    result_format
        ``"csv"`` (default), ``"npy"``, ``"npz"`` or several (``"csv,npz"``); ``None``:
        the scenario's ``[record] format``.
    keep_data
        Keep the rows in memory for ``Result.data`` (see below).
    writer
        ``"inline"``, ``"thread"``, ``"process"`` or ``"auto"`` (see below).
    compiled
        ``False`` interprets the step plan instead of the compiled loop (same results).
    chunk_rows
        Rows per chunk handed to the result files.
    real_time
        A real-time factor: each communication point waits for its wall-clock time
        (:mod:`ftcosim.master.realtime`; the JSON reports lateness under ``real_time``).

    Returns
    -------
    Result
        ``status`` ``"completed"``; ``.data``, ``.meta`` (the JSON), ``.paths``.

    Raises
    ------
    SimulationError
        An FMU failed or returned NaN/Inf; ``.result`` holds the rows up to the last
        good step (also written to the files).
    Interrupted
        SIGINT or SIGTERM (below); ``.result`` as above.
    ResultWriteError
        The result folder cannot be written (before any FMU is loaded).
    ValueError
        ``real_time`` is not a finite number > 0.

    With ``out``, the result files (``result_format``: ``csv`` by default, ``npy``,
    ``npz``, or several, e.g. ``"csv,npz"``; else the scenario's ``record.format`` if it
    has one) and ``<stem>.json`` are created before any FMU is loaded, filled chunk by
    chunk during the run (``chunk_rows`` rows at a time) and finalised at the end, also
    when the run fails or is interrupted. ``writer``: ``"inline"`` formats and writes the
    chunks in the loop's thread, ``"thread"`` in a background thread, ``"process"`` hands
    the CSV's rows to a separate process (parallel on another CPU), ``"auto"`` (default)
    takes the process for a large CSV when a CPU is idle, else inline.
    ``keep_data``: keep the rows in memory for ``Result.data`` (``False``: read back
    from the files when first used; ``None``: keep unless files are written and the rows
    would pass :data:`KEEP_LIMIT_BYTES`). ``compiled = False`` runs the reference
    implementation of the algorithms instead of the compiled loop (same results).

    SIGINT and SIGTERM (from the main thread) stop the run at the next step boundary: the
    FMUs are freed, the files end on the last completed step, the JSON says
    ``interrupted``, and :class:`Interrupted` (a KeyboardInterrupt, with ``.result``) is
    raised. A signal that arrives after the last step still raises it, with the complete
    result, so that a caller running many scenarios stops.
    """
    if real_time is not None:
        check_factor(real_time)
    opts = RunOptions(out, progress, result_format, keep_data, writer, compiled, chunk_rows,
                      real_time)
    flag = StopFlag()
    with deferred_signals(flag):
        result = _run_deferred(wiring, flag, opts)
    if flag.signum:
        stopped = Interrupted(flag.signum, result.meta.get("stop_time_reached"))
        stopped.result = result
        raise stopped
    return result


def _run_deferred(wiring: Wiring, flag: StopFlag, opts: RunOptions) -> Result:
    scenario = wiring.scenario
    out, keep_data, chunk_rows = opts.out, opts.keep_data, opts.chunk_rows
    result_format, writer = opts.result_format, opts.writer
    formats = normalise_formats(scenario.record.format if result_format is None
                                else result_format)
    system = build_system(wiring)
    # Extrapolation, adaptive steps and rates run in their own stepper; all else as before.
    kind = ControlledStepper if needs_control(scenario) else Stepper
    stepper = kind(system, None, opts.progress, compiled=opts.compiled, stop=flag)
    if opts.real_time is not None:
        stepper.pacer = Pacer(opts.real_time, stop=flag)
    meta = run_meta(scenario, wiring, stepper)
    names = ["time"] + [p.name for p in wiring.record]
    rows = stepper.n_steps // max(1, scenario.record.every) + 2
    sinks: list[Any] = []
    status_file: StatusFile | None = None
    paths: dict[str, Path] = {}
    json_path: Path | None = None
    if out is not None:
        folder = Path(out)
        stem = scenario.path.stem
        _prepare_folder(folder)
        json_path = folder / f"{stem}.json"
        meta["result_files"] = [f"{stem}.{f}" for f in formats]
        status_file = StatusFile(json_path, {**meta, "status": "running", "steps": 0,
                                             "n_steps": stepper.n_steps})
        mode = choose_writer(writer, rows * len(names) if "csv" in formats else 0)
        sinks = open_sinks(folder, stem, names, formats, threaded=mode)
        paths = {s.format: Path(getattr(s, "npz_path", s.path)) for s in sinks}
        if mode == "process" and chunk_rows is None:
            chunk_rows = 2048  # a short tail: the last chunk is formatted after the loop
    if keep_data is None:
        keep_data = out is None or rows * len(names) * 8 <= KEEP_LIMIT_BYTES
    keep = keep_data or out is None
    recorder = Recorder(system, stepper.n_steps, scenario.record.every, sinks=sinks,
                        keep=keep, chunk_rows=chunk_rows)
    stepper.attach(recorder)
    wall = time.perf_counter()
    error: SimulationError | None = None
    write_error: ResultWriteError | None = None
    interrupted: Interrupted | None = None
    guard = _guard(system, stepper, recorder, flag, status_file, meta, paths, wall)
    try:
        stepper.check_stop()
        stepper.initialise()
        stepper.check_stop()
        stepper.advance()
        for node in system.nodes:
            node.slave.terminate()
    except (FmiCallFailed, NonFinite) as exc:
        error = simulation_error(exc, stepper)
    except ResultWriteError as exc:
        write_error = exc
    except Interrupted as exc:
        interrupted, error = stopped_between_calls(exc, guard, stepper, flag)
    except BaseException:
        # Interrupted (KeyboardInterrupt, SystemExit): free the FMUs, keep the results up to
        # the last completed step, mark the JSON, and let the interruption go on.
        system.free()
        guard.stop()
        finish_run(stepper, recorder, status_file, meta, wall, "interrupted", None, None)
        raise
    finally:
        system.free()
        guard.stop()
    if interrupted is not None:
        status = "interrupted"
    else:
        status = "completed" if error is None and write_error is None else "failed"
    write_error = finish_run(stepper, recorder, status_file, meta, wall, status, error,
                             write_error)
    name_kept(error, recorder, paths)
    if write_error is not None and error is None:
        t = stepper.time(stepper.k)
        error = SimulationError(f"writing results failed at t = {t:.9g} s: {write_error}",
                                time=t, status="write failed")
    if keep:
        result = Result(recorder.array(), meta["status"], meta)
    else:
        source = paths.get("npy") or paths.get("npz") or paths["csv"]
        result = Result(None, meta["status"], meta, loader=lambda: read_result(source))
    result.paths = paths
    result.csv_path = paths.get("csv")
    result.json_path = json_path
    if interrupted is not None:
        flag.signum = 0  # reported here; run_wiring must not raise it a second time
        interrupted.result = result
        raise interrupted
    if error is not None:
        error.result = result
        raise error
    return result


def _guard(system: Any, stepper: Stepper, recorder: Recorder, flag: StopFlag,
           status_file: StatusFile | None, meta: dict[str, Any], paths: dict[str, Path],
           wall: float) -> Any:
    """The run's watchdog (timeouts, Ctrl-C on a call that does not return, timed flushes)
    and crash handler; an emergency end writes what :func:`finish_run` would."""
    from ftcosim.master.watchdog import start_guard

    def finish(status: str, line: str) -> str:
        t = recorder.last_point_time()
        try:
            finish_run(stepper, recorder, status_file, meta, wall, status,
                       SimulationError(line), None)
        finally:
            if status_file is not None and t == t:
                meta.update(status=status, error=line, stop_time_reached=t)
                try:
                    status_file.finalise(meta)
                except ResultWriteError:
                    pass
        return kept_files(recorder, paths)

    def on_due() -> None:
        recorder.flush_due()
        if status_file is not None:
            t = recorder.last_point_time()
            status_file.update({**meta, "status": "running",
                                "time_written": None if t != t else t})

    if status_file is not None:
        flag.on_due = on_due
    return start_guard(system, recorder, flag, finish if status_file is not None or
                       threading.current_thread() is threading.main_thread() else None,
                       flush=status_file is not None)


def isolate_components(wiring: Wiring, which: str | Sequence[str] | None) -> Wiring:
    """``wiring`` with the components ``which`` (names, comma-separated names, or
    ``"all"``) run in processes of their own (``ftcosim run --isolate``), as if their
    scenario said ``process = "separate"``. Unknown names raise ScenarioError."""
    from dataclasses import replace

    from ftcosim.master.errors import ScenarioError

    if not which:
        return wiring
    names = [n.strip() for part in ([which] if isinstance(which, str) else which)
             for n in part.split(",") if n.strip()]
    comps = wiring.scenario.components
    if "all" in names:
        names = list(comps)
    unknown = [n for n in names if n not in comps]
    if unknown:
        raise ScenarioError([f"--isolate {n}: no component '{n}' in {wiring.scenario.label}; "
                             f"components: {', '.join(comps)}" for n in unknown])
    for n in names:
        comps[n] = replace(comps[n], process="separate")
    return wiring


def run(scenario: str | Path, *, out: str | Path | None = None, stop: float | None = None,
        step: float | None = None, algorithm: str | None = None,
        sets: dict[str, Any] | None = None, fmus: str | None = None,
        progress: Callable[[int, int], None] | None = None,
        result_format: str | Sequence[str] | None = None, keep_data: bool | None = None,
        writer: str | bool = "auto", swap: dict[str, str | Path] | None = None,
        real_time: float | None = None, isolate: str | Sequence[str] | None = None) -> Result:
    """Run ``scenario`` (a TOML path) and return its :class:`Result`.

    ``stop``, ``step``, ``algorithm`` override the experiment; ``sets`` maps
    ``"comp.var"`` to a parameter value; ``fmus = "python"`` runs the pythonfmu twin of
    every FMU instead of the native FMU the scenario names; ``swap`` maps a component
    name to another FMU file with the same I/O contract (``ftcosim run --fmu``). With
    ``out``, writes ``<stem>.csv`` (or the ``result_format``: ``npy``, ``npz``, ``"csv,npz"``) and
    ``<stem>.json`` there, streamed during the run and finalised also when it fails
    (``writer``, ``keep_data``: see :func:`run_wiring`; with ``keep_data = False`` no
    rows stay in memory and ``Result.data`` is read back from the file on first use).
    Raises ScenarioError on bad input and SimulationError (with ``.result``, the results
    up to the last good step) on failure; an output folder that cannot be written raises
    :class:`ResultWriteError` (an OSError) before any FMU is loaded. ``real_time``:
    pace the run to the wall clock with that factor (:func:`run_wiring`). ``isolate``:
    components (names, or ``"all"``) run in processes of their own (:func:`isolate_components`).
    """
    wiring = check_scenario(scenario, stop=stop, step=step, algorithm=algorithm, sets=sets,
                            fmus=fmus, swap=swap)
    isolate_components(wiring, isolate)
    return run_wiring(wiring, out=out, progress=progress, result_format=result_format,
                      keep_data=keep_data, writer=writer, real_time=real_time)
