"""CSV text of whole columns at once: fixed-point numbers, integers and plain text as byte matrices (numpy).

Python's ``%`` operator formats about three million numbers a second; the
results of 10^6 observations hold some 3·10^7. Here a column becomes a
matrix of bytes (one row per record, NUL where a field is shorter than its
column), the columns and the separators are set side by side, and the NULs
dropped: the text of a block of rows in a few numpy passes. The digits of
``"%.Nf"`` come from the integer nearest to ``value * 10^N``; a value that
lies too near a tie for the float product to decide it (or too large, or
not finite) is formatted by ``%`` instead, so that the text is the same as
``%`` gives, byte for byte (``tests/test_tables.py``).
"""

from __future__ import annotations

import re
from collections.abc import Collection

import numpy as np

FIXED = re.compile(r"%\.(\d)f")  # the fixed-point formats made here (up to 9 decimals)
INTEGER_FORMATS = ("%d", "%i")
NUL, COMMA, NEWLINE = 0, ord(","), ord("\n")
QUOTED = np.array([ord(","), ord('"'), ord("\r"), ord("\n")], dtype=np.uint8)  # bytes that make csv quote a field
EXACT_BELOW = 2.0**52  # |value * 10^N| below this: the nearest integer is exact in float64
TIE_MARGIN = 1e-3  # |frac - 1/2| closer than this (relative to the product's rounding): decided by ``%``


def _digits(magnitude: np.ndarray, min_digits: int) -> tuple[np.ndarray, np.ndarray]:
    """Decimal digits of non-negative integers (n,) as ASCII (w, n), the last digit in the last row, and how many
    of them to show (at least ``min_digits``, leading zeros)."""
    top = int(magnitude.max()) if magnitude.size else 0
    width = max(len(str(top)), min_digits)
    out = np.empty((width, magnitude.size), dtype=np.uint8)
    rest = magnitude.astype(np.uint32) if top < 2**32 else magnitude.copy()  # (32-bit division is faster)
    first = np.full(magnitude.size, width - 1)
    for j in range(width - 1, -1, -1):
        nxt = rest // 10
        out[j] = rest - nxt * 10
        first[out[j] != 0] = j  # (the first non-zero digit, from the right)
        rest = nxt
    out += ord("0")
    return out, np.maximum(width - first, min_digits)


def _signed(sign: np.ndarray, digits: np.ndarray, count: np.ndarray, point: int) -> np.ndarray:
    """``[-]digits`` (the last ``count`` of each column of ``digits`` (w, n)) with a decimal point before the last
    ``point``, as (n, w') bytes, NUL-padded."""
    width, n = digits.shape
    lead = width - count  # leading digits not shown
    out = np.zeros((width + (2 if point else 1), n), np.uint8)
    body = out[1 : width - point + 1]
    body[...] = digits[: width - point]
    for j in range(width - point - 1):  # (the last digit before the point is always shown)
        body[j, lead > j] = NUL
    if point:
        out[width - point + 1] = ord(".")
        out[width - point + 2 :] = digits[width - point :]
    cols = np.nonzero(sign)[0]
    out[lead[cols], cols] = ord("-")  # just before the first digit shown
    return out.T


def text_bytes(values: np.ndarray | list[str]) -> np.ndarray | None:
    """(n, w) bytes of the ``str`` of each value, NUL-padded (None if one is not ASCII, holds a NUL or needs
    csv's quotes)."""
    arr = np.asarray(values)
    n = arr.shape[0]
    if arr.dtype.kind == "U":  # code points (n, w): ASCII if all below 128
        codes = np.ascontiguousarray(arr).view(np.uint32).reshape(n, arr.dtype.itemsize // 4)
        if codes.size and int(codes.max()) >= 128:
            return None
        mat = codes.astype(np.uint8)
    else:
        try:
            text = arr.astype(object).astype(bytes)  # str() of each object, ASCII-encoded, as ``%s`` gives
        except UnicodeEncodeError:
            return None
        mat = text.view(np.uint8).reshape(n, text.dtype.itemsize)
        arr = text
    if np.count_nonzero(mat) != int(np.strings.str_len(arr).sum()):
        return None  # a NUL inside a field
    if np.isin(mat, QUOTED).any():
        return None
    return mat


def fixed_point(values: np.ndarray, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v`` of every value, as (n, w) bytes, NUL-padded."""
    v = np.asarray(values, dtype=np.float64)
    scaled = v * 10.0**decimals
    ok = np.abs(scaled) < EXACT_BELOW  # (False where not finite)
    scaled = np.where(ok, scaled, 0.0)
    nearest = np.rint(scaled)
    off = np.abs(scaled - nearest)
    ok &= off < 0.5 - TIE_MARGIN - np.abs(scaled) * 2.0**-50  # the nearest integer of the exact value, surely
    magnitude = np.where(ok, np.abs(nearest), 0).astype(np.int64)
    digits, count = _digits(magnitude, decimals + 1)
    out = _signed(np.signbit(v) & ok, digits, count, decimals)
    return _patched(out, v, ~ok, f"%.{decimals}f")


def integers(values: np.ndarray) -> np.ndarray:
    """``str`` of every integer, as (n, w) bytes, NUL-padded."""
    v = np.asarray(values, dtype=np.int64)
    ok = v > np.iinfo(np.int64).min
    magnitude = np.abs(np.where(ok, v, 0))
    digits, count = _digits(magnitude, 1)
    return _patched(_signed(v < 0, digits, count, 0), v, ~ok, "%d")


def _patched(out: np.ndarray, values: np.ndarray, redo: np.ndarray, fmt: str) -> np.ndarray:
    """``out`` with the rows ``redo`` formatted by ``fmt`` with Python's ``%``."""
    rows = np.nonzero(redo)[0]
    if rows.size == 0:
        return out
    patch = np.array([fmt % x for x in values[rows].tolist()], dtype=bytes)  # (ASCII: digits, signs, nan, inf)
    width = patch.dtype.itemsize
    if width > out.shape[1]:
        out = np.concatenate([np.zeros((out.shape[0], width - out.shape[1]), np.uint8), out], axis=1)
    out[rows] = NUL
    out[rows, :width] = patch.view(np.uint8).reshape(rows.size, width)  # (where the NULs are does not matter)
    return out


def column_bytes(values: Collection[object], fmt: str | None) -> np.ndarray | None:
    """The CSV fields of a column as (n, w) bytes, NUL-padded, or None where this module cannot make them.

    ``fmt``: ``None`` (``str``; integers, booleans and text), ``"%d"`` or a
    fixed-point ``"%.Nf"``. None also for a text field that csv would quote
    (a comma, a quote, a line break) or one that is not ASCII.
    """
    arr = values if isinstance(values, np.ndarray) else np.asarray(list(values), dtype=object)
    match = FIXED.fullmatch(fmt) if fmt is not None else None
    if match is not None and arr.dtype.kind in "fiu":
        return fixed_point(arr, int(match.group(1)))
    if (fmt is None or fmt in INTEGER_FORMATS) and arr.dtype.kind in "iu" and arr.dtype.itemsize <= 8:
        if arr.dtype.kind == "u" and arr.size and int(arr.max()) >= 2**63:
            return None
        return integers(arr)
    if fmt is None and arr.dtype.kind in "OUb":
        return text_bytes(arr.ravel())
    return None


def rows_text(fields: list[np.ndarray]) -> bytes:
    """The CSV lines of columns of fields (each (n, w_j) bytes, NUL-padded): joined by commas, one line a row."""
    n = fields[0].shape[0]
    parts: list[np.ndarray] = []
    for j, f in enumerate(fields):
        parts.append(f)
        parts.append(np.full((n, 1), NEWLINE if j == len(fields) - 1 else COMMA, dtype=np.uint8))
    whole = np.concatenate(parts, axis=1)
    return whole[whole != NUL].tobytes()


__all__ = ["column_bytes", "fixed_point", "integers", "rows_text", "text_bytes"]
