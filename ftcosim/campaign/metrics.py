"""Per-run side of a campaign: run one co-simulation, reduce it to a row of numbers.

This module is what executors ship to workers (a process of the local pool, a Dask
worker, or the parent itself with ``--workers 0``). Workers get a fully resolved
:class:`RunTask` (no random draws happen here, so no executor can change a number) and
return a plain ``dict`` row; only the parent writes the results table.
"""
from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["MetricSpec", "RunTask", "METRICS", "metric_columns", "compute_metrics",
           "execute_run", "failed_row", "STATUS_OK", "STATUS_VIOLATED", "STATUS_FAILED"]

STATUS_OK, STATUS_VIOLATED, STATUS_FAILED = "ok", "violated", "failed"

#: Metric name -> (signals it needs, how joints aggregate into the joint-free column).
METRICS: dict[str, tuple[tuple[str, ...], str]] = {
    "e1_fault_max": (("error",), "max"),     # max |e1_i| while a fault window is open
    "e1_max_settled": (("error",), "max"),   # max |e1_i| for t > settle_time (1 s)
    "e1_rms": (("error",), "max"),           # RMS of e1_i over the run
    "margin_min": (("error", "barrier"), "min"),  # min of b1_i - |e1_i|; < 0 = violated
    "sat_time": (("torque", "limit"), "max"),     # seconds with |tau_sd_i| >= sat * u_M_i
    "energy": (("torque",), "sum"),          # integral of tau_sd_i^2 dt (trapezoid)
}

#: Longest error text kept in the table: enough for the component, time and last log line.
ERROR_CHARS = 400

# pythonfmu FMUs share one interpreter's sys.modules: one co-simulation per process at a
# time, even when a Dask worker runs several threads.
_RUN_LOCK = threading.Lock()


@dataclass(frozen=True)
class MetricSpec:
    """Which signals the metrics read (``{i}`` = joint 1..joints) and their thresholds."""

    keep: tuple[str, ...] = tuple(METRICS)
    joints: int = 2
    error: str = "controller.e1[{i}]"
    barrier: str = "controller.b1[{i}]"
    torque: str = "actuator.tau_sd[{i}]"
    limit: str | tuple[float, ...] = "actuator.u_M[{i}]"
    fault_active: str = "actuator.fault_active"
    windows: tuple[tuple[float, float], ...] = ((5.0, 10.0), (13.0, 18.0))
    settle_time: float = 1.0
    saturation: float = 0.95

    def signal(self, role: str, i: int) -> str:
        return str(getattr(self, role)).format(i=i)

    def needs(self, role: str) -> bool:
        return any(role in METRICS[m][0] for m in self.keep)

    def recorded(self) -> list[str]:
        """Variables a run must record for the kept metrics (plus fault_active if named)."""
        names = []
        for role in ("error", "barrier", "torque"):
            if self.needs(role):
                names += [self.signal(role, i) for i in range(1, self.joints + 1)]
        if self.fault_active and "e1_fault_max" in self.keep:
            names.append(self.fault_active)
        return names


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run; picklable, no open handles."""

    run_id: str
    index: int
    scenario: str
    sets: dict[str, Any]
    metrics: MetricSpec
    limits: tuple[float, ...] = ()  # u_M_i defaults from the model description
    extra: dict[str, Any] = field(default_factory=dict)


def metric_columns(spec: MetricSpec) -> list[str]:
    """Table columns of the kept metrics: the joint aggregate first, then each joint."""
    cols = []
    for m in spec.keep:
        cols.append(m)
        cols += [f"{m}[{i}]" for i in range(1, spec.joints + 1)]
    return cols


def _fault_mask(data: np.ndarray, spec: MetricSpec) -> np.ndarray:
    t = data["time"]
    names = data.dtype.names or ()
    if spec.fault_active and spec.fault_active in names:
        return data[spec.fault_active] > 0.5
    mask = np.zeros(t.shape, dtype=bool)
    for a, b in spec.windows:
        mask |= (t >= a) & (t < b)
    return mask


def _max_abs(x: np.ndarray, mask: np.ndarray) -> float:
    return float(np.max(np.abs(x[mask]))) if mask.any() else math.nan


def _per_joint(name: str, data: np.ndarray, spec: MetricSpec, i: int,
               limits: Sequence[float], fault: np.ndarray) -> float:
    t = data["time"]
    if name == "e1_fault_max":
        return _max_abs(data[spec.signal("error", i)], fault)
    if name == "e1_max_settled":
        return _max_abs(data[spec.signal("error", i)], t > spec.settle_time)
    if name == "e1_rms":
        e = data[spec.signal("error", i)]
        return float(np.sqrt(np.mean(np.square(e)))) if e.size else math.nan
    if name == "margin_min":
        margin = data[spec.signal("barrier", i)] - np.abs(data[spec.signal("error", i)])
        return float(np.min(margin)) if margin.size else math.nan
    tau = data[spec.signal("torque", i)]
    if name == "sat_time":
        # Interval [t_k, t_k+1) counts when the sample at t_k is saturated (left rectangle).
        hit = np.abs(tau[:-1]) >= spec.saturation * limits[i - 1]
        return float(np.sum(np.diff(t)[hit]))
    if name == "energy":
        return float(np.sum(0.5 * (tau[1:] ** 2 + tau[:-1] ** 2) * np.diff(t)))
    raise KeyError(name)


def compute_metrics(data: np.ndarray, spec: MetricSpec,
                    limits: Sequence[float] = ()) -> dict[str, float]:
    """The kept metrics of one run's recorded data (see :data:`METRICS`)."""
    fault = _fault_mask(data, spec)
    out: dict[str, float] = {}
    for name in spec.keep:
        values = [_per_joint(name, data, spec, i, limits, fault)
                  for i in range(1, spec.joints + 1)]
        how = METRICS[name][1]
        finite = [v for v in values if not math.isnan(v)]
        if not finite:
            out[name] = math.nan
        else:
            out[name] = {"max": max, "min": min, "sum": math.fsum}[how](finite)
        for i, v in enumerate(values, start=1):
            out[f"{name}[{i}]"] = v
    return out


def _limits(task: RunTask, meta: dict[str, Any]) -> list[float]:
    """u_M_i: numbers from the campaign, else this run's parameter, else the FMU's default;
    none when no kept metric reads them (the parent looked up no defaults then either)."""
    spec = task.metrics
    if not spec.needs("limit"):
        return []
    if not isinstance(spec.limit, str):
        return [float(x) for x in spec.limit]
    comps = meta.get("scenario", {}).get("components", {})
    out = []
    for i in range(1, spec.joints + 1):
        comp, _, var = spec.signal("limit", i).partition(".")
        params = comps.get(comp, {}).get("parameters", {})
        value = params.get(var)
        if value is None and var.endswith(f"[{i}]"):
            # Vector shorthand: u_M = [13, 10] (one per element) or u_M = 12 (all elements).
            vector = params.get(var[: -len(f"[{i}]")])
            value = vector[i - 1] if isinstance(vector, list) else vector
        out.append(float(value) if value is not None else task.limits[i - 1])
    return out


def failed_row(task: RunTask, error: str, t_end: float = math.nan) -> dict[str, Any]:
    row: dict[str, Any] = {"id": task.run_id, "status": STATUS_FAILED,
                           "error": " ".join(error.split())[:ERROR_CHARS], "t_end": t_end}
    row.update({c: math.nan for c in metric_columns(task.metrics)})
    return row


@contextmanager
def _noting_sigint() -> Iterator[list[int]]:
    """A list that gets an entry when SIGINT arrives inside the block; the signal still
    raises KeyboardInterrupt as usual.

    Only where Python's own handler is in place in the main thread, i.e. a run in the
    campaign's process (``--workers 0``): pool workers ignore SIGINT, Dask runs tasks in
    other threads, and a handler of someone else's is left alone.
    """
    seen: list[int] = []
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield seen
        return

    def note(signum: int, frame: Any) -> None:
        seen.append(signum)
        signal.default_int_handler(signum, frame)

    signal.signal(signal.SIGINT, note)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def _naming_run(run_id: str) -> Iterator[None]:
    """Every ftcosim log line and Python warning printed inside the block starts with the
    run's id (``run 0003-1f2e...: ``): the workers of a pool share one stderr.

    A process without a handler for ftcosim's records (a pool or Dask worker) gets one,
    ``LEVEL logger: message`` as the command line prints them, for the block.
    """
    prefix = f"run {run_id}: "
    make = logging.getLogRecordFactory()

    def named(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = make(*args, **kwargs)
        if record.name == "ftcosim" or record.name.startswith("ftcosim."):
            record.msg = prefix + str(record.msg)  # the id has no % to format
        return record

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: Any = None, line: str | None = None) -> None:
        text = warnings.formatwarning(message, category, filename, lineno, line)
        (file or sys.stderr).write(prefix + text)

    log = logging.getLogger("ftcosim")
    handler = None
    if not log.hasHandlers():
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        log.addHandler(handler)
    logging.setLogRecordFactory(named)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            yield
    finally:
        logging.setLogRecordFactory(make)
        if handler is not None:
            log.removeHandler(handler)


def execute_run(task: RunTask) -> dict[str, Any]:
    """Run one task and return its row; never raises for a failing run (records it).

    An interrupted run (KeyboardInterrupt) raises: it is no result, and the next start of
    the campaign runs it again. Runs of one process share its extracted FMUs and loaded
    libraries (the master keeps them between runs); nothing is written to disk, the rows
    stay in memory for the metrics.
    """
    from ftcosim.master import ScenarioError, SimulationError, run

    log = logging.getLogger("ftcosim")
    with _RUN_LOCK, _noting_sigint() as interrupted, _naming_run(task.run_id):
        # The parent checked the scenario and showed its warnings once; a warning per run
        # would bury the progress bar. Errors still show.
        level = log.level
        log.setLevel(max(log.getEffectiveLevel(), logging.ERROR))
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            result = run(task.scenario, sets=task.sets)
        except SimulationError as exc:
            partial = exc.result
            t_end = float(partial.data["time"][-1]) if partial is not None and \
                len(partial.data) else math.nan
            row = failed_row(task, str(exc), t_end)
        except ScenarioError as exc:
            row = failed_row(task, f"invalid run: {'; '.join(exc.problems)}")
        except Exception as exc:  # noqa: BLE001 - any failure of one run is data, not a crash
            row = failed_row(task, f"{type(exc).__name__}: {exc}")
        else:
            row = {"id": task.run_id, "status": STATUS_OK, "error": "",
                   "t_end": float(result.data["time"][-1]) if len(result.data) else math.nan}
            try:
                row.update(compute_metrics(result.data, task.metrics,
                                           _limits(task, result.meta)))
            except Exception as exc:  # noqa: BLE001 - a metric bug must not stop the campaign
                row = failed_row(task, f"metrics: {type(exc).__name__}: {exc}", row["t_end"])
            if row.get("margin_min", 1.0) < 0.0:
                row["status"] = STATUS_VIOLATED
        finally:
            log.setLevel(level)
        if interrupted:
            # Ctrl-C reached the run but did not end it as an interruption: a pythonfmu FMU
            # turns the KeyboardInterrupt raised in its code into fmi2Fatal (a "failed"
            # row), and a ctypes callback swallows it. Either way the row is no result.
            raise KeyboardInterrupt
        # Timings leave the row before it reaches the table (machine-dependent numbers).
        row["_wall_s"] = time.perf_counter() - wall
        row["_cpu_s"] = time.process_time() - cpu
    return row
