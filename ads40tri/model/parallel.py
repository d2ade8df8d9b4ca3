"""Independent jobs on a few threads, for the vectorised passes over all observations.

numpy's loops (arithmetic, fancy indexing, matrix products) release the
GIL, so the chunks of a pass over all observations, each writing its own
slice of the outputs, can run on two cores at once. :func:`run_jobs` runs a
list of such jobs and joins its threads before it returns: no thread
outlives the call (``ads40tri report`` forks a second process only while no
other thread is alive, :mod:`ads40tri.report.forked`).

The number of threads is :func:`thread_count`: the environment variable
``ADS40TRI_THREADS`` if set (``1`` runs every job in the calling thread, in
order, as a plain loop), else the CPUs this process may run on, at most
:data:`MAX_THREADS` (the passes are bound by memory bandwidth, and were
measured on two cores only). The jobs' results do not depend on it:
each job computes the same values whichever thread runs it, and what the
callers add up they add in an order of their own, not in the order the jobs
finish.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Generic, TypeVar, cast

from ads40tri.errors import SettingsError

THREADS_ENV = "ADS40TRI_THREADS"  # environment variable: number of threads (1: the plain loop)
MAX_THREADS = 2  # threads used by default, at most (memory-bound passes)
JOBS_AHEAD = 2  # results per thread that run_in_order may hold ahead of the one it consumes next

_T = TypeVar("_T")


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def thread_count() -> int:
    """Threads for :func:`run_jobs`: ``ADS40TRI_THREADS`` if set, else the available CPUs, at most :data:`MAX_THREADS`.

    Raises
    ------
    SettingsError
        If ``ADS40TRI_THREADS`` is set to anything but a positive integer.
    """
    value = os.environ.get(THREADS_ENV, "").strip()
    if not value:
        return min(MAX_THREADS, available_cpus())
    if not (value.isascii() and value.isdigit()) or int(value) < 1:
        raise SettingsError(f"{THREADS_ENV} must be a positive integer (1: one thread), got {value!r}")
    return int(value)


def chunk_slices(n: int, size: int) -> list[slice]:
    """Consecutive slices of ``size`` of ``n`` rows (the last one shorter): the chunks of a pass over rows."""
    return [slice(s, min(s + size, n)) for s in range(0, n, size)]


def run_jobs(jobs: Sequence[Callable[[], _T]], threads: int | None = None) -> list[_T]:
    """The results of ``jobs``, in their order, each job run once on one of ``threads`` threads.

    Parameters
    ----------
    jobs : sequence of callables
        Independent jobs without arguments (they must not write the same
        memory). Taken in their order by whichever thread is free.
    threads : int, optional
        Number of threads, the calling one included (default
        :func:`thread_count`). With 1, or a single job, the jobs run in the
        calling thread, one after the other.

    Raises
    ------
    BaseException
        The exception of the first job (in the order of ``jobs``) that
        raised one, after every thread has stopped; no job is started after
        one has failed.
    """
    n = min(thread_count() if threads is None else threads, len(jobs))
    if n <= 1:
        return [job() for job in jobs]
    results: list[_T | None] = [None] * len(jobs)
    failures: list[tuple[int, BaseException]] = []
    lock = threading.Lock()
    order: Iterator[int] = iter(range(len(jobs)))

    def work() -> None:
        while True:
            with lock:
                i = None if failures else next(order, None)
            if i is None:
                return
            try:
                results[i] = jobs[i]()
            except BaseException as exc:  # re-raised in the calling thread
                with lock:
                    failures.append((i, exc))
                return

    helpers = [threading.Thread(target=work, name=f"ads40tri-job-{t}") for t in range(1, n)]
    for h in helpers:
        h.start()
    try:
        work()
    finally:
        for h in helpers:
            h.join()
    if failures:
        raise min(failures, key=lambda f: f[0])[1]
    return results  # type: ignore[return-value]  # every job has run and set its result


def run_in_order(jobs: Sequence[Callable[[], _T]], consume: Callable[[_T], object], threads: int | None = None) -> None:
    """``consume(job())`` for every job, the results consumed in the jobs' order, one at a time.

    With more than one thread, each thread (the calling one included) takes
    the next result to consume when it is ready and no other thread is
    consuming, else the next job, at most :data:`JOBS_AHEAD` per thread
    ahead of the results consumed: what ``consume`` adds up is added in the
    same order as by the plain loop that runs with one thread, and the
    results held at once stay few.

    Parameters
    ----------
    jobs : sequence of callables
        Independent jobs without arguments.
    consume : callable
        Takes each job's result; never runs on two threads at once.
    threads : int, optional
        As in :func:`run_jobs`.

    Raises
    ------
    BaseException
        As :func:`run_jobs` for the jobs; an exception of ``consume`` too,
        after every thread has stopped.
    """
    n = min(thread_count() if threads is None else threads, len(jobs))
    if n <= 1:
        for job in jobs:
            consume(job())
        return
    pipeline = _OrderedPipeline(jobs, consume, JOBS_AHEAD * n)
    helpers = [threading.Thread(target=pipeline.work, name=f"ads40tri-job-{t}") for t in range(1, n)]
    for h in helpers:
        h.start()
    try:
        pipeline.work()
    finally:
        pipeline.stop()
        for h in helpers:
            h.join()
    pipeline.raise_failure()


class _OrderedPipeline(Generic[_T]):
    """The shared state of :func:`run_in_order`: the next job, the next result to consume, those ready."""

    def __init__(self, jobs: Sequence[Callable[[], _T]], consume: Callable[[_T], object], window: int) -> None:
        self.jobs, self.consume, self.window = jobs, consume, window
        self.ready: dict[int, _T] = {}
        self.next_job = self.next_result = 0
        self.consuming = self.stopped = False
        self.failures: list[tuple[int, BaseException]] = []
        self.cond = threading.Condition()

    def stop(self) -> None:
        """No more work for any thread (every job done, or a failure)."""
        with self.cond:
            self.stopped = True
            self.cond.notify_all()

    def raise_failure(self) -> None:
        """Raise the exception of the first job that failed, if any."""
        if self.failures:
            raise min(self.failures, key=lambda f: f[0])[1]

    def _next_task(self) -> tuple[str, int]:
        """Under the lock: ``("consume", i)``, ``("run", i)`` or ``("done", -1)``, waiting until one is possible."""
        while True:
            if self.stopped or self.failures or self.next_result == len(self.jobs):
                return "done", -1
            if not self.consuming and self.next_result in self.ready:
                self.consuming = True
                return "consume", self.next_result
            if self.next_job < len(self.jobs) and self.next_job - self.next_result < self.window:
                self.next_job += 1
                return "run", self.next_job - 1
            self.cond.wait()

    def work(self) -> None:
        """Consume and run until every result is consumed (the loop of every thread)."""
        while True:
            with self.cond:
                task, i = self._next_task()
                result = self.ready.pop(i) if task == "consume" else None
            if task == "done":
                return
            try:
                if task == "consume":
                    self.consume(cast("_T", result))
                else:
                    result = self.jobs[i]()
            except BaseException as exc:  # re-raised in the calling thread
                with self.cond:
                    self.failures.append((i, exc))
                    self.cond.notify_all()
                return
            with self.cond:
                if task == "consume":
                    self.consuming = False
                    self.next_result += 1
                else:
                    self.ready[i] = cast("_T", result)
                self.cond.notify_all()


__all__ = ["JOBS_AHEAD", "MAX_THREADS", "THREADS_ENV", "available_cpus", "chunk_slices", "run_in_order", "run_jobs",
           "thread_count"]
