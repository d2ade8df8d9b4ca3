"""The vectorised CSV reader and writer give what the record-by-record ones give, byte for byte.

``ads40tri.io.tables`` reads a plain file a column at a time and writes
whole columns as byte matrices, or blocks of rows with one ``%`` template;
the :mod:`csv` paths it keeps
(for files that are not plain, for errors, for fields that need quotes)
are the reference here: the reader and the writer the package had before.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ads40tri
from ads40tri.errors import InputError
from ads40tri.io import tables
from ads40tri.io.tables import FLOAT64, MAYBE_FLOAT, read_binary_table, read_table, write_table

KINDS = {"name": str, "x": float, "n": int}
MAYBE = {"name": str, "v": MAYBE_FLOAT}


def record_by_record(monkeypatch, path: Path, required, optional=None):
    """What :func:`read_table` gives through the csv module alone (the reference)."""
    with monkeypatch.context() as m:
        m.setattr(tables, "_plain_table", lambda *args: None)
        return read_table(path, required, optional)


def assert_same_columns(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype, name
        if a[name].dtype == object:
            assert a[name].tolist() == b[name].tolist(), name
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize("text, required, optional", [
    ("name,x,n\na,1.5,2\nb,-0.25,3\n", KINDS, None),  # plain
    ("name,x,n\na,1.5,2\nb,-0.25,3", KINDS, None),  # no line break at the end
    ("name,x,n\r\na,1.5,2\r\nb,1e-7,3\r\n", KINDS, None),  # Windows line ends
    ("name,x,n\na,1.5,2\nb,2,3\n\n\n", KINDS, None),  # blank lines at the end
    ("\ufeffname,x,n\na,0.1,2\n", KINDS, None),  # a byte-order mark
    ("n,x,name,extra\n2,0.30000000000000004,a,q\n3,1e+16,b,r\n", KINDS, None),  # other order, extra column
    ("name,v\na,\nb,nan\nc,NaN\nd,1.25\n", MAYBE, None),  # not available values
    ("name,x,n,s\na,1,2,0.5\n", KINDS, {"s": float, "t": float}),  # optional columns, one absent
    ("name,x,n\na, 1.5,2\n", KINDS, None),  # whitespace: record by record
    ('name,x,n\n"a,b",1.5,2\n', KINDS, None),  # quotes: record by record
    ("name,x,n\na,1.5,2\n\nb,2,3\n", KINDS, None),  # a blank line inside: rows keep their numbers
    ("name,x,n\na,1.5,2\n,,\nb,2,3\n", KINDS, None),  # a line of empty fields is blank
    ("name,x,n\nä,1.5,2\n", KINDS, None),  # not ASCII
    ("x,n\n" + "".join(f"{i * 0.1!r},{i}\n" for i in range(2000)), {"x": float, "n": int}, None),
])
def test_columns_equal_the_record_by_record_reader(tmp_path, monkeypatch, text, required, optional):
    path = tmp_path / "t.csv"
    path.write_bytes(text.encode("utf-8"))
    assert_same_columns(read_table(path, required, optional), record_by_record(monkeypatch, path, required, optional))


def test_plain_files_are_split_in_pieces_that_end_at_line_ends(tmp_path, monkeypatch):
    rows = [f"p{i},{i * 1.1!r},{i}" for i in range(5000)]
    path = tmp_path / "t.csv"
    path.write_text("name,x,n\n" + "\n".join(rows) + "\n", encoding="utf-8")
    monkeypatch.setattr(tables, "_CHUNK", 97)  # many pieces, of lines of several lengths
    fast = read_table(path, KINDS)
    assert fast["x"].tolist() == [i * 1.1 for i in range(5000)]
    assert_same_columns(fast, record_by_record(monkeypatch, path, KINDS))


@pytest.mark.parametrize("text, message", [
    ("name,x,n\na,1.5,2,9\nb,2\n", "row 1: 4 fields, expected 3"),  # one field too many, then one too few
    ("name,x,n\na,1.5\nb,2,3,4\n", "row 1: 2 fields, expected 3"),
    ("name,x,n\na,1.5,2\nb,inf,3\n", "row 2: column 'x' has 'inf'; expected a finite number"),
    ("name,x,n\na,1.5,2.5\n", "row 1: column 'n' has '2.5'; expected a whole number"),
    ("name,x,n\na,1.5,2\n,2,3\n", "row 2: column 'name' is empty; expected a name"),
    ("name,x,n,x\na,1.5,2,3\n", "column 'x' appears twice in the header"),
    ("name,n\na,2\n", "missing column 'x'"),
    ("name,v\na,-nan\n", "row 1: column 'v' has '-nan'; expected a finite number"),
])
def test_errors_name_the_row_as_before(tmp_path, text, message):
    path = tmp_path / "t.csv"
    path.write_text(text, encoding="utf-8")
    required = MAYBE if "name,v" in text else KINDS
    with pytest.raises(InputError) as err:
        read_table(path, required)
    assert message in str(err.value)


def record_by_record_text(path: Path, columns, formats) -> bytes:
    tables._write_csv(path, columns, formats or {})
    return path.read_bytes()


@pytest.mark.parametrize("columns, formats", [
    ({"s": np.array(["a", "b", "c"], dtype=object), "i": np.arange(3), "f": np.array([0.1, -0.0, np.nan]),
      "t": np.array([1e16, 1e-5, 12.0]), "b": np.array([True, False, True])}, {"f": "%.4f", "t": FLOAT64}),
    ({"f32": np.array([0.1, 2.5], dtype=np.float32), "x": [1, "two"]}, None),  # str() of numpy scalars, a list
    ({"k": np.array(["image", "gps"], dtype=object), "row": np.array([1.23456, math.nan], dtype=object),
      "w": np.array([3.2, -7.0]), "time_s": np.array([0.1, 2], dtype=object)},
     {"row": "%.4f", "w": "%.3f", "time_s": FLOAT64}),  # blunders.csv: mixed objects
    ({"name": np.array(["a,b", 'q"uote', "x"], dtype=object), "v": np.arange(3.0)}, {"v": "%.2f"}),  # quoted
    ({"a": np.zeros(0), "b": np.zeros(0, dtype=object)}, {"a": "%.3f"}),  # no rows
    ({"only": np.array(["", "x"], dtype=object)}, None),  # one column: csv writes "" for an empty field
    ({"v": np.linspace(-1, 1, 45_001), "e": np.linspace(0, 1e-9, 45_001)}, {"v": "%.8f", "e": "%.3e"}),  # blocks
    ({"p": np.array([5.0, 6.0]), "pct": np.array([0.5, 0.25])}, {"pct": "%.1f%%"}),  # a format with text
])
@pytest.mark.parametrize("matrix_from_rows", [None, 0])  # as written (few rows by %), every table as byte matrices
def test_text_equals_the_csv_writer(tmp_path, monkeypatch, columns, formats, matrix_from_rows):
    if matrix_from_rows is not None:
        monkeypatch.setattr(tables, "_MATRIX_FROM_ROWS", matrix_from_rows)
    path = write_table(tmp_path / "new.csv", columns, formats)
    assert path.read_bytes() == record_by_record_text(tmp_path / "old.csv", columns, formats)


def _awkward_numbers(rng: np.random.Generator, n: int) -> np.ndarray:
    """Numbers from 1e-9 to 1e7 of both signs, with the ties and the values near them that rounding must decide."""
    spread = rng.normal(size=n) * 10.0 ** rng.integers(-9, 8, n)
    ties = np.array([0.5, 1.5, 2.5, -0.5, 0.125, 0.00005, 0.00015, 2.675, 1.0000500000000001, 123456.78905,
                     0.123449999999, 9.99995, -9.99995, 0.0, -0.0, -1e-12, 4.35, 1e15, -1e20, 2.0**53])
    return np.concatenate([spread, ties, np.nextafter(ties, np.inf), np.nextafter(ties, -np.inf),
                           [np.nan, np.inf, -np.inf]])


@pytest.mark.parametrize("decimals", [0, 3, 4, 5, 6, 8, 9])
def test_whole_columns_give_the_bytes_of_the_percent_operator(tmp_path, monkeypatch, decimals):
    """Fixed-point numbers, integers and text made as byte matrices are what ``%`` and ``str`` give."""
    monkeypatch.setattr(tables, "_write_blocks", lambda *args: pytest.fail("not written as whole columns"))
    rng = np.random.default_rng(decimals)
    v = _awkward_numbers(rng, 200_000)
    n = v.size
    ints = rng.integers(-10**15, 10**15, n)
    ints[:4] = [0, -1, np.iinfo(np.int64).max, np.iinfo(np.int64).min]
    ids = np.array([f"P{i}" if i % 7 else "" for i in range(n)], dtype=object)
    columns = {"id": ids, "v": v, "i": ints, "u": np.where(v > 0, "true", "false"), "b": v < 0,
               "t": np.abs(v) + 1.0}
    formats = {"v": f"%.{decimals}f", "t": FLOAT64}
    path = write_table(tmp_path / "new.csv", columns, formats)
    assert path.read_bytes() == record_by_record_text(tmp_path / "old.csv", columns, formats)


def test_binary_tables_hold_the_values_unrounded(tmp_path):
    columns = {"strip": np.array(["S1", "S1"], dtype=object), "row": np.array([0, 1]),
               "x": np.array([0.123456789012345, -1e300]), "extrapolated": np.where([True, False], "true", "false")}
    path = write_table(tmp_path / "orientation_S1.csv", columns, {"x": "%.4f"}, binary=True)
    assert path.name == "orientation_S1.npz" and not (tmp_path / "orientation_S1.csv").exists()
    back = read_binary_table(path, list(columns))
    assert back["strip"].tolist() == ["S1", "S1"] and back["row"].dtype == np.int64
    assert back["x"].tolist() == columns["x"].tolist() and back["extrapolated"].tolist() == ["true", "false"]
    with pytest.raises(InputError, match="missing column 'y'"):
        read_binary_table(path, ["x", "y"])
    (tmp_path / "bad.npz").write_text("not a zip", encoding="utf-8")
    with pytest.raises(InputError, match="not a binary table"):
        read_binary_table(tmp_path / "bad.npz", ["x"])


def test_results_and_block_files_equal_those_of_the_record_by_record_code(small_block_dir, tmp_path, monkeypatch):
    """The results of ``small`` (and the block read back) are the same through both readers and writers."""
    results = ads40tri.adjust(small_block_dir)
    fast = results.write(tmp_path / "fast")  # whole columns (tables of fewer rows by the % operator)
    with monkeypatch.context() as m:
        m.setattr(tables, "_MATRIX_FROM_ROWS", 0)
        matrices = results.write(tmp_path / "matrices")  # every table as whole columns
    with monkeypatch.context() as m:
        m.setattr(tables, "_write_vectorised", lambda *args: False)
        rows = results.write(tmp_path / "rows")  # blocks of rows by the % operator
        m.setattr(tables, "_write_blocks", lambda *args: False)
        slow = results.write(tmp_path / "slow")  # the csv module, record by record
    names = sorted(p.name for p in fast.iterdir() if p.suffix == ".csv")
    assert "orientation_S1.csv" in names and "residuals.csv" in names
    for name in names:
        assert (fast / name).read_bytes() == (slow / name).read_bytes() == (rows / name).read_bytes() \
            == (matrices / name).read_bytes(), name
    block = ads40tri.read_block(small_block_dir)
    with monkeypatch.context() as m:
        m.setattr(tables, "_plain_table", lambda *args: None)
        reference = ads40tri.read_block(small_block_dir)
    for field in ("point", "strip", "line", "row", "col", "sigma_px", "source_row"):
        np.testing.assert_array_equal(getattr(block.observations, field), getattr(reference.observations, field))
    assert block.point_ids.tolist() == reference.point_ids.tolist()
    for a, b in zip(block.strips, reference.strips):
        np.testing.assert_array_equal(a.trajectory.time_s, b.trajectory.time_s)
        np.testing.assert_array_equal(a.trajectory.antenna_m, b.trajectory.antenna_m)


def test_plain_files_and_tables_take_the_vectorised_paths(tmp_path, monkeypatch):
    def refuse(*args):
        raise AssertionError("the record-by-record path ran")

    monkeypatch.setattr(tables, "_read_records", refuse)
    monkeypatch.setattr(tables, "_write_csv", refuse)
    monkeypatch.setattr(tables, "_MATRIX_FROM_ROWS", 0)
    monkeypatch.setattr(tables, "_write_blocks", refuse)
    path = write_table(tmp_path / "t.csv", {"name": np.array(["a", "b"], dtype=object), "x": np.array([0.5, 2.0]),
                                            "n": np.array([1, 2])}, {"x": "%.3f"})
    assert path.read_text(encoding="utf-8") == "name,x,n\na,0.500,1\nb,2.000,2\n"
    assert read_table(path, KINDS)["x"].tolist() == [0.5, 2.0]


def test_large_tables_in_binary_form_are_read_by_report_and_evaluate(small_block_dir, tmp_path, run_cli):
    csv_out, npz_out = tmp_path / "csv", tmp_path / "npz"
    base = ["adjust", str(small_block_dir), "--no-blunder-detection"]
    assert run_cli(base + ["-o", str(csv_out)]).code == 0
    assert run_cli(base + ["-o", str(npz_out), "--large-tables", "npz"]).code == 0
    assert (npz_out / "residuals.npz").is_file() and not (npz_out / "residuals.csv").exists()
    assert (npz_out / "orientation_S1.npz").is_file() and not (npz_out / "orientation_S1.csv").exists()
    orientation = read_binary_table(npz_out / "orientation_S1.npz", ["row", "x", "extrapolated"])
    text = read_table(csv_out / "orientation_S1.csv", {"row": int, "x": float})
    np.testing.assert_array_equal(orientation["row"], text["row"])
    np.testing.assert_allclose(orientation["x"], text["x"], rtol=0, atol=0.5e-4)  # the CSV rounds to 0.1 mm
    assert {"true", "false"} >= set(orientation["extrapolated"].tolist())
    from ads40tri.report.plots import read_results_folder

    a, b = read_results_folder(csv_out), read_results_folder(npz_out)
    assert a.residuals["point_id"].tolist() == b.residuals["point_id"].tolist()
    np.testing.assert_array_equal(a.residuals["flagged"], b.residuals["flagged"])
    np.testing.assert_allclose(a.residuals["vx_px"], b.residuals["vx_px"], rtol=0, atol=0.5e-5)
    np.testing.assert_allclose(a.tracks["S1"]["time_s"], b.tracks["S1"]["time_s"], rtol=0, atol=0)
    assert run_cli(["report", str(npz_out)]).code == 0 and (npz_out / "report.html").is_file()
    ev = run_cli(["--json", "evaluate", str(npz_out), str(small_block_dir)])
    assert ev.code == 0 and set(ev.json()["orientation"]) == {"S1", "S2"}
