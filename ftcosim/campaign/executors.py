"""Executors: where a campaign's runs execute. Results never depend on the choice.

Every executor takes the same picklable tasks and yields ``(task, row)`` as runs finish, in
completion order; the parent alone records rows. Three of them:

* :class:`InProcessExecutor` (``--workers 0``): one run after the other in this process.
* :class:`ProcessPoolExecutorBackend` (default): a local pool of spawned processes.
* :class:`DaskExecutor` (``--scheduler tcp://host:8786``): a dask.distributed cluster.
"""
from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ftcosim.master import ScenarioError

__all__ = ["Executor", "InProcessExecutor", "ProcessPoolExecutorBackend", "DaskExecutor",
           "make_executor", "ExecutorError", "new_pool", "drain", "stop_pool"]

Task = Any
Row = dict[str, Any]
RunFn = Callable[[Task], Row]
FailFn = Callable[[Task, str], Row]


class ExecutorError(ScenarioError):
    """The executor cannot start (no dask installed, scheduler unreachable, ...)."""


class Executor:
    """Base: ``run(fn, tasks, failed)`` yields ``(task, row)``; ``close()`` frees resources."""

    name = "executor"
    workers = 1

    def run(self, fn: RunFn, tasks: Iterable[Task], failed: FailFn) -> Iterator[tuple[Task, Row]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessExecutor(Executor):
    name = "in-process"

    def run(self, fn: RunFn, tasks: Iterable[Task], failed: FailFn) -> Iterator[tuple[Task, Row]]:
        for task in tasks:
            yield task, fn(task)


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole foreground process group; only the parent should react
    # (it stops the pool), so workers do not print a traceback each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from ftcosim.master import end_worker

    end_worker()  # no pythonfmu crash at the worker's exit (ftcosim.master.process_exit)


def new_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes (spawn: no FMU state inherited by fork)
    that leave Ctrl-C to the parent."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_ignore_sigint)


def drain(pool: ProcessPoolExecutor, fn: RunFn, tasks: Iterable[Task],
          failed: FailFn) -> Iterator[tuple[Task, Row | None]]:
    """Submit every task to ``pool`` and yield ``(task, row)`` as runs finish; row None:
    the pool broke (a worker died) before the run finished."""
    running: dict[Future, Task] = {pool.submit(fn, t): t for t in tasks}
    while running:
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in done:
            task = running.pop(fut)
            try:
                yield task, fut.result()
            except BrokenProcessPool:
                yield task, None
            except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable row
                yield task, failed(task, f"{type(exc).__name__}: {exc}")


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Drop queued runs and stop the running ones now rather than letting them finish
    unrecorded (an interrupted campaign). These processes are the pool's own children."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)


class ProcessPoolExecutorBackend(Executor):
    """A pool of ``workers`` spawned processes (spawn: no FMU state inherited by fork).

    A worker extracts each FMU once and keeps its loaded library (fmpy's object with the
    resolved functions) between runs: the next run instantiates on it instead of unzipping
    and loading again (``ftcosim.master.slaves``), with the same results as a fresh
    process (tests/test_master_speed_semantics.py). Every ``recycle`` runs per worker the
    pool is replaced by a fresh one, so that memory a process does not give back
    (pythonfmu FMUs: about 0.1 MB per run of the paper loop; the native FMUs' workers stay
    flat, benchmarks/RESULTS.md) cannot pile up over a long campaign. The cost is one pool
    start (about a second) per ``workers * recycle`` runs.
    """

    name = "process pool"

    def __init__(self, workers: int, recycle: int = 100):
        self.workers = workers
        self.recycle = recycle
        self._pool: ProcessPoolExecutor | None = None

    def _batch(self, fn: RunFn, batch: list[Task], workers: int,
               failed: FailFn) -> Iterator[tuple[Task, Row | None]]:
        """Run ``batch`` in a fresh pool; row None = the pool broke before the run finished."""
        self._pool = new_pool(workers)
        yield from drain(self._pool, fn, batch, failed)
        self._pool.shutdown(wait=True)
        self._pool = None

    def run(self, fn: RunFn, tasks: Iterable[Task], failed: FailFn) -> Iterator[tuple[Task, Row]]:
        queue = list(tasks)
        chunk = max(1, self.workers * self.recycle)
        suspects: list[Task] = []
        for start in range(0, len(queue), chunk):
            for task, row in self._batch(fn, queue[start:start + chunk], self.workers, failed):
                if row is None:
                    suspects.append(task)
                else:
                    yield task, row
        yield from self.rerun_alone(fn, suspects, failed)

    def rerun_alone(self, fn: RunFn, suspects: list[Task],
                    failed: FailFn) -> Iterator[tuple[Task, Row]]:
        """A worker died (segfault, OOM kill) and took every unfinished run of its pool with
        it. Rerun those one at a time, each alone in a fresh process: only the run that
        kills its process again is recorded as failed."""
        for suspect in suspects:
            for task, row in self._batch(fn, [suspect], 1, failed):
                yield task, row if row is not None else failed(
                    task, "worker process died while running this run (segfault or killed)")

    def close(self) -> None:
        if self._pool is not None:
            stop_pool(self._pool)
            self._pool = None


class DaskExecutor(Executor):
    """Runs on a dask.distributed scheduler; workers need ftcosim and the FMU paths."""

    name = "dask"

    def __init__(self, address: str, timeout: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise ExecutorError("--scheduler needs dask.distributed: "
                                "pip install 'ftcosim[cluster]'") from None
        try:
            self.client = Client(address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.address = address
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self.client.scheduler_info().get("workers", {}).values()))
        self._futures: list[Any] = []

    def check_workers(self, paths: list[str]) -> None:
        """Fail early when a worker lacks ftcosim or cannot see the campaign's files."""
        from ftcosim._version import __version__

        def probe(paths: list[str]) -> tuple[str, list[str]]:
            import os

            from ftcosim._version import __version__ as worker_version

            return worker_version, [p for p in paths if not os.path.exists(p)]

        try:
            answers = self.client.run(probe, paths)
        except Exception as exc:  # noqa: BLE001 - report any worker-side import failure
            raise ExecutorError(f"Dask workers at {self.address} cannot run ftcosim: "
                                f"{type(exc).__name__}: {exc}") from None
        problems = []
        for worker, (version, missing) in answers.items():
            if version != __version__:
                problems.append(f"Dask worker {worker} has ftcosim {version}, "
                                f"this process {__version__}")
            if missing:
                problems.append(f"Dask worker {worker} cannot see {', '.join(missing)} "
                                "(the cluster needs a shared file system)")
        if problems:
            raise ExecutorError(problems)

    def run(self, fn: RunFn, tasks: Iterable[Task], failed: FailFn) -> Iterator[tuple[Task, Row]]:
        from distributed import as_completed

        tasks = list(tasks)
        # pure=False: a rerun of the same id must execute, not return a cached result.
        futures = self.client.map(fn, tasks, pure=False)
        self._futures = futures
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        for fut in as_completed(futures):
            task = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker and friends
                row = failed(task, f"dask: {type(exc).__name__}: {exc}")
            fut.release()
            yield task, row
        self._futures = []

    def close(self) -> None:
        if self._futures:
            self.client.cancel(self._futures)
            self._futures = []
        self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """``scheduler`` -> Dask; ``workers == 0`` -> in-process; else a pool (default: CPUs)."""
    if scheduler:
        return DaskExecutor(scheduler)
    if workers == 0:
        return InProcessExecutor()
    n = workers if workers is not None else (multiprocessing.cpu_count() or 1)
    if n < 0:
        raise ExecutorError(f"--workers {workers}: must be >= 0")
    return ProcessPoolExecutorBackend(n)
