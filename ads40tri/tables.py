"""CSV tables with messages that name the file, the row and what was expected."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .errors import InputError


def read_table(path: Path, required: dict, optional: dict | None = None) -> dict:
    """Read a CSV file with a header into typed numpy columns.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    required, optional : dict of str to type
        Column name -> ``float``, ``int`` or ``str``. Optional columns that
        are absent are missing from the result.

    Returns
    -------
    dict of str to numpy.ndarray
        Columns, plus ``"_row"``: the 1-based data row of each record.

    Raises
    ------
    InputError
        Missing file, missing column, a wrong number of fields, or a value
        that is not a finite number where one is expected.
    """
    optional = optional or {}
    if not path.is_file():
        raise InputError("file not found", path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise InputError("the file is empty; expected a header row", path) from None
        records = [r for r in reader if r and any(field.strip() for field in r)]
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(
            f"missing column {missing[0]!r}; expected columns: {', '.join(list(required) + list(optional))}", path
        )
    for i, rec in enumerate(records):
        if len(rec) != len(header):
            raise InputError(f"{len(rec)} fields, expected {len(header)} ({', '.join(header)})", path, i + 1)
    out = {"_row": np.arange(1, len(records) + 1)}
    for name, kind in {**required, **{k: v for k, v in optional.items() if k in header}}.items():
        j = header.index(name)
        raw = [rec[j].strip() for rec in records]
        out[name] = _convert(raw, kind, name, path)
    return out


def _convert(raw: list, kind, name: str, path: Path) -> np.ndarray:
    if kind is str:
        for i, v in enumerate(raw):
            if not v:
                raise InputError(f"column {name!r} is empty; expected a name", path, i + 1)
        return np.array(raw, dtype=object)
    try:
        values = np.array(raw, dtype=float)
    except ValueError:
        values = None
    if values is None or not np.all(np.isfinite(values)):
        for i, v in enumerate(raw):
            try:
                x = float(v)
            except ValueError:
                x = None
            if x is None or not np.isfinite(x):
                raise InputError(f"column {name!r} has {v!r}; expected a finite number", path, i + 1)
    if kind is int:
        frac = np.nonzero(values != np.round(values))[0]
        if frac.size:
            raise InputError(f"column {name!r} has {raw[frac[0]]!r}; expected a whole number", path, int(frac[0]) + 1)
        return values.astype(np.int64)
    return values


def write_table(path: Path, columns: dict, formats: dict | None = None) -> None:
    """Write columns (equal length) to a CSV file with a header."""
    formats = formats or {}
    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    cols = []
    for name in names:
        values = columns[name]
        fmt = formats.get(name)
        if fmt is None:
            cols.append([str(v) for v in values])
        else:
            cols.append([fmt % v for v in values])
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(names) + "\n")
        fh.writelines(",".join(row) + "\n" for row in zip(*cols)) if n else None


def fsync_dir(path: Path) -> None:
    """Flush a directory entry to disk where the platform allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
