"""The Schur-complement covariances equal gtsam.Marginals on the same system."""

import numpy as np
import pytest

import ads40tri
from ads40tri.solve.covariances import covariances
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

RTOL = 1e-8  # relative agreement with gtsam.Marginals


@pytest.fixture(scope="module")
def solved():
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=4))
    problem = build_problem(block)
    return problem, solve(problem)


def test_schur_equals_marginals(solved):
    problem, sol = solved
    a = covariances(problem, sol, method="schur")
    b = covariances(problem, sol, method="marginals")
    for x, y in ((a.points, b.points), (a.fixes, b.fixes), (a.lever_arm, b.lever_arm), (a.misalignment, b.misalignment)):
        scale = np.abs(y).max(axis=tuple(range(1, y.ndim)), keepdims=True) if y.ndim == 3 else np.abs(y).max()
        assert np.all(np.abs(x - y) <= RTOL * scale)
    idx = problem.block.control.point[:5]
    ja, jb = a.joint_points(idx), b.joint_points(idx)
    assert np.abs(ja - jb).max() <= RTOL * np.abs(jb).max()


def test_scaling_by_sigma0(solved):
    problem, sol = solved
    scaled = covariances(problem, sol, scale_by_sigma0=True)
    plain = covariances(problem, sol, scale_by_sigma0=False)
    np.testing.assert_allclose(scaled.points, plain.points * sol.sigma0**2, rtol=1e-12)


def test_covariances_and_quality_reuse_the_solution_linearization_and_one_factorization(solved):
    """At the solution nothing is linearized or factored twice, and the figures are those of doing it again."""
    from dataclasses import replace

    from ads40tri.quality.reliability import observation_quality
    from ads40tri.solve.covariances import shared_system
    from ads40tri.solve.robust import RobustLoss

    problem, sol = solved
    assert sol.solution_linearization() is not None  # least squares: the solver's last linearization is kept
    fresh = replace(sol, linearization=None)  # the same solution without it: everything evaluated again
    a, b = covariances(problem, sol), covariances(problem, fresh)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.fixes, b.fixes)
    system = shared_system(a, sol)
    assert system is a.source
    q_shared, q_fresh = observation_quality(problem, sol, system), observation_quality(problem, fresh)
    assert q_shared.system is a.source and q_fresh.system is not a.source
    for kind in ("image", "gps", "imu", "control"):
        x, y = getattr(q_shared, kind), getattr(q_fresh, kind)
        if y is not None:
            np.testing.assert_array_equal(x.redundancy, y.redundancy)
    robust = replace(sol, robust=RobustLoss("cauchy", 1.0))
    assert robust.solution_linearization() is None  # reweighted rows are not the least-squares ones


def test_quality_with_excluded_observations_reuses_the_weighted_linearization(solved):
    """With weights of 0 and 1 (blunders excluded) the solver's weighted rows are the quality's own."""
    from dataclasses import replace

    from ads40tri.quality.reliability import observation_quality
    from ads40tri.solve.weights import ObservationWeights

    problem, _ = solved
    image = np.ones(len(problem.block.observations))
    image[::50] = 0.0
    base = ObservationWeights.ones(problem)
    sol = solve(problem, weights=replace(base, image=image))
    assert sol.solution_linearization() is not None
    kept, fresh = observation_quality(problem, sol), observation_quality(problem, replace(sol, linearization=None))
    for kind in ("image", "gps", "imu", "control"):
        x, y = getattr(kept, kind), getattr(fresh, kind)
        if y is not None:
            np.testing.assert_allclose(x.redundancy, y.redundancy, rtol=1e-10, atol=1e-12)
