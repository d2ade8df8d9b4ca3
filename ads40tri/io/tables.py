"""CSV tables with messages that name the file, the row and what was expected.

Reading and writing are vectorised over whole columns. A *plain* file (ASCII,
no quotes, no whitespace in fields, no blank lines, a header and records of
equal length) is split into columns by ``str.split`` and converted by numpy
a column at a time; any other file, and any file with an error in it, goes
through :mod:`csv` record by record, which gives the messages that name the
row. Both give the same columns for the same file (``tests/test_tables.py``).
Writing makes whole columns into byte matrices (:mod:`ads40tri.io.csv_text`:
fixed-point numbers, integers, the shortest text of float64 times, ASCII
text), else formats a block of rows
with one ``%`` template (C speed); both give the same text as :mod:`csv`
does (fields that need quotes go through it).
"""

from __future__ import annotations

import csv
import functools
import io
import math
import os
import re
from collections.abc import Callable, Collection, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np

from ads40tri.errors import InputError
from ads40tri.io.arrow_tables import read_arrow_table
from ads40tri.io.csv_text import column_bytes, rows_text, shortest_repr, text_bytes
from ads40tri.io.problem_log import ProblemLog, report_rows

MAYBE_FLOAT = "float or nan"  # column kind: a number, or empty / "nan" for not available
# column format: the shortest text that reads back as the same float64 (Python's repr); for times
FLOAT64 = "float64 exact"
BINARY_SUFFIX = ".npz"  # the binary columnar form of a table (:func:`write_table` with ``binary=True``)
# text that makes a file not plain (read by the csv module instead): quotes, whitespace, blank lines,
# a line that starts with an empty field, control characters
_NOT_PLAIN = ('"', " ", "\t", "\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x1f", "\x00", "\x01", "\x02", "\n\n", "\n,")
_CHUNK = 1 << 22  # characters of a plain file split at a time (bounds the memory of the split fields)
_ROWS_PER_BLOCK = 20_000  # rows formatted by one template when writing
_ROWS_PER_MATRIX = 100_000  # rows made into byte matrices at once when writing (about 10 MB of text)
_MATRIX_FROM_ROWS = 1_000  # fewer rows are written by the % operator: a byte matrix costs some 0.35 ms a column
# whatever its rows (10 columns of 150 rows: 4.3 ms CPU as matrices, 1.3 ms by %; even at about 1,000 rows)
_SHORT = 2  # in read_table's marks of bad rows with a log: a record with the wrong number of fields
_ONE_FORMAT = re.compile(r"%[-+ #0]*\d*(?:\.\d+)?[diouxXeEfFgG]")  # a format that is one conversion only


def read_table(path: Path, required: Mapping[str, type | str],
               optional: Mapping[str, type | str] | None = None,
               log: ProblemLog | None = None) -> dict[str, np.ndarray]:
    """Read a CSV file with a header into typed numpy columns.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    required, optional : dict of str to type
        Column name -> ``float``, ``int``, ``str`` or :data:`MAYBE_FLOAT`.
        Optional columns that are absent are missing from the result.
    log : ProblemLog or None
        With a log, each bad row (a wrong number of fields, a bad value) is
        logged instead of raised, the values of the file that can be read
        are returned, and ``"_bad"`` marks the rows with a problem (their
        bad values are nan, 0 or empty; the key may be absent when there is
        none). Problems of the whole file are raised as without a log.

    Returns
    -------
    dict of str to numpy.ndarray
        Columns, plus ``"_row"``: the row of each record in the file (the
        header is row 0, the line after it row 1; blank lines are skipped
        but keep their row numbers).

    Raises
    ------
    InputError
        Missing or unreadable file, text that is not UTF-8, a missing or
        repeated column, a wrong number of fields, or a value that is not a
        finite number where one is expected (without a log: the first).
    """
    optional = optional or {}
    fast = read_arrow_table(path, required, optional)  # a large plain file without errors, parsed by pyarrow
    if fast is not None:
        return fast
    text = read_text(path)
    plain = _plain_table(text, required, optional)
    if plain is not None:
        return plain
    header, records, rows = _read_records(path, text)
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(
            f"missing column {missing[0]!r}; expected columns: {', '.join(list(required) + list(optional))}", path
        )
    repeated = [c for i, c in enumerate(header) if c in header[:i]]
    if repeated:
        raise InputError(f"column {repeated[0]!r} appears twice in the header", path)
    n = len(header)
    short = [i for i, rec in enumerate(records) if len(rec) != n]
    report_rows(log, short, lambda i: InputError(f"{len(records[i])} fields, expected {n} ({', '.join(header)})",
                                                 path, rows[i]))
    bad = np.zeros(len(records), dtype=np.int8)  # with a log: 1 where a value is bad, 2 where the record is
    for i in short:
        records[i], bad[i] = (records[i] + [""] * n)[:n], _SHORT
    out: dict[str, np.ndarray] = {"_row": np.array(rows, dtype=np.int64)}
    for name, kind in _kinds(header, required, optional).items():
        j = header.index(name)
        raw = [rec[j].strip() for rec in records]
        out[name] = _convert(raw, kind, name, path, out["_row"], log, bad)
    if log is not None:
        out["_bad"] = bad > 0
    return out


def _kinds(header: list[str], required: Mapping[str, type | str],
           optional: Mapping[str, type | str]) -> dict[str, type | str]:
    """The columns to read: the required ones and the optional ones the header has."""
    return {**required, **{k: v for k, v in optional.items() if k in header}}


def read_header(path: Path) -> list[str]:
    """The column names of a CSV file (raises :class:`InputError` like :func:`read_table`)."""
    text = read_text(path)
    end = text.find("\n")
    if end >= 0 and '"' not in text[:end]:  # the header is the first line: the csv module reads only that
        text = text[: end + 1]
    return _read_records(path, text, header_only=True)[0]


def read_text(path: Path) -> str:
    """The content of a UTF-8 text file.

    Raises
    ------
    InputError
        If the file is missing, unreadable or not UTF-8 (naming the row,
        counted from 0 at the first line, of the first bad byte).
    """
    if not path.is_file():
        raise InputError("file not found", path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        row = data[: exc.start].count(b"\n")
        raise InputError(f"not UTF-8 text (byte 0x{data[exc.start]:02x}); save the file as UTF-8", path, row) from None


def _read_records(path: Path, text: str, header_only: bool = False) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, non-blank records and the row (line number - 1) of each record."""
    reader = csv.reader(io.StringIO(text, newline=""))
    records, rows = [], []
    try:
        header = [h.strip() for h in next(reader, [])]
        for rec in () if header_only else reader:
            if rec and any(field.strip() for field in rec):
                records.append(rec)
                rows.append(reader.line_num - 1)
    except csv.Error as exc:
        raise InputError(f"not a valid CSV file: {exc}", path, max(reader.line_num - 1, 0)) from None
    if not any(header):
        raise InputError("the first line is empty; expected a header row", path)
    return header, records, rows


def _plain_table(text: str, required: Mapping[str, type | str],
                 optional: Mapping[str, type | str]) -> dict[str, np.ndarray] | None:
    """The columns of a plain file without errors, split and converted a column at a time; else None.

    None sends the file to the record-by-record reader, which reads what
    is not plain and names the row of an error; so this path only has to
    recognise, never to explain.
    """
    def converters(header: list[str]) -> dict[str, Converter] | None:
        if any(c not in header for c in required):
            return None
        kinds = _kinds(header, required, optional)
        return {name: functools.partial(_plain_values, kind=kind) for name, kind in kinds.items()}

    return plain_columns(text, converters)


Converter: TypeAlias = Callable[[list[str]], "np.ndarray | None"]
"""Raw fields of a column (a piece of the file) -> their values, or None if one is not what the column holds."""


def plain_columns(text: str, converters: Callable[[list[str]], Mapping[str, Converter] | None],
                  step: int = 1) -> dict[str, np.ndarray] | None:
    """The columns of a plain CSV text, split a piece at a time and converted a column at a time.

    Parameters
    ----------
    text : str
        The file's content.
    converters : callable
        ``converters(header)``: column name -> converter of its raw fields
        (list of str -> numpy array, or None to give up), or None to give up.
    step : int
        Read every ``step``-th record and the last one (1: all).

    Returns
    -------
    dict of str to numpy.ndarray or None
        The columns and ``"_row"`` (the row of each record, the header
        being row 0), or None if the text is not plain (quotes, whitespace,
        blank lines, a line that starts with an empty field, lines of
        unequal length, a repeated name in the header), or a converter gave up.
    """
    if "\r" in text:
        text = text.replace("\r\n", "\n")
    text = text.rstrip("\n")
    if "\r" in text or not text.isascii() or text.startswith(",") or any(s in text for s in _NOT_PLAIN):
        return None
    head, _, body = text.partition("\n")
    header = head.split(",")
    if not body or not any(header) or len(set(header)) != len(header):
        return None
    convert = converters(header)
    if convert is None:
        return None
    wanted = {header.index(name): name for name in convert}
    parts: dict[str, list[np.ndarray]] = {name: [] for name in convert}
    rows, first, last = [], 0, body.count("\n")  # the index of the first line of a piece, of the last line
    for chunk in _chunks(body):
        index = np.arange(first, first + chunk.count("\n") + 1)
        first += index.size
        if step > 1:
            keep = np.flatnonzero((index % step == 0) | (index == last))
            if not keep.size:
                continue
            lines = chunk.split("\n")
            chunk, index = "\n".join([lines[i] for i in keep]), index[keep]
        columns = _split_plain(chunk, len(header), set(wanted))
        if columns is None:
            return None
        for j, name in wanted.items():
            values = convert[name](columns[j])
            if values is None:
                return None
            parts[name].append(values)
        rows.append(index + 1)
    return {"_row": np.concatenate(rows), **{name: np.concatenate(parts[name]) for name in convert}}


def _plain_values(raw: list[str], kind: type | str) -> np.ndarray | None:
    """A column of :func:`read_table` from a plain file, or None if a value is not what :func:`_convert` accepts."""
    if kind is str:
        return None if "" in raw else np.array(raw, dtype=object)
    values = _plain_numbers(raw, kind)
    return values.astype(np.int64) if values is not None and kind is int else values


def _chunks(body: str) -> Iterator[str]:
    """Pieces of about :data:`_CHUNK` characters that end at the end of a line."""
    start = 0
    while start < len(body):
        end = body.find("\n", start + _CHUNK)
        end = len(body) if end < 0 else end
        yield body[start:end]
        start = end + 1


def _split_plain(chunk: str, n_cols: int, wanted: set[int]) -> list[list[str]] | None:
    """The fields of whole lines (ASCII), column by column (those not ``wanted`` left empty); None unless every
    line has ``n_cols`` fields.

    The commas of each line are counted by numpy on the bytes (the commas
    before each line end, by a search in the sorted comma positions), then
    the text is split once with the line ends made into commas.
    """
    data = np.frombuffer(chunk.encode("ascii"), np.uint8)
    commas = np.flatnonzero(data == 44)
    bounds = np.concatenate(([0], np.flatnonzero(data == 10), [data.size]))
    if np.any(np.diff(np.searchsorted(commas, bounds)) != n_cols - 1):
        return None
    fields = chunk.replace("\n", ",").split(",")
    return [fields[j::n_cols] if j in wanted else [] for j in range(n_cols)]


def _plain_numbers(raw: list[str], kind: type | str) -> np.ndarray | None:
    """A numeric column of a plain file, or None if a value is not what :func:`_convert` accepts."""
    if kind == MAYBE_FLOAT and "" in raw:
        raw = [v or "nan" for v in raw]
    try:
        values = np.array(raw, dtype=float)
    except ValueError:
        return None
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size and (kind != MAYBE_FLOAT or any(raw[i].lower() != "nan" for i in bad)):
        return None
    if kind is int and np.any(values != np.round(values)):
        return None
    return values


def _convert(raw: list[str], kind: type | str, name: str, path: Path, rows: np.ndarray,
             log: ProblemLog | None = None, bad: np.ndarray | None = None) -> np.ndarray:
    """A column of :func:`read_table` from its raw fields: raises at the first bad value without a log; with
    one, logs every bad value (of the records not marked short in ``bad``), marks its row in ``bad`` and gives
    it the value nan (0 for whole numbers)."""
    def flag(found: list[int] | np.ndarray, expected: str) -> None:
        found = [int(i) for i in found if bad is None or bad[i] != _SHORT]
        what = "is empty" if expected == "a name" else "has {!r}"
        report_rows(log, found, lambda i: InputError(f"column {name!r} {what.format(raw[i])}; expected {expected}",
                                                     path, int(rows[i])))
        if bad is not None:
            bad[found] = np.maximum(bad[found], 1)

    if kind is str:
        if "" in raw:
            flag([i for i, v in enumerate(raw) if v == ""], "a name")
        return np.array(raw, dtype=object)
    if kind == MAYBE_FLOAT:
        raw = ["nan" if v.lower() in ("", "nan") else v for v in raw]
    values: np.ndarray | None
    try:
        values = np.array(raw, dtype=float)
    except ValueError:
        values = None
    if values is None or not np.all(np.isfinite(values)):
        numbers = [_number(v, kind) for v in raw]
        flag([i for i, x in enumerate(numbers) if x is None], "a finite number")
        values = np.array([np.nan if x is None else x for x in numbers], dtype=float)
    if kind is int:
        frac = np.nonzero(np.isfinite(values) & (values != np.round(values)))[0]
        flag(frac, "a whole number")
        return np.where(np.isfinite(values) & (values == np.round(values)), values, 0).astype(np.int64)
    return values


def _number(value: str, kind: type | str) -> float | None:
    """The number of a field, or None if it is not a finite number (nan counts where the column allows it)."""
    try:
        x = float(value)
    except ValueError:
        return None
    if math.isfinite(x) or (kind == MAYBE_FLOAT and value == "nan"):
        return x
    return None


def write_table(path: str | os.PathLike[str], columns: Mapping[str, Collection[object]],
                formats: Mapping[str, str] | None = None, binary: bool = False) -> Path:
    """Write columns (equal length) to a CSV file with a header, or to its binary columnar form.

    ``formats`` maps a column to a ``%`` format, or to :data:`FLOAT64` for
    the shortest text that reads back bit-identical (times); columns without
    one are written with ``str``. With ``binary``, the columns go unrounded
    into a NumPy ``.npz`` file beside the name (``path`` with the suffix
    :data:`BINARY_SUFFIX`): numbers as float64 or int64, text as unicode
    arrays, ``true`` / ``false`` columns as booleans; :func:`read_binary_table`
    reads it.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = Path(path)
    if binary:
        return _write_binary(path.with_suffix(BINARY_SUFFIX), columns)
    formats = formats or {}
    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    matrices = n >= _MATRIX_FROM_ROWS  # (the same bytes either way)
    if len(names) < 2 or not ((matrices and _write_vectorised(path, names, columns, formats, n)) or _write_blocks(
            path, names, [_cells(columns[c], formats.get(c)) for c in names], n)):
        _write_csv(path, columns, formats)
    return path


def _write_vectorised(path: Path, names: list[str], columns: Mapping[str, Collection[object]],
                      formats: Mapping[str, str], n: int) -> bool:
    """Write the table as byte matrices of whole columns (:mod:`ads40tri.io.csv_text`); False (nothing written)
    if a field or a name needs quotes, or is not ASCII."""
    if n == 0 or any(c in name for name in names for c in ',"\r\n'):
        return False
    arrays = [_as_array(columns[c]) for c in names]
    blocks = []
    for start in range(0, n, _ROWS_PER_MATRIX):
        fields = []
        for name, arr in zip(names, arrays):
            part = arr[start : start + _ROWS_PER_MATRIX]
            fmt = formats.get(name)
            field = shortest_repr(part) if fmt == FLOAT64 and part.dtype == np.float64 else column_bytes(part, fmt)
            if field is None:  # formatted by Python, then checked like any text
                field = text_bytes(_python_text(part, fmt))
                if field is None:
                    return False
            fields.append(field)
        blocks.append(rows_text(fields))
    with open(path, "wb") as fh:
        fh.write((",".join(names) + "\n").encode("ascii"))
        fh.writelines(blocks)
    return True


def _as_array(values: Collection[object]) -> np.ndarray:
    """A column as a numpy array (other collections as an array of objects)."""
    return values if isinstance(values, np.ndarray) else np.asarray(list(values), dtype=object)


def _python_text(values: np.ndarray, fmt: str | None) -> list[str]:
    """The fields of a column as :func:`_cells` makes them, one Python string each."""
    field, cells = _cells(values, fmt)
    if field == "%r":
        return list(map(repr, cells))
    if field == "%s":
        return list(map(str, cells))
    return [field % v for v in cells]


def _cells(values: Collection[object], fmt: str | None) -> tuple[str, list]:
    """The template field (``%s``, ``%r`` or the format) and the values it formats, as Python objects."""
    arr = values if isinstance(values, np.ndarray) else np.asarray(list(values), dtype=object)
    native = arr.dtype.kind in "biuUO" or arr.dtype == np.float64  # tolist() gives objects whose str() is the same
    if fmt is None:
        return "%s", arr.tolist() if native else [str(v) for v in arr]
    if fmt == FLOAT64:
        return "%r", arr.tolist() if arr.dtype == np.float64 else [float(v) for v in arr]
    if _ONE_FORMAT.fullmatch(fmt):
        return fmt, arr.tolist()
    return "%s", [fmt % v for v in arr]


def _write_blocks(path: Path, names: list[str], cells: list[tuple[str, list]], n: int) -> bool:
    """Write header and rows, a block of rows per ``%`` template; False (nothing written) if a field needs quotes."""
    template = ",".join(field for field, _ in cells) + "\n"
    values = [v for _, v in cells]
    k = len(values)
    if any(c in name for name in names for c in ',"\r\n'):
        return False  # csv quotes the name
    blocks = []
    for start in range(0, n, _ROWS_PER_BLOCK):
        m = min(_ROWS_PER_BLOCK, n - start)
        args: list[object] = [None] * (m * k)
        for j, col in enumerate(values):
            args[j::k] = col[start : start + m]
        text = (template * m) % tuple(args)
        if text.count(",") != m * (k - 1) or text.count("\n") != m or '"' in text or "\r" in text:
            return False  # a field with a comma, a quote or a line break: csv quotes it
        blocks.append(text)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(names) + "\n")
        fh.writelines(blocks)
    return True


def _write_csv(path: Path, columns: Mapping[str, Collection[object]], formats: Mapping[str, str]) -> None:
    """The record-by-record writer, for tables with fields that need quotes (the csv module quotes them)."""
    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    cols = []
    for name in names:
        values = columns[name]
        fmt = formats.get(name)
        if fmt is None:
            cols.append([str(v) for v in values])
        elif fmt == FLOAT64:
            cols.append([repr(float(v)) for v in values])  # type: ignore[arg-type]
        else:
            cols.append([fmt % v for v in values])
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")  # quotes fields that hold commas or quotes
        writer.writerow(names)
        if n:
            writer.writerows(zip(*cols))


def _write_binary(path: Path, columns: Mapping[str, Collection[object]]) -> Path:
    """The columns into a NumPy ``.npz`` file: numbers as they are, everything else as unicode text."""
    arrays: dict[str, Any] = {}
    for name, values in columns.items():
        arr = values if isinstance(values, np.ndarray) else np.asarray(list(values), dtype=object)
        arrays[name] = arr if arr.dtype.kind in "biufU" else np.array([str(v) for v in arr], dtype=str)
    with open(path, "wb") as fh:
        np.savez(fh, allow_pickle=False, **arrays)
    return path


def read_binary_table(path: Path, columns: Collection[str]) -> dict[str, np.ndarray]:
    """The named columns of a table written by :func:`write_table` with ``binary=True``.

    Raises
    ------
    InputError
        If the file is missing or not such a table, or lacks a column.
    """
    if not path.is_file():
        raise InputError("file not found", path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [c for c in columns if c not in data.files]
            if missing:
                raise InputError(f"missing column {missing[0]!r}; expected columns: {', '.join(columns)}", path)
            return {c: data[c] for c in columns}
    except (OSError, ValueError) as exc:  # not a zip of .npy arrays, or an array that needs pickles
        raise InputError(f"not a binary table (.npz of numpy arrays): {exc}", path) from None


__all__ = ["BINARY_SUFFIX", "FLOAT64", "MAYBE_FLOAT", "Converter", "plain_columns", "read_binary_table", "read_header",
           "read_table", "read_text", "write_table"]
