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

import multiprocessing
import signal
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ftcosim.campaign.executors import Executor, ProcessPoolExecutorBackend

__all__ = ["PersistentPool"]


def _init_worker() -> None:
    # Ctrl-C reaches the whole process group: only the parent reacts (it stops the pool).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from ftcosim.master import end_worker

    end_worker()  # no pythonfmu crash at the worker's exit


class PersistentPool(Executor):
    name = "process pool (kept across batches)"

    def __init__(self, workers: int, recycle: int = 100):
        self.workers = workers
        self.recycle = recycle
        self._pool: ProcessPoolExecutor | None = None
        self._runs = 0

    def _get(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker)
            self._runs = 0
        return self._pool

    def run(self, fn, tasks: Iterable, failed) -> Iterator:  # noqa: ANN001 - Executor's
        if self._pool is not None and self._runs >= self.workers * self.recycle:
            self._drop()
        pool = self._get()
        running: dict[Future, object] = {pool.submit(fn, t): t for t in tasks}
        suspects = []
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                task = running.pop(fut)
                self._runs += 1
                try:
                    yield task, fut.result()
                except BrokenProcessPool:
                    suspects.append(task)
                except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable row
                    yield task, failed(task, f"{type(exc).__name__}: {exc}")
        if suspects:
            self._drop()
            alone = ProcessPoolExecutorBackend(1)
            try:
                yield from alone.run(fn, suspects, failed)
            finally:
                alone.close()

    def _drop(self) -> None:
        if self._pool is None:
            return
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            if proc.is_alive():
                proc.terminate()
        for proc in processes:
            proc.join(timeout=5)
        self._pool = None

    def close(self) -> None:
        self._drop()
