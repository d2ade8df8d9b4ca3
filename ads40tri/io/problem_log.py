"""Input problems collected while a block folder is read, instead of the first one raised.

The readers of a block take an optional :class:`ProblemLog`. Without one
they raise the first :class:`~ads40tri.errors.InputError`, as the
adjustment wants (and as fast as ever: nothing is collected). With one,
every file is read even after another failed, each bad row of a file is
logged (:data:`ROWS_PER_PROBLEM` per file, column and problem, then one
line counting the rest) and left out, and the log notes what could not be
read, so that the checks of the block (:mod:`ads40tri.model.checks`) do
not report problems that only follow from it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from ads40tri.errors import InputError

ROWS_PER_PROBLEM = 20  # rows listed per file, column and problem; the others are counted in one more line
T = TypeVar("T")


@dataclass
class ProblemLog:
    """The problems found while reading a block, and what they left unread."""

    errors: list[InputError] = field(default_factory=list)  # every problem, in the order of reading
    points: set[str] = field(default_factory=set)  # point ids with an observation or control entry not read
    strips: set[str] = field(default_factory=set)  # strips with an entry, a trajectory or observations not read
    lost_strips: set[str] = field(default_factory=set)  # strips left out (entry or trajectory not read)
    files: set[str] = field(default_factory=set)  # trajectory files read with rows left out

    def problems(self) -> list[InputError]:
        """Every problem once, in the order of reading (a file read by two readers, e.g. a geographic trajectory
        and its quality columns, gives a bad record's problem twice)."""
        return list({(str(e.path), str(e)): e for e in self.errors}.values())

    def attempt(self, read: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
        """``read(*args, **kwargs)``, or None with its :class:`InputError` logged."""
        try:
            return read(*args, **kwargs)
        except InputError as exc:
            self.errors.append(exc)
            return None


def attempt(log: ProblemLog | None, read: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
    """``read(*args, **kwargs)``: its error raised without a log, logged (and None returned) with one."""
    return read(*args, **kwargs) if log is None else log.attempt(read, *args, **kwargs)


def report(log: ProblemLog | None, error: InputError) -> None:
    """Raise ``error`` without a log, else log it."""
    if log is None:
        raise error
    log.errors.append(error)


def report_rows(log: ProblemLog | None, bad: Sequence[int] | np.ndarray, error: Callable[[int], InputError]) -> None:
    """The problem of each index in ``bad`` (``error(i)``): the first raised without a log; with one, the first
    :data:`ROWS_PER_PROBLEM` logged and the others counted in one line."""
    if len(bad) == 0:
        return
    if log is None:
        raise error(int(bad[0]))
    shown = [error(int(i)) for i in bad[:ROWS_PER_PROBLEM]]
    log.errors.extend(shown)
    more = len(bad) - len(shown)
    if more > 0:
        first = shown[0]
        where = f" as row {first.row}" if first.row is not None else ""
        log.errors.append(InputError(f"... and {more} more rows with the same problem{where}: {first.detail}",
                                     first.path))


def keep_rows(cols: dict[str, np.ndarray], keep: np.ndarray) -> dict[str, np.ndarray]:
    """The rows of a table's columns (:func:`ads40tri.io.tables.read_table`) where ``keep`` is true."""
    return {name: values[keep] for name, values in cols.items()}


def readable_rows(cols: dict[str, np.ndarray], log: ProblemLog | None, names: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """The columns without the rows that could not be read (``"_bad"``, set by ``read_table`` with a log);
    the values of columns ``names`` (``point_id``, ``strip``) of those rows are noted in the log."""
    bad = cols.pop("_bad", None)
    if log is None or bad is None or not bad.any():
        return cols
    note_rows(cols, bad, log, names)
    return keep_rows(cols, ~bad)


def increasing_rows(t: np.ndarray) -> np.ndarray:
    """The samples to keep so that the times increase strictly: those later than every sample before them
    (a mask)."""
    return t > np.maximum.accumulate(np.concatenate(([-np.inf], t[:-1]))) if t.size else np.ones(0, dtype=bool)


def note_rows(cols: dict[str, np.ndarray], rows: np.ndarray, log: ProblemLog, names: Sequence[str]) -> None:
    """Note the points and strips of the rows ``rows`` (a mask) as not read in full."""
    for name in names:
        if name in cols:
            target = log.points if name == "point_id" else log.strips
            target.update(str(v) for v in cols[name][rows] if v != "")


__all__ = ["ROWS_PER_PROBLEM", "ProblemLog", "attempt", "increasing_rows", "keep_rows", "note_rows", "readable_rows", "report",
           "report_rows"]
