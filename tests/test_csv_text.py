"""The byte matrices of :mod:`ads40tri.io.csv_text` hold what Python's ``%`` and ``str`` give, byte for byte.

Each path is checked against the Python formatting it replaces: the digits
of ``%.Nf`` from integers (values near ties, negative zero, values too large
for the integer path, NaN and infinities), the digits of integers, and text
columns encoded in one piece (and the fields that must go to the csv module),
and the shortest text of float64 values that reads back (``repr``).
"""

from __future__ import annotations

import numpy as np
import pytest

import ads40tri
from ads40tri.errors import Ads40Error
from ads40tri.io import tables
from ads40tri.io.csv_text import fixed_point, integers, rows_text, shortest_repr, text_bytes
from ads40tri.io.tables import FLOAT64, write_table
from ads40tri.quality.reliability import RowQuality
from ads40tri.report.results import Results


def fields(matrix: np.ndarray) -> list[bytes]:
    """The fields of an (n, w) NUL-padded byte matrix."""
    return [bytes(row).replace(b"\0", b"") for row in np.asarray(matrix)]


def near_ties(rng: np.random.Generator, decimals: int, n: int) -> np.ndarray:
    """Values at and next to the ties of ``%.{decimals}f`` (k + 1/2) / 10^decimals, of both signs and all sizes."""
    k = rng.integers(0, 10 ** rng.integers(1, 12, n), dtype=np.int64)
    ties = (k + 0.5) / 10.0**decimals
    ties *= np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return np.concatenate([ties, np.nextafter(ties, np.inf), np.nextafter(ties, -np.inf),
                           np.nextafter(np.nextafter(ties, np.inf), np.inf)])


SPECIAL_VALUES = np.array([0.0, -0.0, -1e-12, 1e-12, -0.4e-9, np.nan, -np.nan, np.copysign(np.nan, -1.0), np.inf,
                           -np.inf, 1e15, -1e15, 2.0**52, -(2.0**53), 4503599627370495.5, 1e22, -1e300, 1e308,
                           5e-324, -5e-324, 0.5, 1.5, 2.5, -2.5, 9.5, 99.5, 999999.5])


@pytest.mark.parametrize("decimals", range(10))
def test_fixed_point_is_the_percent_operator_near_ties_and_at_the_edges(decimals):
    rng = np.random.default_rng(100 + decimals)
    v = np.concatenate([near_ties(rng, decimals, 20_000), SPECIAL_VALUES,
                        rng.normal(size=20_000) * 10.0 ** rng.integers(-12, 17, 20_000)])
    fmt = f"%.{decimals}f"
    assert fields(fixed_point(v, decimals)) == [(fmt % x).encode() for x in v.tolist()]


@pytest.mark.parametrize("decimals", [0, 1, 4, 8])
def test_columns_of_nan_and_infinities_alone(decimals):
    """Columns where no value has digits (all NaN; -inf wider than the digits' matrix)."""
    for v in (np.full(7, np.nan), np.array([-np.inf, np.nan, np.inf]), np.array([-np.inf, 3.0]), np.array([np.nan])):
        assert fields(fixed_point(v, decimals)) == [(f"%.{decimals}f" % x).encode() for x in v.tolist()]


def test_integers_are_str():
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.integers(-(2**63), 2**63 - 1, 5000, dtype=np.int64),
                        rng.integers(-1000, 1000, 5000), 10 ** np.arange(19, dtype=np.int64),
                        -(10 ** np.arange(19, dtype=np.int64)), [0, -1, 2**32 - 1, 2**32, -(2**32),
                                                                  np.iinfo(np.int64).max, np.iinfo(np.int64).min]])
    assert fields(integers(v)) == [str(x).encode() for x in v.tolist()]
    small = np.array([0, 7, 42], dtype=np.int64)  # (below 2^32: the 32-bit digits)
    assert fields(integers(small)) == [b"0", b"7", b"42"]


@pytest.mark.parametrize("values", [
    ["a", "bcd", "", "e"], [""], ["", ""], ["P1"] * 3 + ["x" * 40],
    np.array(["S1", "S10", ""], dtype=object), np.array([np.str_("u"), "vw"], dtype=object),
])
def test_text_of_str_objects_is_their_bytes(values):
    assert fields(text_bytes(values)) == [s.encode("ascii") for s in list(values)]


@pytest.mark.parametrize("bad", ["a,b", 'q"', "line\nbreak", "cr\r", "nul\0", "é", "\u2603"])
def test_text_that_needs_quotes_or_is_not_ascii_is_refused(bad):
    """None sends the table to the csv module, which quotes the field (or writes it as UTF-8)."""
    assert text_bytes(["ok", bad, "fine"]) is None
    assert text_bytes(np.array([bad, "ok"], dtype=object)) is None


def test_text_of_other_objects_is_their_str():
    values = np.array([1, "two", 3.5, None, True], dtype=object)
    assert fields(text_bytes(values)) == [str(v).encode() for v in values]


def test_rows_are_fields_joined_by_commas():
    a = fixed_point(np.array([1.25, -0.0, np.nan]), 2)
    b = text_bytes(["x", "", "yz"])
    c = integers(np.array([10, -2, 0]))
    assert rows_text([a, b, c]) == b"1.25,x,10\n-0.00,,-2\nnan,yz,0\n"


def test_row_quality_arrays_are_made_once_and_read_only():
    rng = np.random.default_rng(3)
    n = 50
    weight = np.where(rng.random(n) < 0.2, 0.0, 1.0)
    q = RowQuality(rng.normal(size=(n, 2)), weight, rng.random((n, 2)) * 0.5)
    s = weight[:, None] * np.ones(2)
    np.testing.assert_array_equal(q.redundancy, np.where(s > 0, 1.0 - s**2 * q.aqa, np.nan))
    assert q.redundancy is q.redundancy and q.standardised is q.standardised
    with pytest.raises(ValueError):
        q.redundancy[0, 0] = 1.0
    r = np.where(s > 0, 1.0 - s**2 * q.aqa, np.nan)
    for d0 in (4.13, 2.0):  # one array per delta0
        with np.errstate(divide="ignore", invalid="ignore"):
            np.testing.assert_array_equal(q.mdb(d0), np.where(r > 1e-9, d0 / (s * np.sqrt(r)), np.nan))
            np.testing.assert_array_equal(q.external(d0), np.where(r > 1e-9, d0 * np.sqrt(np.clip(1 - r, 0, None) / r),
                                                                   np.nan))


def test_an_error_while_writing_the_orientation_files_leaves_no_folder(small_block_dir, tmp_path, monkeypatch):
    """The orientation files are written beside the other tables; an error there still writes nothing."""
    results = ads40tri.adjust(small_block_dir)

    def fail(*args):
        raise Ads40Error("orientation failed")

    monkeypatch.setattr(Results, "_write_orientation", fail)
    with pytest.raises(Ads40Error, match="orientation failed"):
        results.write(tmp_path / "out")
    assert not (tmp_path / "out").exists()


def repr_test_values(rng: np.random.Generator, n: int) -> np.ndarray:
    """Float64 values whose shortest text is hard to get right: any bit pattern, times of lines, short decimals,
    ties of the last decimal (x.25 with a spacing of 1/8), powers of two, neighbours of powers of ten."""
    bits = rng.integers(0, 2**64 - 1, n, dtype=np.uint64).view(np.float64)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    short = np.array([float(f"{x:.{k}f}") for x, k in zip((rng.random(n) * 1e4).tolist(), rng.integers(0, 9, n).tolist())])
    ties = (rng.integers(2**49, 2**50, n) + 0.25) * sign  # spacing 1/8: .2 and .3 read back alike
    return np.concatenate([
        bits, np.arange(n) * (0.026 / 7), 1234.5 + np.arange(n) * 0.0025, short * sign, ties,
        rng.random(n) * 10.0 ** rng.integers(-6, 20, n) * sign, rng.integers(1, 2**53, n) * sign,
        np.ldexp(1.0, rng.integers(-12, 56, n)) * sign,
        np.nextafter(10.0 ** rng.integers(-5, 18, n), np.where(sign > 0, np.inf, -np.inf)),
        [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 1e-3, -1e-3, 9.999999999999999e-4, 2.0**53, 2.0**53 - 1,
         1e16, 9999999999999998.0, 0.1, 1 / 3, 5e-324, 1e308, 2.5, 0.30000000000000004]])


@pytest.mark.parametrize("seed", [1, 2])
def test_shortest_text_of_floats_is_repr(seed):
    v = repr_test_values(np.random.default_rng(seed), 30_000)
    assert fields(shortest_repr(v)) == [repr(x).encode() for x in v.tolist()]


def test_times_are_written_as_repr(tmp_path, monkeypatch):
    """The times of a table (``FLOAT64``) go through the byte matrices, and give what ``repr`` gives."""
    monkeypatch.setattr(tables, "_write_blocks", lambda *args: pytest.fail("not written as whole columns"))
    v = repr_test_values(np.random.default_rng(5), 5000)
    path = write_table(tmp_path / "t.csv", {"time_s": v, "n": np.arange(v.size)}, {"time_s": FLOAT64})
    assert path.read_bytes() == b"time_s,n\n" + b"".join(f"{x!r},{i}\n".encode() for i, x in enumerate(v.tolist()))
