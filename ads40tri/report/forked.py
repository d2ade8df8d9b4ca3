"""A task run in a forked second process while this one goes on, where there are two cores.

The report is numpy's and matplotlib's work on one core; on a machine of two
or more cores (Linux, where a process can be forked with the data already
in memory, and only one thread) :class:`Forked` runs a task in a child process and sends back
only its result (pickled through a pipe). Where no process can be forked,
or the child fails, :meth:`Forked.result` runs the task here instead: the
result, and any error (an ``InputError`` naming a file), are the same.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any, Generic, TypeVar

T = TypeVar("T")


def second_process_possible() -> bool:
    """Whether a forked second process can help and is safe: Linux, two cores or more for this process, one thread
    (a fork copies no other thread, and a lock one of them holds would stay locked in the child, as in a Jupyter
    kernel), and not a daemonic process (which may have no children)."""
    if not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods():
        return False
    if threading.active_count() > 1 or multiprocessing.current_process().daemon:
        return False
    return len(os.sched_getaffinity(0)) > 1


def _run(conn: Any, task: Callable[[], Any]) -> None:
    """The child: run ``task`` and send ``("ok", result)`` or ``("error", traceback)``."""
    try:
        conn.send(("ok", task()))
    except BaseException:  # everything goes back to the parent, which runs the task itself
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


class Forked(Generic[T]):
    """``task()`` started in a forked process now (if ``parallel``), its result taken by :meth:`result`.

    Parameters
    ----------
    task : callable
        No arguments; its result must pickle. It sees the memory of this
        process as it is now (the child is a fork).
    parallel : bool, optional
        Fork (default: :func:`second_process_possible`); False runs the
        task in :meth:`result`.
    """

    def __init__(self, task: Callable[[], T], parallel: bool | None = None) -> None:
        self.task = task
        self.failure = ""  # why the child's result was not used (empty if it was, or no child ran)
        self._child: Any = None
        self._conn: Any = None
        if second_process_possible() if parallel is None else parallel:
            self._start()

    @property
    def forked(self) -> bool:
        """Whether a child process runs the task."""
        return self._child is not None

    def _start(self) -> None:
        ctx = multiprocessing.get_context("fork")
        receive, send = ctx.Pipe(duplex=False)
        try:
            child = ctx.Process(target=_run, args=(send, self.task), daemon=True)
            child.start()
        except OSError as exc:
            receive.close()
            self.failure = f"no second process: {exc}"
            return
        finally:
            send.close()  # the parent's copy: the pipe ends when the child closes its own
        self._child, self._conn = child, receive

    def stop(self) -> None:
        """End the child without its result (this process failed before it took it); nothing if none runs."""
        if self._child is not None:
            self._child.terminate()
            self._child.join()
            self._conn.close()
            self._child = None

    def result(self) -> T:
        """The task's result: the child's, or (no child, or it failed: :attr:`failure` says why) run here."""
        if self._child is None:
            return self.task()
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            status, value = "error", "the second process ended without an answer"
        finally:
            self._conn.close()
            self._child.join()
            self._child = None
        if status == "ok":
            return value
        self.failure = str(value).strip().splitlines()[-1]
        return self.task()


__all__ = ["Forked", "second_process_possible"]
