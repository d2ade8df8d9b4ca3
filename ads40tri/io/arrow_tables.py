"""Large plain CSV tables parsed by pyarrow's CSV reader: the fast path of :func:`ads40tri.io.tables.read_table`.

A file takes this path when it is at least :data:`ARROW_MIN_BYTES` long,
ASCII without quotes, whitespace or the control characters the own path
refuses as not plain, with a header of distinct names and records of its length, and every value read is one
:func:`~ads40tri.io.tables.read_table`'s own path reads the same: names not
empty, numbers finite. pyarrow's parser and Python's ``float`` both round a
decimal number correctly, so a number either parses to the same float64 or
not at all; whole numbers are parsed as float64 and converted as the own
path converts them (``tests/test_arrow_tables.py`` holds both paths to the
same bits). For any other file (blank lines, empty fields, ``nan``,
``1_000`` ...) :func:`read_arrow_table` returns None and the caller reads
the file its own way, which names the file and row of an error.

On the 48 MB ``image_points.csv`` of the ``huge`` preset this takes about
0.4 s where the own path takes 2-3 s (``docs/benchmarks.md``). pyarrow is
imported at the first large file (about 0.1 s), not with the package, so
commands that read no large table do not pay for it.
"""

from __future__ import annotations

import codecs
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

ARROW_MIN_BYTES = 1 << 20  # smaller files: the own path takes < 0.05 s, less than importing pyarrow
# bytes that make a file not plain (as in ads40tri.io.tables): quotes, whitespace, control characters
NOT_PLAIN_BYTES = (b'"', b" ", b"\t", b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e", b"\x1f", b"\x00", b"\x01", b"\x02")
NEWLINE = 0x0A


def read_arrow_table(path: Path, required: Mapping[str, type | str], optional: Mapping[str, type | str] | None = None,
                     min_bytes: int | None = None) -> dict[str, np.ndarray] | None:
    """The columns of a large plain CSV file without errors, as :func:`ads40tri.io.tables.read_table` gives them.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    required, optional : dict of str to type
        Column name -> ``float``, ``int`` or ``str`` (as for ``read_table``;
        any other kind sends the file to the own path).
    min_bytes : int or None
        Files smaller than this are left to the own path (None:
        :data:`ARROW_MIN_BYTES`).

    Returns
    -------
    dict of str to numpy.ndarray or None
        ``"_row"`` (1 .. n, the header being row 0) and the columns
        (float64, int64, or object arrays of ``str``), or None: the file
        is small, unreadable, not plain, or holds a value the own path
        would reject or read otherwise.
    """
    plain = _plain_bytes(path, ARROW_MIN_BYTES if min_bytes is None else min_bytes)
    if plain is None:
        return None
    data, end = plain
    head = data[: data.find(b"\n")].decode("ascii").split(",")
    if not any(head) or len(set(head)) != len(head) or any(c not in head for c in required):
        return None
    kinds = {**required, **{k: v for k, v in (optional or {}).items() if k in head}}
    if not kinds or any(kind not in (float, int, str) for kind in kinds.values()):
        return None
    table = _parse(memoryview(data)[:end], kinds)
    if table is None or table.num_rows != data.count(b"\n", 0, end):  # a row for every line after the header
        return None
    out = {"_row": np.arange(1, table.num_rows + 1, dtype=np.int64)}
    for name, kind in kinds.items():
        values = _values(table.column(name), kind)
        if values is None:
            return None
        out[name] = values
    return out


def _plain_bytes(path: Path, min_bytes: int) -> tuple[bytes, int] | None:
    """The content of a plain file of at least ``min_bytes`` (its line ends made ``\\n``, a byte-order mark
    removed) and where its text ends (before the trailing line ends), if it has a header and a record; else None.

    Blank lines and lines of empty fields are left to pyarrow: a record of
    another length is an error to it, and an empty field of a wanted column
    a null (:func:`_values`).
    """
    try:
        if path.stat().st_size < min_bytes:
            return None
        data = path.read_bytes()
    except OSError:
        return None
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n")
    if b"\r" in data or not data.isascii() or data.startswith(b",") or any(s in data for s in NOT_PLAIN_BYTES):
        return None
    end = len(data)
    while end and data[end - 1] == NEWLINE:
        end -= 1
    return (data, end) if data.find(b"\n", 0, end) >= 0 else None


def _parse(data: memoryview, kinds: Mapping[str, type | str]) -> Any:
    """The wanted columns as a pyarrow table (names dictionary-encoded, numbers as float64; empty fields as
    nulls), or None if pyarrow finds a value it cannot convert or a record of another length."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    names = pa.dictionary(pa.int32(), pa.string())  # a name is made a str once per piece of the file, not per row
    types = {name: names if kind is str else pa.float64() for name, kind in kinds.items()}
    try:
        return pa_csv.read_csv(
            pa.BufferReader(pa.py_buffer(data)),
            read_options=pa_csv.ReadOptions(use_threads=True),  # pyarrow's pool: one thread per core
            parse_options=pa_csv.ParseOptions(quote_char=False, double_quote=False, escape_char=False,
                                              newlines_in_values=False, ignore_empty_lines=False),
            convert_options=pa_csv.ConvertOptions(column_types=types, include_columns=list(types), null_values=[""],
                                                  strings_can_be_null=True, check_utf8=False))
    except pa.ArrowException:
        return None


def _values(column: Any, kind: type | str) -> np.ndarray | None:
    """A pyarrow column as the numpy array the own path gives, or None if a value is one it would reject."""
    if column.null_count:  # an empty field
        return None
    if kind is str:  # the distinct names of each piece made str objects once, then taken for every row
        return np.concatenate([c.dictionary.to_numpy(zero_copy_only=False)[c.indices.to_numpy()] for c in column.chunks])
    values = column.to_numpy()
    if not np.all(np.isfinite(values)):
        return None
    if kind is int:
        if np.any(values != np.round(values)):
            return None
        return values.astype(np.int64)
    return values if values.flags.writeable else values.copy()  # one piece: a view of pyarrow's memory, read-only


__all__ = ["ARROW_MIN_BYTES", "NOT_PLAIN_BYTES", "read_arrow_table"]
