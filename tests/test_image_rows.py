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
from ads40tri.model.sensor import BATCH_MIN_OBSERVATIONS
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import IMAGE_FIELDS, evaluate, image_rows, reweighted
from ads40tri.solve.weights import ObservationWeights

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


def with_correlated_errors(block):
    from ads40tri.settings import GpsImuErrors

    settings = replace(block.settings, gps_imu_errors=GpsImuErrors("gauss-markov", (30.0, 40.0, 50.0), (20.0, 25.0, 60.0)))
    return replace(block, settings=settings)


@pytest.fixture(scope="module", params=["plain", "self-calibration", "correlated"])
def any_problem(request):
    block, _ = ads40tri.simulate(ads40tri.preset("demo", seed=3))
    if request.param == "correlated":
        return build_problem(with_correlated_errors(block))
    return build_problem(ads40tri.with_switches(block, **MODELS[request.param]))


def changed_weights(problem, rng):
    """Weights with image rays excluded and others re-admitted, a GPS fix and a control point out."""
    w = ObservationWeights.ones(problem)
    n = len(problem.block.observations)
    old_image = np.where(rng.random(n) < 0.05, 0.0, 1.0)
    new_image = old_image.copy()
    flip = rng.choice(n, 40, replace=False)
    new_image[flip] = 1.0 - new_image[flip]
    old = replace(w, image=old_image)
    gps = w.gps.copy()
    gps[3] = 0.0
    control = w.control.copy()
    control[0] = 0.0
    return old, replace(w, image=new_image, gps=gps, control=control)


@pytest.mark.parametrize("in_place", [False, True])
def test_a_reweighted_linearization_is_the_evaluated_one(any_problem, in_place):
    """New weights and a few moved points: the rows that changed evaluated anew give evaluate's very numbers."""
    problem = any_problem
    rng = np.random.default_rng(11)
    state = moved_state(problem, np.random.default_rng(5))
    old, new = changed_weights(problem, rng)
    before = evaluate(problem, state, jacobians=True, weights=old)
    moved = np.zeros(problem.block.n_points, bool)
    moved[rng.choice(problem.block.n_points, 5, replace=False)] = True
    points = state.points_m.copy()
    points[moved] += 0.4
    after_state = replace(state, points_m=points)
    kept = {name: getattr(before, name) for name in IMAGE_FIELDS}
    got = reweighted(problem, after_state, before, old, new, moved, in_place=in_place)
    want = evaluate(problem, after_state, jacobians=True, weights=new)
    assert (got is before) == in_place
    for name, value in vars(want).items():
        if value is None or np.isscalar(value):
            assert getattr(got, name) == value, name
        else:
            np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
    if not in_place:  # the given linearization is left as it was
        for name, value in kept.items():
            assert getattr(before, name) is value
            if value is not None:
                np.testing.assert_array_equal(value, evaluate(problem, state, True, old).__dict__[name])


def test_a_block_of_few_rows_is_reweighted_by_its_own_path():
    """Fewer rows than the vectorised path's minimum: the rows evaluated anew are those of the stacked path."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=5, strip_length_m=600.0, tie_across=2, n_check=0))
    problem = build_problem(block)
    n = len(problem.block.observations)
    assert n < BATCH_MIN_OBSERVATIONS
    state = moved_state(problem, np.random.default_rng(2))
    old = ObservationWeights.ones(problem)
    image = old.image.copy()
    image[:3] = 0.5
    new = replace(old, image=image)
    got = reweighted(problem, state, evaluate(problem, state, True, old), old, new)
    want = evaluate(problem, state, True, new)
    for name in IMAGE_FIELDS:
        if getattr(want, name) is not None:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    r, jp = image_rows(problem, state, np.arange(5))
    whole = evaluate(problem, state, True)
    np.testing.assert_array_equal(r, whole.image_r[:5])
    np.testing.assert_array_equal(jp, whole.image_jp[:5])
