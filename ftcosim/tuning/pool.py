"""A local process pool that lives for the whole tuning.

The campaign's pool (:class:`ftcosim.campaign.executors.ProcessPoolExecutorBackend`) starts
fresh processes for each call of ``run``: right for one campaign, but a tuning calls it
once per population and once per polish step, and each start costs a second of process
spawn and FMU extraction, more than a whole polish step's runs on the paper loop. This
pool keeps its workers (and with them the extracted FMUs and loaded libraries) across
batches. Between batches, once its workers have done ``recycle`` runs each, the pool is
replaced by a fresh one, as the campaign's pool is, so leaked memory cannot pile up
(not ``max_tasks_per_child``: with it, Python 3.11's pool hung here at the first worker
replacement, after exactly 100 runs per worker).
A worker that dies takes the batch's unfinished runs with it: those are handed to the
campaign's pool, which reruns each alone in a fresh process and records only a run that
kills its process again as failed.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor

from ftcosim.campaign.executors import (
    Executor,
    FailFn,
    ProcessPoolExecutorBackend,
    Row,
    RunFn,
    Task,
    drain,
    new_pool,
    stop_pool,
)

__all__ = ["PersistentPool"]


class PersistentPool(Executor):
    name = "process pool (kept across batches)"

    def __init__(self, workers: int, recycle: int = 100):
        self.workers = workers
        self.recycle = recycle
        self._pool: ProcessPoolExecutor | None = None
        self._runs = 0

    def run(self, fn: RunFn, tasks: Iterable[Task], failed: FailFn) -> Iterator[tuple[Task, Row]]:
        if self._pool is not None and self._runs >= self.workers * self.recycle:
            self.close()
        if self._pool is None:
            self._pool, self._runs = new_pool(self.workers), 0
        suspects = []
        for task, row in drain(self._pool, fn, tasks, failed):
            self._runs += 1
            if row is None:
                suspects.append(task)
            else:
                yield task, row
        if suspects:
            self.close()
            alone = ProcessPoolExecutorBackend(1)
            try:
                yield from alone.rerun_alone(fn, suspects, failed)
            finally:
                alone.close()

    def close(self) -> None:
        if self._pool is not None:
            stop_pool(self._pool)
            self._pool = None
