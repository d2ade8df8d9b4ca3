"""pyarrow's fast path of ``read_table`` gives the columns of the own path bit for bit, or leaves the file to it.

The own path (``str.split`` a column at a time, else the csv module record
by record) is the reference: for every file :func:`read_arrow_table`
either returns None or the same columns, same dtypes, same bits; and a
file with an error reaches the own path, whose message names the row.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ads40tri
from ads40tri.errors import InputError
from ads40tri.io import arrow_tables, tables
from ads40tri.io.arrow_tables import read_arrow_table
from ads40tri.io.tables import MAYBE_FLOAT, read_table

KINDS = {"name": str, "x": float, "n": int}


def own_path(monkeypatch, path: Path, required, optional=None):
    """What :func:`read_table` gives without the fast path (the reference)."""
    with monkeypatch.context() as m:
        m.setattr(tables, "read_arrow_table", lambda *args, **kwargs: None)
        return read_table(path, required, optional)


def assert_same_bits(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for name in a:
        assert a[name].dtype == b[name].dtype, name
        assert a[name].shape == b[name].shape, name
        assert a[name].flags.writeable and a[name].flags.c_contiguous, name
        if a[name].dtype == object:
            assert a[name].tolist() == b[name].tolist(), name
            assert all(type(v) is str for v in a[name].tolist()), name
        else:
            assert a[name].tobytes() == b[name].tobytes(), name


def written(tmp_path: Path, text: str | bytes) -> Path:
    path = tmp_path / "t.csv"
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    return path


TAKEN = [  # files the fast path reads
    "name,x,n\na,1.5,2\nb,-0.25,3\n",
    "name,x,n\na,1.5,2\nb,-0.25,3",  # no line break at the end
    "name,x,n\na,1.5,2\nb,2,3\n\n\n",  # line breaks at the end
    "name,x,n\r\na,1.5,2\r\nb,1e-7,3\r\n",  # Windows line ends
    "\ufeffname,x,n\na,0.1,2\n",  # a byte-order mark
    "n,x,name,extra\n2,0.30000000000000004,a,q\n3,1e+16,b,r\n",  # other order, a column not read
    "extra,name,x,n\n,a,1,2\nq,b,2,3\n",  # an empty field in a column not read, at the start of a line
    "name,x,n\na,-0,2.0\nb,+.5e-3,1e3\nc,4.9e-324,-7\n",  # signs, whole numbers written as floats
    "name,x,n\na,1.7976931348623157e308,9007199254740993\n",  # the largest float; 2^53 + 1 read as a float
    "name,x,n\na,0.1000000000000000055511151231257827021181583404541015625,0\n",  # more digits than float64
    "name,x,n\na,1e-400,0\n",  # underflows to 0 in both
]

LEFT = [  # files (or values) the fast path leaves to the own path, which reads them or names the row
    "name,x,n\na,nan,2\n",
    "name,x,n\na,inf,2\n",
    "name,x,n\na,-Infinity,2\n",
    "name,x,n\na,nan(1),2\n",  # pyarrow reads this as nan, Python does not read it
    "name,x,n\na,1e400,2\n",  # overflows
    "name,x,n\na,1_000,2\n",  # Python reads 1000
    "name,x,n\na,1.5,2.5\n",  # not whole
    "name,x,n\na,,2\n",  # an empty number
    "name,x,n\n,1.5,2\n",  # an empty name
    "name,x,n\na,1.5,2\n,,\nb,2,3\n",  # a line of empty fields is blank to the csv module
    "name,x,n\na,1.5,2\n\nb,2,3\n",  # a blank line inside
    "x\n1.5\n\n2.5\n",  # a blank line in a file of one column
    "name,x,n\na, 1.5,2\n",  # whitespace
    "name,x,n\na,1.5\t,2\n",
    'name,x,n\n"a,b",1.5,2\n',  # quotes
    "name,x,n\na,1.5,2\rb,2,3\n",  # a line end of Mac OS 9
    "name,x,n\nä,1.5,2\n",  # not ASCII
    b"name,x,n\n\xff,1.5,2\n",  # not UTF-8
    "name,x,n\na,1.5,2,9\n",  # a field too many
    "name,x,n\na,1.5\n",  # a field too few
    "name,x,n,x\na,1.5,2,3\n",  # a repeated column
    "name,n\na,2\n",  # a missing column
    "name,x,n\n",  # no records
    "name,x,n\na,0x10,2\n",
    "name,x,n\na,1e5_0,2\n",
    "name,x,n\na,१,2\n",  # a digit Python reads
]


@pytest.mark.parametrize("text", TAKEN)
def test_plain_files_take_the_fast_path_with_the_same_bits(tmp_path, monkeypatch, text):
    path = written(tmp_path, text)
    fast = read_arrow_table(path, KINDS, {"s": float}, min_bytes=0)
    assert fast is not None
    assert_same_bits(fast, own_path(monkeypatch, path, KINDS, {"s": float}))


@pytest.mark.parametrize("text", LEFT)
def test_other_files_are_left_to_the_own_path(tmp_path, monkeypatch, text):
    path = written(tmp_path, text)
    required = {"x": float} if text == LEFT[11] else KINDS
    assert read_arrow_table(path, required, min_bytes=0) is None
    monkeypatch.setattr(arrow_tables, "ARROW_MIN_BYTES", 0)  # read_table would try the fast path on any file
    try:
        expected = own_path(monkeypatch, path, required)
    except InputError as exc:
        with pytest.raises(InputError) as err:
            read_table(path, required)
        assert str(err.value) == str(exc)
    else:
        assert_same_bits(read_table(path, required), expected)


def test_the_bytes_that_are_not_plain_are_those_of_the_own_path():
    single = tuple(s.encode("ascii") for s in tables._NOT_PLAIN if len(s) == 1)
    assert single == arrow_tables.NOT_PLAIN_BYTES


def test_other_kinds_and_small_files_are_left_to_the_own_path(tmp_path):
    path = written(tmp_path, "name,v\na,1.5\n")
    assert read_arrow_table(path, {"name": str, "v": MAYBE_FLOAT}, min_bytes=0) is None
    assert read_arrow_table(path, {"name": str, "v": float}, min_bytes=0) is not None
    assert read_arrow_table(path, {"name": str, "v": float}) is None  # smaller than ARROW_MIN_BYTES
    assert read_arrow_table(tmp_path / "absent.csv", {"v": float}, min_bytes=0) is None


def random_numbers(rng: np.random.Generator, n: int) -> list[str]:
    """Decimal texts of many shapes: signs, points, exponents, long mantissas, the shortest repr of floats."""
    lengths = rng.integers(1, 30, n)
    pool = "".join(map(str, rng.integers(0, 10, int(lengths.sum()))))
    ends = np.cumsum(lengths).tolist()
    digits = [pool[e - k : e] for e, k in zip(ends, lengths.tolist())]
    out = []
    for i, d in enumerate(digits):
        k = int(rng.integers(0, len(d) + 1))
        mantissa = f"{d[:k]}.{d[k:]}" if i % 3 else d
        exponent = f"e{int(rng.integers(-340, 275))}" if i % 4 == 0 else ("E+7" if i % 4 == 1 else "")
        out.append(("-" if i % 5 == 0 else "+" if i % 11 == 0 else "") + mantissa.strip(".") or "0")
        out[-1] += exponent if out[-1][-1].isdigit() else ""
    x = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
    return out + [repr(v) for v in x.tolist()] + [repr(v) for v in np.nextafter(x[:100], np.inf).tolist()]


def test_random_numbers_have_the_same_bits_in_many_pieces(tmp_path, monkeypatch):
    rng = np.random.default_rng(7)
    x = random_numbers(rng, 40_000)
    lines = [f"P{i % 997},{v},{i}" for i, v in enumerate(x)]
    path = written(tmp_path, "name,x,n\n" + "\n".join(lines) + "\n")
    assert path.stat().st_size > 2 << 20  # several pieces of pyarrow's reader (1 MB each)
    fast = read_arrow_table(path, KINDS)
    own = own_path(monkeypatch, path, KINDS)
    assert fast is not None and np.isfinite(fast["x"]).all()
    assert_same_bits(fast, own)
    assert fast["x"].tobytes() == np.array([float(v) for v in x]).tobytes()


def test_blocks_read_the_same_through_both_paths(small_block_dir, simulated_block, monkeypatch):
    """Every table of the ``small`` and ``demo`` blocks through the fast path gives the block of the own path."""
    for folder in (small_block_dir, simulated_block("demo", seed=5)):
        with monkeypatch.context() as m:
            m.setattr(tables, "read_arrow_table", lambda *args, **kwargs: None)
            reference = ads40tri.read_block(folder)
        taken: list[bool] = []

        def counted(*args, _taken=taken, **kwargs):
            out = read_arrow_table(*args, min_bytes=0)
            _taken.append(out is not None)
            return out

        with monkeypatch.context() as m:
            m.setattr(tables, "read_arrow_table", counted)
            block = ads40tri.read_block(folder)
        assert sum(taken) >= 1 + len(block.strips), taken  # the image points and every trajectory
        for field in ("point", "strip", "line", "row", "col", "sigma_px", "source_row"):
            a, b = getattr(block.observations, field), getattr(reference.observations, field)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), field
        assert block.point_ids.tolist() == reference.point_ids.tolist()
        assert block.control.xyz_m.tobytes() == reference.control.xyz_m.tobytes()
        for s, r in zip(block.strips, reference.strips):
            for field in ("time_s", "antenna_m", "world_R_imu"):
                assert getattr(s.trajectory, field).tobytes() == getattr(r.trajectory, field).tobytes(), field


def test_the_command_line_does_not_import_pyarrow():
    code = ("import sys\nfrom ads40tri.cli import main\nimport ads40tri.api, ads40tri.io.tables\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'pyarrow' not in sys.modules, 'pyarrow was imported'\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
