"""CSV text of whole columns at once: fixed-point numbers, integers and plain text as byte matrices (numpy).

Python's ``%`` operator formats about three million numbers a second; the
results of 10^6 observations hold some 3·10^7. Here a column becomes a
matrix of bytes (one row per record, NUL where a field is shorter than its
column), the columns and the separators are set side by side, and the NULs
dropped: the text of a block of rows in a few numpy passes. The digits of
``"%.Nf"`` come from the integer nearest to ``value * 10^N`` (its whole and
fraction parts, a decimal place per contiguous row of a (places, values)
matrix); NaN and the infinities are set as ``%`` spells them; a value that
lies too near a tie for the float product to decide it (or too large) is
formatted by ``%`` instead, so that the text is the same as ``%`` gives,
byte for byte (``tests/test_csv_text.py``, ``tests/test_tables.py``). The
shortest text of a float64 that reads back (``repr``, for times) comes from
the fewest decimals whose nearest multiple lies within half the value's
spacing, decided exactly (Dekker's product); a column of ``str`` objects is
joined, encoded once and scattered into its matrix."""

from __future__ import annotations

import re
from collections.abc import Callable, Collection

import numpy as np

FIXED = re.compile(r"%\.(\d)f")  # the fixed-point formats made here (up to 9 decimals)
INTEGER_FORMATS = ("%d", "%i")
NUL, COMMA, NEWLINE = 0, ord(","), ord("\n")
QUOTED = np.array([ord(","), ord('"'), ord("\r"), ord("\n")], dtype=np.uint8)  # bytes that make csv quote a field
EXACT_BELOW = 2.0**52  # |value * 10^N| below this: the nearest integer is exact in float64
TIE_MARGIN = 1e-3  # |frac - 1/2| closer than this (relative to the product's rounding): decided by ``%``
POW10 = 10 ** np.arange(19, dtype=np.int64)  # 10^0 .. 10^18
# what ``%`` gives for values not finite, and where
SPECIAL: dict[str, Callable[[np.ndarray], np.ndarray]] = {"nan": np.isnan, "inf": np.isposinf, "-inf": np.isneginf}


def _integer_part(magnitude: np.ndarray, negative: np.ndarray, extra: int) -> np.ndarray:
    """(1 + w + extra, n) bytes, a column per value: ``[-]digits`` of non-negative integers (n,) right-aligned
    in the first ``1 + w`` rows (NUL before), and ``extra`` rows after them left for the caller.

    ``w`` is the number of digits of the largest; each value shows its own
    digits (at least one), the sign just before the first. (A row per
    place: numpy writes each contiguously.)
    """
    n = magnitude.size
    top = int(magnitude.max()) if n else 0
    width = len(str(top))
    out = np.empty((1 + width + extra, n), np.uint8)
    _digit_rows(magnitude.astype(np.uint32) if top < 2**32 else magnitude, out[1 : width + 1])
    lead = width - 1 - np.searchsorted(POW10[1:width], magnitude, side="right")  # the sign's place
    out[: width + 1] *= np.arange(width + 1)[:, None] > lead  # NUL up to the sign's place
    cols = np.flatnonzero(negative)
    out[lead[cols], cols] = ord("-")
    return out


def _digit_rows(values: np.ndarray, out: np.ndarray) -> None:
    """The decimal digits of non-negative integers (n,) into ``out`` (w, n) as ASCII, the last digit in the last
    row, leading zeros shown (the integers below 10^w)."""
    rest = values.copy()
    for j in range(out.shape[0] - 1, 0, -1):
        nxt = rest // 10
        rest -= nxt * 10  # (faster than divmod)
        np.add(rest, ord("0"), out=out[j], casting="unsafe")
        rest = nxt
    np.add(rest, ord("0"), out=out[0], casting="unsafe")


def text_bytes(values: np.ndarray | list[str]) -> np.ndarray | None:
    """(n, w) bytes of the ``str`` of each value, NUL-padded (None if one is not ASCII, holds a NUL or needs
    csv's quotes)."""
    strings = values if isinstance(values, list) else values.tolist() if values.dtype.kind == "O" else None
    if strings:
        try:
            joined = "\n".join(strings)  # (TypeError unless all are str)
        except TypeError:
            pass
        else:
            return _joined_bytes(joined, len(strings))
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


def _joined_bytes(joined: str, n: int) -> np.ndarray | None:
    """(n, w) bytes of ``n`` strings joined by line breaks, NUL-padded (None as :func:`text_bytes` gives it).

    The text is encoded once and its bytes scattered into the matrix (each
    byte moves by the offset of its string), not a string at a time.
    """
    if not joined.isascii():
        return None
    data = np.frombuffer(joined.encode("ascii") + b"\n", np.uint8)
    ends = np.flatnonzero(data == NEWLINE)
    if ends.size != n or any(c in joined for c in ',"\r\x00'):
        return None  # a line break, a comma, a quote or a NUL inside a field
    starts = np.empty(n, np.int64)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts
    width = int(lengths.max())
    out = np.zeros((n, width + 1), np.uint8)
    offset = np.arange(n, dtype=np.int64) * (width + 1) - starts  # where a string's bytes go, less where they are
    out.ravel()[np.arange(data.size, dtype=np.int64) + np.repeat(offset, lengths + 1)] = data
    out[np.arange(n), lengths] = NUL  # (the line breaks)
    return out[:, :width]


def fixed_point(values: np.ndarray, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v`` of every value, as (n, w) bytes, NUL-padded."""
    v = np.asarray(values, dtype=np.float64)
    scaled = np.abs(v)
    with np.errstate(invalid="ignore", over="ignore"):  # (inf - inf, NaN, values beyond 1e308: not ok)
        scaled *= 10.0**decimals
        nearest = np.rint(scaled)
        off = np.subtract(scaled, nearest)
        np.abs(off, out=off)
        room = np.multiply(scaled, -(2.0**-50))
        room += 0.5 - TIE_MARGIN
        ok = off < room  # the nearest integer of the exact value, surely
        ok &= scaled < EXACT_BELOW  # (then it is exact in float64)
    magnitude = np.where(ok, nearest, 0.0).astype(np.int64)
    negative = np.signbit(v) & ok
    if decimals == 0:
        return _patched(_integer_part(magnitude, negative, 0).T, v, ~ok, "%.0f")
    whole, fraction = np.divmod(magnitude, POW10[decimals])
    out = _integer_part(whole, negative, decimals + 1)
    out[-decimals - 1] = ord(".")
    _digit_rows(fraction.astype(np.uint32), out[-decimals:])  # (below 10^9)
    return _patched(out.T, v, ~ok, f"%.{decimals}f")


def integers(values: np.ndarray) -> np.ndarray:
    """``str`` of every integer, as (n, w) bytes, NUL-padded."""
    v = np.asarray(values, dtype=np.int64)
    ok = v > np.iinfo(np.int64).min
    magnitude = np.abs(np.where(ok, v, 0))
    return _patched(_integer_part(magnitude, v < 0, 0).T, v, ~ok, "%d")


def _patched(out: np.ndarray, values: np.ndarray, redo: np.ndarray, fmt: str) -> np.ndarray:
    """``out`` with the rows ``redo`` formatted as ``fmt`` with Python's ``%`` does: ``nan``, ``inf`` and
    ``-inf`` for values not finite, the others by ``%``."""
    if not redo.any():
        return out
    if values.dtype.kind == "f":
        if out.shape[1] < 4:  # (room for "-inf")
            out = np.concatenate([np.zeros((out.shape[0], 4 - out.shape[1]), np.uint8), out], axis=1)
        for text, where in SPECIAL.items():
            special = where(values)
            if special.any():
                row = np.zeros(out.shape[1], np.uint8)
                row[: len(text)] = np.frombuffer(text.encode("ascii"), np.uint8)
                out[special] = row
        redo = redo & np.isfinite(values)
    rows = np.flatnonzero(redo)
    if rows.size == 0:
        return out
    patch = np.array([fmt % x for x in values[rows].tolist()], dtype=bytes)  # (ASCII: digits, signs)
    width = patch.dtype.itemsize
    if width > out.shape[1]:
        out = np.concatenate([np.zeros((out.shape[0], width - out.shape[1]), np.uint8), out], axis=1)
    out[rows] = NUL
    out[rows, :width] = patch.view(np.uint8).reshape(rows.size, width)  # (where the NULs are does not matter)
    return out


SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's splitting of a float64 into two halves of 26 bits
P10 = 10.0 ** np.arange(20)  # 10^0 .. 10^19, exact in float64
P10_HIGH = SPLIT * P10 - (SPLIT * P10 - P10)  # their halves
P10_LOW = P10 - P10_HIGH
POW10_U = 10 ** np.arange(20, dtype=np.uint64)
MANTISSA = np.uint64(2**52 - 1)  # the bits of a float64's mantissa
REPR_POSITIONAL = (1e-3, 2.0**53)  # |values| made here: Python's repr is positional (1e-4 to 1e16) and exact below


def _two_sum(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a + b`` as its float64 and the exact remainder (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


class _Floats:
    """Positive normal float64 values (n,) with what deciding their shortest decimals needs."""

    def __init__(self, x: np.ndarray) -> None:
        self.x = x
        c = SPLIT * x
        self.high = c - (c - x)
        self.low = x - self.high
        self.half_ulp = np.ldexp(1.0, np.frexp(x)[1] - 54)  # half the spacing to the neighbours
        self.even = (x.view(np.uint64) & 1) == 0  # (a decimal half way reads back as the even neighbour)

    def nearest(self, sel: np.ndarray, decimals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the values ``sel``: whether the multiple of 10^-decimals nearest to each reads back as the value,
        that multiple times 10^decimals (int64), and whether it is known (False where two are as near: a tie,
        which ``repr`` breaks).

        ``x 10^d`` is ``hi + lo`` exactly (Dekker's product); its nearest
        integer ``m`` and ``x 10^d - m`` follow exactly, which is compared
        with half the spacing of ``x`` times ``10^d``.
        """
        x, xh, xl = self.x[sel], self.high[sel], self.low[sel]
        b, bh, bl = P10[decimals], P10_HIGH[decimals], P10_LOW[decimals]
        hi = x * b
        lo = ((xh * bh - hi) + xh * bl + xl * bh) + xl * bl
        whole = np.rint(hi)
        s, e = _two_sum(hi - whole, lo)
        step = np.rint(s)
        off, e = _two_sum(s - step, e)  # x 10^d - m = off + e, exactly
        bound = self.half_ulp[sel] * b
        known = (np.abs(s - step) != 0.5) | (bound < 0.25)  # (a remainder of a half beyond the bound: not inside)
        size = np.abs(off)
        inside = (size < bound) | ((size == bound) & (((np.sign(e) == -np.sign(off)) & (e != 0))
                                                      | ((e == 0) & self.even[sel])))
        return inside & known, whole.astype(np.int64) + step.astype(np.int64), known


def _shortest_decimals(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fewest decimals ``d`` whose nearest multiple ``m 10^-d`` reads back as each positive value, ``m``,
    and whether they were found (else the value is left to ``repr``).

    Seventeen significant digits always read back; from there the decimals
    go down while they still do (most values need 16 or 17), the rest by
    bisection (reading back at ``d`` implies reading back at ``d + 1``).
    """
    floats = _Floats(x)
    n = x.size
    d = np.clip(16 - np.floor(np.log10(x)).astype(np.int64), 0, P10.size - 1)  # 17 significant digits
    found, m, _ = floats.nearest(np.arange(n), d)
    act = np.flatnonzero(found & (d > 0))
    for _ in range(2):
        ok, fewer, known = floats.nearest(act, d[act] - 1)
        found[act[~known]] = False
        act = act[ok]
        d[act] -= 1
        m[act] = fewer[ok]
        act = act[d[act] > 0]
    low = np.zeros(n, np.int64)  # the fewest lie in [low, d]
    while act.size:
        mid = (low[act] + d[act] - 1) // 2
        ok, fewer, known = floats.nearest(act, mid)
        found[act[~known]] = False
        d[act[ok]], m[act[ok]] = mid[ok], fewer[ok]
        low[act[~ok]] = mid[~ok] + 1
        act = act[(low[act] < d[act]) & found[act]]
    return d, m, found


def shortest_repr(values: np.ndarray) -> np.ndarray:
    """``repr(v)`` of every float64 value, as (n, w) bytes, NUL-padded: the shortest text that reads back as it.

    Values from 1e-3 to 2^53 in size (positional text) are made here:
    ``[-]whole.fraction`` with the fewest decimals that read back (``.0``
    for none); any other value, and a value whose decimals the float
    arithmetic cannot decide, is written by ``repr``.
    """
    v = np.asarray(values, dtype=np.float64)
    size = np.abs(v)
    with np.errstate(invalid="ignore"):
        here = (size >= REPR_POSITIONAL[0]) & (size < REPR_POSITIONAL[1])
    here &= (size.view(np.uint64) & MANTISSA) != 0  # (powers of two: the neighbour below is nearer)
    idx = np.flatnonzero(here)
    d, m, found = _shortest_decimals(size[idx])
    here[idx[~found]] = False
    d, m = np.where(found, d, 0), np.where(found, m, 0).astype(np.uint64)
    width = max(int(d.max()) if d.size else 0, 1)
    decimals = np.zeros(v.size, np.int64)
    decimals[idx] = d
    whole = np.zeros(v.size, np.uint64)
    whole[idx] = m // POW10_U[d]
    fraction = np.zeros(v.size, np.uint64)
    fraction[idx] = (m - whole[idx] * POW10_U[d]) * POW10_U[width - d]  # left-aligned in ``width`` places
    out = _integer_part(whole, np.signbit(v) & here, width + 1)
    out[-width - 1] = ord(".")
    _digit_rows(fraction, out[-width:])
    out[-width:] *= np.arange(width)[:, None] < np.maximum(decimals, 1)  # (``.0`` for none)
    return _patched(out.T, v, ~here, "%r")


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
    """The CSV lines of columns of fields (each (n, w_j) bytes, NUL-padded): joined by commas, one line a row.

    The fields and separators are set side by side in one matrix, whose
    bytes less the NULs are the text (``bytes.translate`` drops them).
    """
    n = fields[0].shape[0]
    whole = np.empty((n, sum(f.shape[1] + 1 for f in fields)), np.uint8)
    at = 0
    for f in fields:
        whole[:, at : at + f.shape[1]] = f
        at += f.shape[1] + 1
        whole[:, at - 1] = COMMA
    whole[:, -1] = NEWLINE
    return whole.tobytes().translate(None, b"\x00")


__all__ = ["column_bytes", "fixed_point", "integers", "rows_text", "shortest_repr", "text_bytes"]
