"""The image rows of a few observations, linearized alone, are the rows of the whole block's linearization.

Re-admission intersects a few points anew from their rays
(:mod:`ads40tri.quality.readmission`) and linearizes only those rays
(:func:`ads40tri.solve.residuals.image_rows`); they must be the very numbers
of :func:`ads40tri.solve.residuals.evaluate`, so that the re-admission's
decisions do not depend on how many rays it looks at.
"""

from dataclasses import replace

import numpy as np
import pytest
from conftest import moved_state

import ads40tri
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate, image_rows

MODELS = {
    "plain": {},
    "self-calibration": dict(self_calibration="all", estimate_datum=True),
}


@pytest.fixture(scope="module", params=list(MODELS))
def problem(request):
    block, _ = ads40tri.simulate(ads40tri.preset("demo", seed=3))
    return build_problem(ads40tri.with_switches(block, **MODELS[request.param]))


@pytest.mark.parametrize("n_rows", [1, 7, 300])  # fewer and more than the vectorised path's minimum
def test_rows_alone_equal_the_whole_linearization(problem, n_rows):
    state = moved_state(problem, np.random.default_rng(5))
    state = replace(state, points_m=state.points_m + 0.3)  # the points moved too
    rng = np.random.default_rng(n_rows)
    rows = np.sort(rng.choice(len(problem.block.observations), n_rows, replace=False))
    whole = evaluate(problem, state, jacobians=True)
    r, jp = image_rows(problem, state, rows)
    assert r.shape == (n_rows, 2) and jp.shape == (n_rows, 2, 3)
    np.testing.assert_array_equal(r, whole.image_r[rows])
    np.testing.assert_array_equal(jp, whole.image_jp[rows])
