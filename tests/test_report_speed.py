"""What keeps ``ads40tri report`` fast on large blocks: tables parsed by numpy's C reader, tracks read a step at a
time, dots drawn from a subset, work in a second process."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from ads40tri.errors import InputError
from ads40tri.report import folder_tables
from ads40tri.report.folder_tables import NUMBER, TEXT, as_kinds, read_csv
from ads40tri.report.forked import Forked, second_process_possible
from ads40tri.report.plots import dots_drawn

SPEC = {"name": TEXT, "t": NUMBER}


def _write(path, n, bad=None):
    lines = ["name,t,extra"] + [f"p{i},{'zz' if i == bad else i * 0.5},{i}" for i in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("n", [1, 2, 3, 7, 200, 201, 401, 1000])
@pytest.mark.parametrize("step", [2, 3, 7, 200])
def test_every_step_th_record_and_the_last(tmp_path, n, step):
    table = read_csv(_write(tmp_path / "a.csv", n), SPEC, step)
    keep = np.unique(np.r_[0:n:step, n - 1])
    assert table["name"].tolist() == [f"p{i}" for i in keep]
    assert np.array_equal(table["t"], keep * 0.5)


def test_a_bad_value_in_a_stepped_file_names_its_row(tmp_path):
    path = tmp_path / "b.csv"
    _write(path, 10, bad=3)  # the record of p3, row 4 of the file, read with a step of 3
    with pytest.raises(InputError, match=r"b\.csv.*\b4\b") as err:
        read_csv(path, SPEC, 3)
    assert "zz" in str(err.value)
    assert read_csv(_write(path, 10, bad=4), SPEC, 3)["t"].size == 4  # a record skipped is not read


def test_dots_drawn_is_a_seeded_subset_of_the_limit():
    sel = np.zeros(1000, bool)
    sel[::3] = True
    assert dots_drawn(sel, limit=400) is sel  # 334 fit
    few = dots_drawn(sel, limit=100)
    assert few.sum() == 100 and not np.any(few & ~sel)
    assert np.array_equal(few, dots_drawn(sel, limit=100))
    assert not np.array_equal(few, dots_drawn(sel, limit=100, seed=1))


def test_numpy_text_and_booleans_become_the_kinds_that_lists_do():
    spec = {"name": TEXT, "flagged": "bool", "t": NUMBER}
    as_arrays = as_kinds({"name": np.array(["a", "", "long name"]), "flagged": np.array([True, False, True]),
                          "t": np.array([1, 2, 3])}, spec)
    as_lists = as_kinds({"name": ["a", "", "long name"], "flagged": ["true", "false", "TRUE"], "t": [1.0, 2.0, 3.0]},
                        spec)
    for name in spec:
        assert as_arrays[name].dtype == as_lists[name].dtype
        assert as_arrays[name].tolist() == as_lists[name].tolist()
    assert all(type(v) is str for v in as_arrays["name"])


KINDS = {"name": TEXT, "n": "int", "t": NUMBER, "flagged": "bool"}


def _csv(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _split_path(monkeypatch, path, spec):
    """The columns read without numpy's C reader (split in Python, or the csv module)."""
    with monkeypatch.context() as m:
        m.setattr(folder_tables, "parsed_columns", lambda *args: None)
        return read_csv(path, spec)


def test_numpys_reader_gives_the_columns_that_the_split_gives(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    t = rng.normal(0, 1e3, 500)
    lines = ["extra,name,t,n,flagged,last"] + [
        f"x{i},{'' if i % 7 == 0 else f'p{i}'},{t[i]:.{i % 9}f},{i - 250},{'true' if i % 3 else 'false'},{t[i]!r}"
        for i in range(500)]
    lines[5] = lines[5].replace(f",{t[4]:.4f},", ",nan,")
    path = _csv(tmp_path / "a.csv", lines)
    fast = folder_tables.parsed_columns(path, path.read_text(), KINDS)
    assert fast is not None
    slow = _split_path(monkeypatch, path, KINDS)
    for name in KINDS:
        assert fast[name].dtype == slow[name].dtype
        assert np.array_equal(fast[name], slow[name], equal_nan=name == "t")
    assert all(type(v) is str for v in fast["name"]) and fast["name"][0] == ""
    assert np.isnan(fast["t"][4]) and fast["t"][5] == float(f"{t[5]:.5f}")


@pytest.mark.parametrize("lines", [
    ["name,n,t,flagged", "a,1,,true"],  # an empty number
    ["name,n,t,flagged", '"a",1,2,true'],  # quotes
    ["name,n,t,flagged", "a,1,2,true", "", "b,2,3,false"],  # a blank line
    ["name,n,t,flagged", "a,1,2,true,x", "b,2,3"],  # one field too many, one too few: the commas add up
    ["name,n,t,flagged", "a, 1,2,true"],  # whitespace
    ["name,n,t,flagged", "a,1.0,2,true"],  # an integer written as a float
    ["name,n,t,flagged", "a,1,2,TRUE"],  # a boolean not in lower case
    ["name,n,t,flagged", "a,1,1_0,true"],  # what Python's float reads and numpy's reader does not
    ["name,n,t"],  # no record
])
def test_files_that_numpys_reader_leaves_to_the_others(tmp_path, monkeypatch, lines):
    path = _csv(tmp_path / "b.csv", lines)
    spec = {k: v for k, v in KINDS.items() if k in lines[0].split(",")}
    assert folder_tables.parsed_columns(path, path.read_text(), spec) is None
    try:
        slow = _split_path(monkeypatch, path, spec)
    except InputError as exc:
        with pytest.raises(InputError, match=re.escape(str(exc))):
            read_csv(path, spec)
        return
    table = read_csv(path, spec)
    for name in spec:
        assert np.array_equal(table[name], slow[name], equal_nan=KINDS[name] == NUMBER)


def test_a_forked_task_gives_its_result_or_runs_here(monkeypatch):
    if not second_process_possible():
        pytest.skip("no second process here (one core, or no fork)")
    job = Forked(os.getpid)
    assert job.forked and job.result() != os.getpid()
    assert Forked(os.getpid, parallel=False).result() == os.getpid()
    calls = []

    def fails_in_the_child():
        calls.append(os.getpid())
        if len(calls) == 1 and os.getpid() != parent:
            raise InputError("only in the child")
        return "here"

    parent = os.getpid()
    failing = Forked(fails_in_the_child)
    assert failing.result() == "here" and "only in the child" in failing.failure
    assert calls == [parent]  # the child's call is in its own memory
    with pytest.raises(InputError, match="everywhere"):
        Forked(lambda: (_ for _ in ()).throw(InputError("everywhere"))).result()


def test_a_forked_task_is_stopped_when_this_process_fails_first():
    if not second_process_possible():
        pytest.skip("no second process here (one core, or no fork)")
    import time

    job = Forked(lambda: time.sleep(60))
    child = job._child
    job.stop()
    assert not job.forked and not child.is_alive() and child.exitcode is not None
    job.stop()  # nothing runs: nothing to do
