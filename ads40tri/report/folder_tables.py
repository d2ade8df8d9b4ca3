"""The tables of a results folder read back as numpy columns, from CSV or from their binary form.

Column kinds: :data:`NUMBER` (float; empty or ``nan`` gives NaN),
:data:`INT`, :data:`TEXT` (may be empty) and :data:`BOOL` (``true`` /
``false``). A plain CSV file is read a column at a time
(numpy's C reader, :func:`numpy.loadtxt`, else
:func:`ads40tri.io.tables.plain_columns`), any other record by record; all
give the same columns. The plots and the report read a results folder
through :func:`read_csv` and :func:`read_results_table`.
"""

from __future__ import annotations

import csv
import functools
import io
import warnings
from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ads40tri.errors import InputError
from ads40tri.io.tables import BINARY_SUFFIX, plain_columns, read_binary_table, read_text

NUMBER, INT, TEXT, BOOL = "number", "int", "text", "bool"  # column kinds of the results tables
# text that keeps a file from numpy's C reader: quotes, whitespace (stripped by the csv module), carriage returns
_NOT_PARSED = ('"', " ", "\t", "\r", "\x0b", "\x0c", "\x00")


def read_csv(path: str | PathLike[str], columns: Mapping[str, str], step: int = 1) -> dict[str, np.ndarray]:
    """Read the named ``columns`` of a CSV file (other columns are ignored).

    Kinds: ``number`` (float; empty or ``nan`` gives NaN), ``int``, ``text``
    (may be empty), ``bool`` (``true`` / ``false``). With ``step`` > 1, only
    every ``step``-th record and the last one are read (and checked). A
    plain file is read a column at a time (:func:`ads40tri.io.tables.plain_columns`),
    any other record by record; both give the same columns.

    Raises
    ------
    InputError
        Missing file or column, or a value of the wrong kind (naming the row).
    """
    text = read_text(Path(path))
    parsed = parsed_columns(Path(path), text, columns) if step == 1 else None
    if parsed is not None:
        return parsed
    convert = lambda header: None if any(c not in header for c in columns) else {  # noqa: E731
        c: functools.partial(_plain_column, kind=kind) for c, kind in columns.items()}
    plain = plain_columns(_every_step(text, step), convert) if step > 1 else plain_columns(text, convert)
    if plain is not None:
        return {c: plain[c] for c in columns}
    reader = csv.reader(io.StringIO(text, newline=""))
    header = [h.strip() for h in next(reader, [])]
    missing = [c for c in columns if c not in header]
    if missing:
        raise InputError(f"missing column {missing[0]!r}; expected columns: {', '.join(columns)}", path)
    index = {c: header.index(c) for c in columns}
    records = [(rec, reader.line_num - 1) for rec in reader if any(f.strip() for f in rec)]
    if step > 1:
        records = [r for i, r in enumerate(records) if i % step == 0 or i == len(records) - 1]
    raw: dict[str, list[tuple[str, int]]] = {c: [] for c in columns}
    for rec, row in records:
        if len(rec) != len(header):
            raise InputError(f"{len(rec)} fields, expected {len(header)}", path, row)
        for c, j in index.items():
            raw[c].append((rec[j].strip(), row))
    return {c: _column(raw[c], kind, c, path) for c, kind in columns.items()}


def parsed_columns(path: Path, text: str, columns: Mapping[str, str]) -> dict[str, np.ndarray] | None:
    """The ``columns`` of a plain CSV file parsed by numpy's C reader (:func:`numpy.loadtxt`), or None.

    ``text`` is the file's content (as :func:`ads40tri.io.tables.read_text`
    gives it). None (the caller reads the file otherwise, naming the row
    of an error) unless the text is ASCII without quotes or whitespace,
    the header names every column once, every line has the fields of the
    header, and every value is of its column's kind (no empty number).
    The last column is always parsed: every line then has at least the
    fields of the header, and the count of commas makes it exactly that.
    """
    body_at = text.find("\n") + 1
    header = text[:body_at].rstrip("\n").split(",")
    n_lines = text.count("\n", body_at) + (not text.endswith("\n"))
    if (not body_at or n_lines < 1 or not text.isascii() or any(s in text for s in _NOT_PARSED)
            or len(set(header)) != len(header) or any(c not in header for c in columns)
            or text.count(",", body_at) != n_lines * (len(header) - 1)):
        return None
    groups = {dtype: [c for c, k in columns.items() if k == kind] for kind, dtype in ((NUMBER, float), (INT, np.int64))}
    texts = [c for c in columns if columns[c] in (TEXT, BOOL)]
    last = [] if header[-1] in columns else [header[-1]]
    out: dict[str, np.ndarray] = {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning of the reader (e.g. an empty file) gives up too
            for dtype, names in groups.items():
                if names:
                    values = _loaded(path, [header.index(c) for c in names], dtype)
                    out.update({c: values[:, j].copy() for j, c in enumerate(names)})
            strings = _loaded(path, [header.index(c) for c in texts + last], str) if texts or last else None
    except (ValueError, Warning):  # (numpy < 2 warns, not raises, on "1.0" read as an integer)
        return None
    for j, c in enumerate(texts):
        assert strings is not None
        if columns[c] == TEXT:
            out[c] = strings[:, j].astype(object)
            continue
        out[c] = strings[:, j] == "true"
        if not np.all(out[c] | (strings[:, j] == "false")):
            return None
    if any(len(v) != n_lines for v in out.values()) or (strings is not None and len(strings) != n_lines):
        return None  # blank lines, which the reader skips
    return {c: out[c] for c in columns}


def _loaded(path: Path, usecols: list[int], dtype: type) -> np.ndarray:
    """Columns ``usecols`` of a CSV file with a header line, as a 2-d array of ``dtype`` (ValueError: a bad value)."""
    return np.loadtxt(path, dtype=dtype, delimiter=",", skiprows=1, usecols=usecols, comments=None,
                      encoding="utf-8-sig", ndmin=2)


def _every_step(text: str, step: int) -> str:
    """The header, every ``step``-th record and the last record of a CSV text (lines as written, no blank line
    in the middle; otherwise the whole file is read, record by record, naming the row of an error)."""
    lines = text.rstrip("\r\n").split("\n")
    if len(lines) <= 2:
        return text
    records = lines[1::step]
    if (len(lines) - 2) % step:
        records.append(lines[-1])
    return "\n".join([lines[0], *records])


def _plain_column(raw: list[str], kind: str) -> np.ndarray | None:
    """A column of :func:`read_csv` from a plain file, or None if a value is not of its kind."""
    if kind == TEXT:
        return np.array(raw, dtype=object)
    try:
        if kind == INT:
            return np.array([int(v) for v in raw], dtype=np.int64)
        if kind == NUMBER:
            return np.array([v or "nan" for v in raw] if "" in raw else raw, dtype=float)
    except (ValueError, OverflowError):
        return None
    values = np.array(raw)
    true = values == "true"
    return true if np.all(true | (values == "false")) else None


def _column(values: list[tuple[str, int]], kind: str, name: str, path: str | PathLike[str]) -> np.ndarray:
    """One column of :func:`read_csv` converted to its kind."""
    out: list[object] = []
    for text, row in values:
        try:
            if kind == TEXT:
                out.append(text)
            elif kind == BOOL:
                out.append({"true": True, "false": False}[text.lower()])
            elif kind == INT:
                out.append(int(text))
            else:
                out.append(float(text) if text else np.nan)
        except (KeyError, ValueError):
            raise InputError(f"column {name!r} has {text!r}; expected {'a number' if kind != BOOL else 'true or false'}",
                             path, row) from None
    dtype = {TEXT: object, BOOL: bool, INT: np.int64, NUMBER: float}[kind]
    return np.array(out, dtype=dtype)


def read_results_table(folder: str | PathLike[str], stem: str, columns: Mapping[str, str],
                       step: int = 1) -> dict[str, np.ndarray]:
    """A table of a results folder that may be binary: ``<stem>.csv``, or ``<stem>.npz`` where there is no CSV.

    The columns as :func:`read_csv` gives them (every ``step``-th record
    and the last); the binary form is the one ``ads40tri adjust
    --large-tables npz`` writes (:func:`ads40tri.io.tables.write_table`).
    """
    folder = Path(folder)
    binary = folder / f"{stem}{BINARY_SUFFIX}"
    if (folder / f"{stem}.csv").exists() or not binary.exists():
        return read_csv(folder / f"{stem}.csv", columns, step)
    table = read_binary_table(binary, list(columns))
    n = len(next(iter(table.values()))) if table else 0
    if step <= 1:
        return as_kinds(table, columns)
    keep = np.unique(np.r_[0:n:step, n - 1]) if n else np.zeros(0, np.int64)
    return as_kinds({c: v[keep] for c, v in table.items()}, columns)


def as_kinds(table: Mapping[str, npt.ArrayLike], spec: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Columns of a table computed in memory, in the kinds of ``spec`` (as :func:`read_csv` gives them)."""
    out: dict[str, np.ndarray] = {}
    for name, kind in spec.items():
        values = np.asarray(table[name])
        if kind == NUMBER and values.dtype.kind in "fiub":
            out[name] = values.astype(float)
        elif kind == NUMBER:
            out[name] = np.array([np.nan if v is None or v == "" else float(v) for v in values], dtype=float)
        elif kind == BOOL and values.dtype.kind == "b":
            out[name] = values.copy()
        elif kind == BOOL:
            out[name] = np.array([v is True or str(v).lower() == "true" for v in values], dtype=bool)
        elif kind == INT:
            out[name] = values.astype(np.int64)
        elif values.dtype.kind == "U":  # numpy text: the same str objects as str() of each, made in C
            out[name] = values.astype(object)
        else:
            out[name] = np.array([str(v) for v in values], dtype=object)
    return out


__all__ = ["BOOL", "INT", "NUMBER", "TEXT", "as_kinds", "parsed_columns", "read_csv", "read_results_table"]
