"""The CustomFactor graph (public model) and the batch linearization agree,
and GTSAM's own Levenberg-Marquardt finds the same solution as ours."""

import gtsam
import numpy as np
import pytest
from conftest import assert_graph_matches_batch, gtsam_optimum

import ads40tri
from ads40tri.model import keys, sensor
from ads40tri.solve.factor_graph import build_graph, state_to_values, values_to_state
from ads40tri.solve.lm import solve
from ads40tri.solve.problem import build_problem

TINY = dict(strip_length_m=1500.0, tie_across=4, n_check=2)
COST_RTOL = 1e-6  # relative agreement of costs
POINT_ATOL_GSD = 1e-4  # agreement of adjusted points, GSD


@pytest.fixture(scope="module")
def tiny_problem():
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=5, **TINY))
    return build_problem(block)


def perturbed(problem):
    rng = np.random.default_rng(3)
    st = problem.initial
    n = problem.n_fixes
    return st.retract(rng.normal(0, 1e-3, (n, 6)), rng.normal(0, 0.5, st.points_m.shape),
                      rng.normal(0, 1e-4, 3), rng.normal(0, 0.02, 3))


def test_custom_factor_graph_equals_batch_linearization(tiny_problem):
    assert_graph_matches_batch(tiny_problem, perturbed(tiny_problem))


def test_values_round_trip(tiny_problem):
    state = perturbed(tiny_problem)
    back = values_to_state(tiny_problem, state_to_values(tiny_problem, state))
    np.testing.assert_allclose(back.world_R_fix, state.world_R_fix, atol=1e-12)
    np.testing.assert_allclose(back.points_m, state.points_m, atol=1e-9)
    np.testing.assert_allclose(back.lever_arm_m, state.lever_arm_m, atol=1e-12)


def gtsam_and_batch_solutions(problem):
    """The CustomFactor graph optimised by GTSAM's LM, and the batch engine's solution."""
    return *gtsam_optimum(problem, build_graph(problem)), solve(problem)


def test_gtsam_levenberg_marquardt_gives_the_same_solution(tiny_problem):
    problem = tiny_problem
    cost, theirs, ours = gtsam_and_batch_solutions(problem)
    assert cost == pytest.approx(ours.cost, rel=COST_RTOL)
    gsd = problem.gsd_m()
    assert np.abs(theirs.points_m - ours.state.points_m).max() / gsd < POINT_ATOL_GSD
    np.testing.assert_allclose(theirs.lever_arm_m, ours.state.lever_arm_m, atol=1e-5)


def test_user_factor_is_included_in_the_adjustment(tiny_problem):
    """A strong prior on one point moves it there; the same graph in GTSAM agrees."""
    problem = tiny_problem
    target = problem.initial.points_m[0] + np.array([0.0, 0.0, 5.0])
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.PriorFactorPoint3(keys.point_key(0), target, gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
    sol = solve(problem, extra_factors=extra)
    assert np.linalg.norm(sol.state.points_m[0] - target) < 0.01
    plain = solve(problem)
    assert np.linalg.norm(plain.state.points_m[0] - target) > 1.0
    graph = build_graph(problem)
    graph.push_back(extra)
    cost, theirs = gtsam_optimum(problem, graph)
    assert cost == pytest.approx(sol.cost, rel=COST_RTOL)
    assert np.abs(theirs.points_m - sol.state.points_m).max() / problem.gsd_m() < POINT_ATOL_GSD


@pytest.mark.slow
def test_small_preset_custom_factor_path_equals_batch_path():
    """The whole ``small`` preset: GTSAM's LM on the CustomFactor graph and the batch engine agree."""
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=2))
    problem = build_problem(block)
    assert len(block.observations) >= sensor.BATCH_MIN_OBSERVATIONS  # the batch engine takes the component-wise path
    cost, theirs, ours = gtsam_and_batch_solutions(problem)
    assert cost == pytest.approx(ours.cost, rel=COST_RTOL)
    assert np.abs(theirs.points_m - ours.state.points_m).max() / problem.gsd_m() < POINT_ATOL_GSD
