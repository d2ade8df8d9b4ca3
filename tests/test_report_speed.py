"""What keeps ``ads40tri report`` fast on large blocks: tracks read a step at a time, dots drawn from a subset."""

from __future__ import annotations

import numpy as np
import pytest

from ads40tri.errors import InputError
from ads40tri.report.folder_tables import NUMBER, TEXT, as_kinds, read_csv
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
