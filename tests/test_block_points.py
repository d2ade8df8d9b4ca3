"""Names of the point tables mapped to indices vectorised: the same order and indices as Python's sort."""

from __future__ import annotations

import numpy as np

from ads40tri.io.block_points import factorize


def _python_factorize(values: list[str]) -> tuple[list[str], list[int]]:
    distinct = sorted(set(values))
    where = {v: i for i, v in enumerate(distinct)}
    return distinct, [where[v] for v in values]


def test_factorize_sorts_as_python_and_indexes_every_value() -> None:
    rng = np.random.default_rng(3)
    names = ["P1", "P10", "P2", "p2", "Z", "a_b", "a-b", "ÄÖ", "ž", "P1.5", "10", "9"]
    values = [names[i] for i in rng.integers(0, len(names), 500)]
    distinct, index = factorize(np.array(values, dtype=object))
    want_distinct, want_index = _python_factorize(values)
    assert distinct.dtype == object and distinct.tolist() == want_distinct
    assert index.dtype == np.int64 and index.tolist() == want_index


def test_factorize_keeps_names_that_end_in_nul() -> None:
    values = ["A", "A\x00", "B", "A\x00", "A"]  # a fixed-width array would make "A\x00" into "A"
    distinct, index = factorize(np.array(values, dtype=object))
    assert distinct.tolist() == ["A", "A\x00", "B"]
    assert index.tolist() == [0, 1, 2, 1, 0]


def test_factorize_of_no_names() -> None:
    distinct, index = factorize(np.zeros(0, dtype=object))
    assert distinct.size == 0 and index.size == 0


def test_factorize_of_runs_equals_that_of_the_values_one_by_one() -> None:
    rng = np.random.default_rng(5)
    names = ["P1", "P10", "P2", "p2", "Z", "ž", "", "A\x00"]
    values = [names[i] for i in np.repeat(rng.integers(0, len(names), 300), rng.integers(1, 9, 300))]
    for column in (values, values[::-1], values[:2], values[:1]):
        distinct, index = factorize(np.array(column, dtype=object))
        want_distinct, want_index = _python_factorize(column)
        assert distinct.tolist() == want_distinct
        assert index.dtype == np.int64 and index.tolist() == want_index
