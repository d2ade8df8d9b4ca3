"""What the results take over from the adjustment instead of computing again: the same numbers, bit for bit.

The image residuals come from the observation quality, else from the
solver's linearization, else are evaluated; the determinability takes the
solver's linearization; the point error ellipses are made once per set of
covariances.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import ads40tri
from ads40tri.quality import determinability as det
from ads40tri.quality.precision import ellipses
from ads40tri.quality.summary import precision_table
from ads40tri.report.results import Results
from ads40tri.solve.covariances import covariances
from ads40tri.solve.residuals import evaluate


@pytest.fixture(scope="module")
def demo_block():
    block, _ = ads40tri.simulate(ads40tri.preset("demo", seed=3, image_blunder_fraction=0.01))
    return block


@pytest.fixture(scope="module", params=[False, True], ids=["plain", "blunder detection"])
def adjusted(request, demo_block):
    res = ads40tri.adjust(demo_block, quality=ads40tri.QualitySettings(blunder_detection=request.param))
    assert (res.flagged("image").sum() > 0) == request.param  # (with weights, the residuals' sources differ)
    return res


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_image_residuals_from_every_source_are_the_evaluated_ones(adjusted):
    problem, solution = adjusted.problem, adjusted.solution
    want = evaluate(problem, solution.state).image_r
    assert solution.linearization is not None
    # the quality's rows
    with_quality = Results(problem, solution, adjusted.covariances)
    assert with_quality.observation_quality().image is not None
    assert _same_bits(with_quality._unweighted_image_r(), want)
    # the solver's linearization (taken only where the solution has no weights)
    from_solver = Results(problem, solution, adjusted.covariances)
    if solution.weights is None:
        assert from_solver.known_quality is None
        assert _same_bits(from_solver._unweighted_image_r(), solution.linearization.image_r)
    assert _same_bits(from_solver._unweighted_image_r(), want)
    # evaluated
    bare = Results(problem, dataclasses.replace(solution, linearization=None), adjusted.covariances)
    assert _same_bits(bare._unweighted_image_r(), want)
    sigma = problem.block.observations.sigma_px[:, None]
    assert _same_bits(adjusted.image_residuals_px(), want * sigma)


def test_determinability_from_the_solvers_linearization_is_the_evaluated_one(adjusted):
    reused = det.of_results(adjusted)
    assert reused is not None
    bare = Results(adjusted.problem, dataclasses.replace(adjusted.solution, linearization=None), adjusted.covariances)
    again = det.of_results(bare)
    assert again is not None
    assert json.dumps(reused.as_dict()) == json.dumps(again.as_dict())


def test_point_ellipses_are_made_once_per_covariances(adjusted):
    res = Results(adjusted.problem, adjusted.solution, adjusted.covariances)
    first = res.point_ellipses()
    assert first is not None and res.point_ellipses() is first
    for name, value in vars(first).items():  # read-only, frozen: a caller cannot change what later files are made of
        with pytest.raises(ValueError):
            value[0] = 0.0
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(first, name, np.zeros_like(value))
    want = ellipses(adjusted.covariances.points)
    assert all(_same_bits(getattr(first, f), getattr(want, f)) for f in vars(want))
    table = precision_table(res)
    table["a"][0] = -1.0  # the table's columns are copies
    assert first.a[0] != -1.0
    # covariances replaced (here unscaled instead of scaled by sigma0): the ellipses and the summary follow them
    median_a95 = res.summary()["precision"]["tie"]["median_a95_m"]
    res.covariances = covariances(res.problem, res.solution, scale_by_sigma0=False)
    second = res.point_ellipses()
    assert second is not first
    assert _same_bits(second.a, ellipses(res.covariances.points).a)
    assert not np.allclose(second.a, first.a)
    assert res.summary()["precision"]["tie"]["median_a95_m"] != median_a95
    res.covariances = None
    assert res.point_ellipses() is None
